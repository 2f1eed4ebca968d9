//! Ego motion along the route, the moving traffic, and the LiDAR sweep with motion during it.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::lidar::{self, Block, Channel, ReturnMode, BLOCKS, LASERS};
use super::scene::{Class, Material, Prim, Scene};
use super::town::P2;

/// Planar state of the vehicle on its route at one time.
#[derive(Debug, Clone, Copy)]
pub struct State2 {
    pub x_m: f64,
    pub y_m: f64,
    /// ENU yaw, rad, counter-clockwise from east.
    pub yaw_rad: f64,
    pub speed_mps: f64,
    pub yaw_rate_rps: f64,
}

/// Closed route with a speed profile: curvature-limited, acceleration-limited.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pts: Vec<P2>,
    yaw: Vec<f64>,
    kappa: Vec<f64>,
    v: Vec<f64>,
    /// Time at each sample, s, from the start of a lap.
    t: Vec<f64>,
    pub lap_s: f64,
}

impl Trajectory {
    /// `route` closed, sampled about every metre; speeds in m/s, accelerations in m/s².
    pub fn new(route: &[P2], v_max: f64, a_lat: f64, a_long: f64) -> Trajectory {
        let n = route.len();
        let seg = |i: usize| {
            let (a, b) = (route[i % n], route[(i + 1) % n]);
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
        };
        let yaw: Vec<f64> = (0..n)
            .map(|i| {
                let (a, b) = (route[(i + n - 1) % n], route[(i + 1) % n]);
                (b[1] - a[1]).atan2(b[0] - a[0])
            })
            .collect();
        let raw_k: Vec<f64> = (0..n)
            .map(|i| {
                let dy = wrap(yaw[(i + 1) % n] - yaw[(i + n - 1) % n]);
                dy / (seg(i + n - 1) + seg(i)).max(1e-6)
            })
            .collect();
        // Curvature smoothed over ±4 m: a speed profile does not follow polyline noise.
        let kappa: Vec<f64> = (0..n)
            .map(|i| (0..9).map(|k| raw_k[(i + n + k - 4) % n]).sum::<f64>() / 9.0)
            .collect();
        let mut v: Vec<f64> = kappa
            .iter()
            .map(|k| v_max.min((a_lat / k.abs().max(1e-9)).sqrt()))
            .collect();
        for _ in 0..2 {
            for i in 0..2 * n {
                let (a, b) = (i % n, (i + 1) % n);
                v[b] = v[b].min((v[a] * v[a] + 2.0 * a_long * seg(a)).sqrt());
            }
            for i in (0..2 * n).rev() {
                let (a, b) = (i % n, (i + 1) % n);
                v[a] = v[a].min((v[b] * v[b] + 2.0 * a_long * seg(a)).sqrt());
            }
        }
        let mut t = vec![0.0; n + 1];
        for i in 0..n {
            t[i + 1] = t[i] + 2.0 * seg(i) / (v[i] + v[(i + 1) % n]);
        }
        let lap_s = t[n];
        Trajectory {
            pts: route.to_vec(),
            yaw,
            kappa,
            v,
            t,
            lap_s,
        }
    }

    pub fn state(&self, t_s: f64) -> State2 {
        let n = self.pts.len();
        let tl = t_s.rem_euclid(self.lap_s);
        let i = self
            .t
            .partition_point(|&x| x <= tl)
            .saturating_sub(1)
            .min(n - 1);
        let j = (i + 1) % n;
        let dt = self.t[i + 1] - self.t[i];
        let (vi, vj) = (self.v[i], self.v[j]);
        // Constant acceleration inside a segment: distance fraction from elapsed time.
        let tau = tl - self.t[i];
        let d = vi * tau + 0.5 * (vj - vi) / dt.max(1e-9) * tau * tau;
        let len = 0.5 * (vi + vj) * dt;
        let f = (d / len.max(1e-12)).clamp(0.0, 1.0);
        let (a, b) = (self.pts[i], self.pts[j]);
        let speed = vi + (vj - vi) * (tau / dt.max(1e-9));
        let yaw = self.yaw[i] + wrap(self.yaw[j] - self.yaw[i]) * f;
        let k = self.kappa[i] + (self.kappa[j] - self.kappa[i]) * f;
        State2 {
            x_m: a[0] + (b[0] - a[0]) * f,
            y_m: a[1] + (b[1] - a[1]) * f,
            yaw_rad: wrap(yaw),
            speed_mps: speed,
            yaw_rate_rps: k * speed,
        }
    }
}

pub fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Full 3-D pose: rotation matrix (body → map) and translation.
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    pub r: [[f64; 3]; 3],
    pub p: [f64; 3],
}

impl Pose {
    pub fn from_rpy(roll: f64, pitch: f64, yaw: f64, p: [f64; 3]) -> Pose {
        let (cr, sr) = (roll.cos(), roll.sin());
        let (cp, sp) = (pitch.cos(), pitch.sin());
        let (cy, sy) = (yaw.cos(), yaw.sin());
        Pose {
            r: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            p,
        }
    }
    pub fn rot(&self, v: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
        ]
    }
    pub fn apply(&self, v: [f64; 3]) -> [f64; 3] {
        let q = self.rot(v);
        [q[0] + self.p[0], q[1] + self.p[1], q[2] + self.p[2]]
    }
    pub fn compose(&self, o: &Pose) -> Pose {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = (0..3).map(|k| self.r[i][k] * o.r[k][j]).sum();
            }
        }
        Pose {
            r,
            p: self.apply(o.p),
        }
    }
    pub fn yaw(&self) -> f64 {
        self.r[1][0].atan2(self.r[0][0])
    }
    pub fn pitch(&self) -> f64 {
        (-self.r[2][0]).asin()
    }
    /// Unit quaternion (x, y, z, w), from the largest of w, x, y, z (Shepperd): from w
    /// alone, headings near ±180° (w near 0) gave quaternions far from unit.
    pub fn quaternion(&self) -> [f64; 4] {
        let r = &self.r;
        if r[0][0] + r[1][1] + r[2][2] > 0.0 {
            let w = (1.0 + r[0][0] + r[1][1] + r[2][2]).sqrt() / 2.0;
            return [
                (r[2][1] - r[1][2]) / (4.0 * w),
                (r[0][2] - r[2][0]) / (4.0 * w),
                (r[1][0] - r[0][1]) / (4.0 * w),
                w,
            ];
        }
        let i = if r[0][0] >= r[1][1] && r[0][0] >= r[2][2] {
            0
        } else if r[1][1] >= r[2][2] {
            1
        } else {
            2
        };
        let (j, k) = ((i + 1) % 3, (i + 2) % 3);
        let s = (1.0 + r[i][i] - r[j][j] - r[k][k]).sqrt() * 2.0;
        let mut q = [0.0; 4];
        q[i] = 0.25 * s;
        q[j] = (r[j][i] + r[i][j]) / s;
        q[k] = (r[k][i] + r[i][k]) / s;
        q[3] = (r[k][j] - r[j][k]) / s;
        q
    }
}

/// Something that gives the vehicle's base_link pose at a time (s since the drive start).
pub trait Motion {
    fn base_pose(&self, t_s: f64) -> Pose;
}

/// Vehicle on a route over a scene: z and pitch follow the ground under the wheels.
pub struct RouteMotion<'a> {
    pub traj: &'a Trajectory,
    pub scene: &'a Scene,
    pub wheelbase_m: f64,
}

impl Motion for RouteMotion<'_> {
    fn base_pose(&self, t_s: f64) -> Pose {
        let s = self.traj.state(t_s);
        let (c, sn) = (s.yaw_rad.cos(), s.yaw_rad.sin());
        let hb = self.wheelbase_m / 2.0;
        let g = &self.scene.ground;
        let hf = g.height_smooth(s.x_m + c * hb, s.y_m + sn * hb);
        let hr = g.height_smooth(s.x_m - c * hb, s.y_m - sn * hb);
        let pitch = -((hf - hr) / self.wheelbase_m).atan();
        Pose::from_rpy(0.0, pitch, s.yaw_rad, [s.x_m, s.y_m, 0.5 * (hf + hr)])
    }
}

/// Straight constant-velocity motion (tests: motion distortion against the closed form).
pub struct Linear {
    pub p0: [f64; 3],
    pub yaw_rad: f64,
    pub speed_mps: f64,
}

impl Motion for Linear {
    fn base_pose(&self, t_s: f64) -> Pose {
        let (c, s) = (self.yaw_rad.cos(), self.yaw_rad.sin());
        let d = self.speed_mps * t_s;
        Pose::from_rpy(
            0.0,
            0.0,
            self.yaw_rad,
            [self.p0[0] + c * d, self.p0[1] + s * d, self.p0[2]],
        )
    }
}

/// Vehicles driving closed paths at constant speed.
#[derive(Debug, Clone)]
pub struct Traffic {
    pub paths: Vec<(Trajectory, f64)>,
}

impl Traffic {
    /// Boxes at time `t_s`.
    pub fn prims(&self, t_s: f64, scene: &Scene) -> Vec<Prim> {
        self.paths
            .iter()
            .map(|(tr, t0)| {
                let s = tr.state(t_s + t0);
                let z = scene.ground.height_at(s.x_m, s.y_m);
                Prim::boxed(
                    [s.x_m, s.y_m],
                    s.yaw_rad,
                    4.6,
                    1.85,
                    z + 0.2,
                    z + 1.55,
                    Material::VehiclePaint,
                )
            })
            .collect()
    }
}

/// LiDAR parameters (plain values, taken from the `[sim]` config).
#[derive(Debug, Clone, Copy)]
pub struct LidarParams {
    pub rpm: f64,
    pub mode: ReturnMode,
    pub range_noise_m: f64,
    pub max_range_m: f64,
    pub min_range_m: f64,
    /// Below this angle between beam and surface there is no return, degrees.
    pub grazing_min_deg: f64,
    /// Probability that a beam through foliage gives a second (last) return.
    pub foliage_pass: f64,
}

/// Per-point truth of one returned echo.
#[derive(Debug, Clone, Copy)]
pub struct PointTruth {
    pub packet: u32,
    pub block: u8,
    pub laser: u8,
    /// 0 single return, 1 last (dual), 2 strongest (dual).
    pub return_kind: u8,
    /// Firing sequence index inside the scan.
    pub sequence: u32,
    pub stamp_ns: i64,
    /// Rotor azimuth at the firing time, degrees in [0, 360).
    pub azimuth_deg: f64,
    pub azimuth_block_cdeg: u16,
    pub distance_raw: u16,
    pub range_true_m: f64,
    pub range_noisy_m: f64,
    pub intensity: u8,
    pub point_map: [f64; 3],
    pub class: Class,
    pub material: Material,
    pub on_map_road: bool,
}

/// One rotation: the packets and the truth of every returned echo.
#[derive(Debug, Clone)]
pub struct ScanOut {
    pub index: u64,
    pub packets: Vec<([u8; crate::recording::VELODYNE_PACKET_LEN], i64)>,
    pub points: Vec<PointTruth>,
    pub start_ns: i64,
    pub end_ns: i64,
}

/// Generates consecutive rotations: firing sequences every 55.296 µs from `start_ns`,
/// rotor azimuth growing at `rpm`, scans cut where the first block's azimuth wraps past 0°.
pub struct Sweep {
    pub params: LidarParams,
    /// base_link → lidar.
    pub extrinsic: Pose,
    pub start_ns: i64,
    pub phase_deg: f64,
    next_packet: u64,
    rng: ChaCha8Rng,
}

const SEQ_NS: i64 = 55_296;
const PAIR_NS: i64 = 2_304;

impl Sweep {
    pub fn new(
        params: LidarParams,
        extrinsic: Pose,
        start_ns: i64,
        phase_deg: f64,
        rng: ChaCha8Rng,
    ) -> Sweep {
        Sweep {
            params,
            extrinsic,
            start_ns,
            phase_deg,
            next_packet: 0,
            rng,
        }
    }

    fn seqs_per_packet(&self) -> u64 {
        (BLOCKS / self.params.mode.blocks_per_sequence()) as u64
    }
    /// Unwrapped rotor azimuth (degrees) at `dt_ns` after the start.
    fn azimuth(&self, dt_ns: i64) -> f64 {
        self.phase_deg + self.params.rpm * 6.0 * dt_ns as f64 * 1e-9
    }
    fn scan_of_packet(&self, p: u64) -> u64 {
        let dt = (p * self.seqs_per_packet()) as i64 * SEQ_NS;
        (self.azimuth(dt) / 360.0).floor() as u64
    }

    /// Simulate the next full rotation.
    pub fn next_scan(&mut self, scene: &Scene, motion: &dyn Motion, traffic: &Traffic) -> ScanOut {
        let scan = self.scan_of_packet(self.next_packet);
        let mut out = ScanOut {
            index: scan,
            packets: Vec::new(),
            points: Vec::new(),
            start_ns: 0,
            end_ns: 0,
        };
        let spp = self.seqs_per_packet();
        let bps = self.params.mode.blocks_per_sequence();
        // σ is checked by SimConfig::validate; a NaN σ would give no noise rather than a panic.
        let noise = Normal::new(0.0, self.params.range_noise_m).ok();
        let inten = Normal::new(0.0, 2.0).ok();
        let first_seq_of_scan = self.next_packet * spp;
        out.start_ns = self.start_ns + first_seq_of_scan as i64 * SEQ_NS;
        while self.scan_of_packet(self.next_packet) == scan {
            let p = self.next_packet;
            let packet_in_scan = out.packets.len() as u32;
            let t_pkt = (p * spp) as i64 * SEQ_NS;
            let dynamic = traffic.prims(t_pkt as f64 * 1e-9, scene);
            let mut blocks = [Block::default(); BLOCKS];
            for s in 0..spp {
                let t_seq = t_pkt + s as i64 * SEQ_NS;
                let ts = t_seq as f64 * 1e-9;
                let pose = motion.base_pose(ts).compose(&self.extrinsic);
                let pose2 = motion.base_pose(ts + 1e-3).compose(&self.extrinsic);
                let vel = [
                    (pose2.p[0] - pose.p[0]) * 1e3,
                    (pose2.p[1] - pose.p[1]) * 1e3,
                    (pose2.p[2] - pose.p[2]) * 1e3,
                ];
                let az_block = self.azimuth(t_seq).rem_euclid(360.0);
                let az_cdeg = ((az_block * 100.0).round() as u32 % 36000) as u16;
                for b in 0..bps {
                    blocks[s as usize * bps + b].azimuth_cdeg = az_cdeg;
                }
                for laser in 0..LASERS {
                    let dt = PAIR_NS * (laser / 2) as i64;
                    let az = self.azimuth(t_seq + dt).rem_euclid(360.0);
                    let ds = lidar::beam_dir_sensor(laser, az);
                    let d = pose.rot(ds);
                    let f = dt as f64 * 1e-9;
                    let o = [
                        pose.p[0] + vel[0] * f,
                        pose.p[1] + vel[1] * f,
                        pose.p[2] + vel[2] * f,
                    ];
                    let echoes = self.echoes(scene, o, d, &dynamic);
                    // Wire order: single mode one block; dual mode last then strongest.
                    let kinds: &[(usize, u8)] = match self.params.mode {
                        ReturnMode::Dual => &[(1, 1), (0, 2)],
                        ReturnMode::Last => &[(1, 0)],
                        ReturnMode::Strongest => &[(0, 0)],
                    };
                    for (b, &(which, kind)) in kinds.iter().enumerate() {
                        let Some(h) = echoes[which].or(echoes[0]) else {
                            continue;
                        };
                        let r_noisy = h.t_m + noise.map_or(0.0, |n| n.sample(&mut self.rng));
                        if r_noisy < self.params.min_range_m {
                            continue;
                        }
                        let Some(raw) = lidar::quantise_range(r_noisy) else {
                            continue;
                        };
                        let cos_inc = dot(h.normal, d).abs();
                        let refl = h.material.reflectivity() * (0.3 + 0.7 * cos_inc)
                            + inten.map_or(0.0, |n| n.sample(&mut self.rng));
                        let intensity = refl.round().clamp(1.0, 255.0) as u8;
                        let blk = s as usize * bps + b;
                        blocks[blk].channels[laser] = Channel {
                            distance_raw: raw,
                            reflectivity: intensity,
                        };
                        out.points.push(PointTruth {
                            packet: packet_in_scan,
                            block: blk as u8,
                            laser: laser as u8,
                            return_kind: kind,
                            sequence: (p * spp + s - first_seq_of_scan) as u32,
                            stamp_ns: self.start_ns + t_seq + dt,
                            azimuth_deg: az,
                            azimuth_block_cdeg: az_cdeg,
                            distance_raw: raw,
                            range_true_m: h.t_m,
                            range_noisy_m: r_noisy,
                            intensity,
                            point_map: h.point,
                            class: h.class,
                            material: h.material,
                            on_map_road: h.on_map_road,
                        });
                    }
                }
            }
            let stamp_ns = self.start_ns + t_pkt;
            let us_of_hour = (stamp_ns.rem_euclid(3_600_000_000_000) / 1000) as u32;
            out.packets.push((
                lidar::encode_packet(&blocks, us_of_hour, self.params.mode),
                stamp_ns,
            ));
            self.next_packet += 1;
        }
        out.end_ns = self.start_ns + (self.next_packet * spp) as i64 * SEQ_NS;
        out
    }

    /// [strongest, last] echo of one beam; None where the beam returns nothing.
    fn echoes(
        &mut self,
        scene: &Scene,
        o: [f64; 3],
        d: [f64; 3],
        dynamic: &[Prim],
    ) -> [Option<super::scene::Hit>; 2] {
        let p = self.params;
        let Some(h) = scene.cast(o, d, p.max_range_m, dynamic) else {
            return [None, None];
        };
        let grazing = dot(h.normal, d).abs().asin().to_degrees();
        if h.material == Material::Glass || grazing < p.grazing_min_deg {
            return [None, None];
        }
        let mut last = None;
        if h.material == Material::Foliage && self.rng.random_bool(p.foliage_pass.clamp(0.0, 1.0)) {
            let o2 = [
                h.point[0] + d[0] * 0.3,
                h.point[1] + d[1] * 0.3,
                h.point[2] + d[2] * 0.3,
            ];
            if let Some(mut h2) = scene.cast(o2, d, p.max_range_m - h.t_m - 0.3, dynamic) {
                let g2 = dot(h2.normal, d).abs().asin().to_degrees();
                if h2.material != Material::Glass && g2 >= p.grazing_min_deg {
                    h2.t_m += h.t_m + 0.3;
                    last = Some(h2);
                }
            }
        }
        [Some(h), last]
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use super::Pose;

    /// Rotation of `q` (x, y, z, w) applied to `v`, from the quaternion alone.
    fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        let [x, y, z, w] = q;
        let t = [
            2.0 * (y * v[2] - z * v[1]),
            2.0 * (z * v[0] - x * v[2]),
            2.0 * (x * v[1] - y * v[0]),
        ];
        [
            v[0] + w * t[0] + (y * t[2] - z * t[1]),
            v[1] + w * t[1] + (z * t[0] - x * t[2]),
            v[2] + w * t[2] + (x * t[1] - y * t[0]),
        ]
    }

    #[test]
    fn quaternion_is_unit_and_rotates_as_the_matrix_at_every_heading() {
        for roll in [0.0, 0.3, -2.9] {
            for pitch in [0.0, -0.05, 0.7] {
                for k in -1800..=1800 {
                    let yaw = (k as f64 / 10.0).to_radians();
                    let p = Pose::from_rpy(roll, pitch, yaw, [0.0; 3]);
                    let q = p.quaternion();
                    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                    assert!((n - 1.0).abs() < 1e-12, "yaw {yaw}: |q| = {n}");
                    for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] {
                        let (a, b) = (rotate(q, v), p.rot(v));
                        for i in 0..3 {
                            assert!((a[i] - b[i]).abs() < 1e-12, "yaw {yaw}: {a:?} vs {b:?}");
                        }
                    }
                }
            }
        }
    }
}
