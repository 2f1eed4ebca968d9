//! Lanelet2 OSM reader on arbitrary bytes: errors are fine, panics are not. When the bytes
//! parse, the whole build path (local projection, union, R-tree, one query) must not panic.
#![no_main]

use labeler::geo::Projector;
use labeler::map::{self, ClassRules, RoadMap};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(src) = map::lanelet2::parse(data, &ClassRules::default()) else {
        return;
    };
    let Ok(p) = Projector::new("local", src.extent()) else {
        return;
    };
    let Ok(features) = src.project(&p) else {
        return;
    };
    if let Ok(road) = RoadMap::build(&features) {
        let _ = road.query([0.0, 0.0]);
    }
});
