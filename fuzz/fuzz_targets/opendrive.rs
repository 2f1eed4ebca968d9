//! OpenDRIVE bytes → `read_document`, every road's pose, each lane section's tessellation (stations in order) and
//! lane polygons, then `opendrive::parse` through the whole road-map build (common/map.rs).
//! Errors are fine; panics, non-finite geometry from finite input and hangs are findings.
#![no_main]

#[path = "common/map.rs"]
mod common;

use labeler::map::{self, opendrive, ClassRules};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(doc) = opendrive::read_document(data) else {
        return;
    };
    for road in doc.roads.iter().take(16) {
        let _ = road.pose(0.0);
        let _ = road.pose(road.length * 0.5);
        for k in 0..road.sections.len().min(8) {
            let stations = road.tessellate(k);
            assert!(!stations.is_empty());
            assert!(stations
                .windows(2)
                .all(|w| w[0].0 <= w[1].0 || w[1].0.is_nan()));
        }
        let _ = opendrive::lane_polygons(road);
    }
    if let Ok(src) = map::opendrive::parse(data, &ClassRules::default()) {
        common::build(&src);
    }
});
