//! Simulator truth for the road-grid tests: the LiDAR pose of a truth scan and the moving
//! vehicles' boxes (shared by tests/mapper_sim.rs and tests/roadmap_sim.rs).

use labeler::motion::Iso3;
use labeler::sim::scene::Shape;
use labeler::sim::{self, truth};

/// Map ← LiDAR at the scan start.
fn lidar_in_map(row: &truth::ScanTruthRow) -> Iso3 {
    Iso3::from_quat(row.lidar_quat_xyzw, row.lidar_xyz_m)
}

/// Map → LiDAR frame at the scan start.
pub fn to_lidar(row: &truth::ScanTruthRow, p: [f64; 3]) -> [f64; 3] {
    lidar_in_map(row).inverse().apply(p)
}

/// LiDAR frame (x, y on the sensor plane) → map (x, y) at the scan start.
pub fn lidar_to_map_xy(row: &truth::ScanTruthRow, p: [f64; 2]) -> [f64; 2] {
    let q = lidar_in_map(row).apply([p[0], p[1], 0.0]);
    [q[0], q[1]]
}

/// A truth vehicle box: centre, (cos, sin) of its yaw and half sizes (map frame).
#[derive(Clone, Copy)]
pub struct BoxMap {
    pub c: [f64; 2],
    pub cos: f64,
    pub sin: f64,
    pub hx: f64,
    pub hy: f64,
}

impl BoxMap {
    pub fn contains(&self, p: [f64; 2], margin: f64) -> bool {
        let (dx, dy) = (p[0] - self.c[0], p[1] - self.c[1]);
        let u = self.cos * dx + self.sin * dy;
        let v = -self.sin * dx + self.cos * dy;
        u.abs() <= self.hx + margin && v.abs() <= self.hy + margin
    }

    pub fn corners(&self) -> [[f64; 2]; 4] {
        [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)].map(|(a, b)| {
            let (u, v) = (a * self.hx, b * self.hy);
            [
                self.c[0] + self.cos * u - self.sin * v,
                self.c[1] + self.sin * u + self.cos * v,
            ]
        })
    }
}

/// The moving vehicles' boxes at `t_s` (the simulator's own traffic model).
pub fn vehicle_boxes(world: &sim::World, t_s: f64) -> Vec<BoxMap> {
    world
        .traffic
        .prims(t_s, &world.scene)
        .iter()
        .filter_map(|p| match p.shape {
            Shape::Box {
                c,
                cos,
                sin,
                hx,
                hy,
            } => Some(BoxMap {
                c,
                cos,
                sin,
                hx,
                hy,
            }),
            _ => None,
        })
        .collect()
}
