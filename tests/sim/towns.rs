//! Every town is drivable: the ego route lies on mapped road and no obstacle stands on it.

use labeler::sim::{self, scene::Shape, town::LaneKind, SimConfig};

#[test]
fn routes_lie_on_mapped_road_and_are_clear_of_obstacles() {
    let cfg = SimConfig {
        cell_m: 0.4,
        ..SimConfig::default()
    };
    for (name, _) in sim::town::TOWNS {
        for seed in [1, 2] {
            let w = sim::build_world(name, seed, &cfg).unwrap();
            let g = &w.scene.ground;
            for p in &w.town.route {
                assert!(
                    g.is_mapped(p[0], p[1]),
                    "{name}/{seed}: route point {p:?} off the map"
                );
                for q in &w.scene.prims {
                    let (c, r) = match q.shape {
                        Shape::Box { c, hx, hy, .. } => (c, hx.max(hy)),
                        Shape::Cyl { c, r } => (c, r),
                    };
                    let d = ((c[0] - p[0]).powi(2) + (c[1] - p[1]).powi(2)).sqrt();
                    assert!(
                        d > r.min(3.0) + 1.0,
                        "{name}/{seed}: obstacle at {c:?} on the route"
                    );
                }
            }
            let kinds = w.scene.prims.len();
            assert!(kinds > 50, "{name}/{seed}: only {kinds} objects");
            assert_eq!(
                w.town.lanelets.iter().any(|l| l.kind == LaneKind::Bus),
                name == "busway",
                "{name}"
            );
        }
    }
}
