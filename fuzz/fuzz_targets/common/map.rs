//! Shared by the map targets: a parsed `SourceMap` through the whole build path (local
//! projection, projection of every feature, union, R-tree, queries), with invariants.

use labeler::geo::Projector;
use labeler::map::{RoadMap, SourceMap};

pub fn build(src: &SourceMap) {
    let Ok(p) = Projector::new("local", src.extent()) else {
        return;
    };
    let Ok(features) = src.project(&p) else {
        return;
    };
    let Ok(road) = RoadMap::build(&features) else {
        return;
    };
    let [x0, y0, x1, y1] = road.extent_m();
    let mut pts = vec![
        [0.0, 0.0],
        [x0, y0],
        [x1, y1],
        [(x0 + x1) / 2.0, (y0 + y1) / 2.0],
    ];
    pts.retain(|p| p[0].is_finite() && p[1].is_finite());
    let mut out = Vec::new();
    road.query_batch(&pts, &mut out);
    assert_eq!(out.len(), pts.len());
    for (p, q) in pts.iter().zip(&out) {
        assert_eq!(format!("{:?}", road.query(*p)), format!("{q:?}"));
    }
}
