//! GeoJSON bytes → `geojson::parse`, then the whole road-map build (common/map.rs).
#![no_main]

#[path = "common/map.rs"]
mod common;

use labeler::map::{self, ClassRules};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(src) = map::geojson::parse(data, &ClassRules::default()) {
        common::build(&src);
    }
});
