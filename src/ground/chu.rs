//! Ground / non-ground per point, after P. Chu, S. Cho, S. Sim, K. Kwak, K. Cho, "A Fast Ground
//! Segmentation Method for 3D Point Cloud", JIPS 13(3) 2017 (restated in Chu et al., HCIS 9:17,
//! 2019), over the vertical columns of an organised cloud.
//!
//! Each column is walked from the lowest beam upwards (nearest to farthest on flat ground).
//! While in ground, a *threshold point* ends the ground run; it is decided from three features:
//! the gradient (slope angle) between consecutive points, *lost threshold points* (a run of
//! missing returns before the point) and an abnormal jump of the sensor-to-point distance.
//! After a threshold point, a *start-ground point* is the first point whose height differs
//! from the last ground point by at most `start_ground_height_m` and that does not climb the
//! previous point's face; ground resumes there.
//!
//! Lost points and distance jumps make a point *suspect* rather than an obstacle outright: the
//! point is ground only if it passes the start-ground test against the last ground point. The
//! gradient feature is decisive. See GROUND.md / the notes for measurements.

use super::GroundConfig;

/// Per-cell ground flags of an organised cloud: rows (row 0 = highest beam) × cols, xyz in the
/// sensor frame (m, z up), valid[i] false for empty cells. Returns one u8 per cell (1 ground,
/// 0 not ground or invalid). `sensor_height_m`: sensor origin above the ground under the
/// vehicle (used where the method needs a first ground reference).
pub fn segment(
    cfg: &GroundConfig,
    rows: usize,
    cols: usize,
    xyz: &[[f32; 3]],
    valid: &[bool],
    sensor_height_m: f32,
    out: &mut Vec<u8>,
) {
    let cells = rows * cols;
    out.clear();
    out.resize(cells, 0);
    if xyz.len() < cells || valid.len() < cells {
        return;
    }
    let tan_slope = cfg.max_slope_deg.to_radians().tan();
    let tan_start = cfg.start_ground_slope_deg.to_radians().tan();
    let h_start = cfg.start_ground_height_m;
    let jump = cfg.distance_jump_m;
    let lost = cfg.lost_points;
    let sensor_ref = cfg.sensor_ground_reference;
    let face_foot = cfg.face_foot_m;
    let base = cfg.gradient_baseline_m;
    // Recent ground points of the column (d, z), oldest first; the gradient is taken from the
    // latest one at least `base` nearer than the point.
    let mut hist: Vec<(f32, f32)> = Vec::with_capacity(HISTORY);
    for c in 0..cols {
        // The ground under the sensor is the first reference (previous point and last ground).
        let (mut prev_d, mut prev_z) = (0.0f32, -sensor_height_m);
        let (mut ground_d, mut ground_z) = (0.0f32, -sensor_height_m);
        hist.clear();
        hist.push((0.0, -sensor_height_m));
        let mut in_ground = true;
        let mut missing = 0u32;
        // Cell of the previous valid point when it was flagged ground.
        let mut prev_ground_cell: Option<usize> = None;
        for r in (0..rows).rev() {
            let i = r * cols + c;
            if !valid[i] {
                missing += 1;
                continue;
            }
            let [x, y, z] = xyz[i];
            let d = (x * x + y * y).sqrt();
            let dd = d - prev_d;
            let dz = z - prev_z;
            // Start-ground: near the last ground height, and not climbing the previous
            // point's face (rising from it no steeper than the slope threshold).
            let near_ground = (z - ground_z).abs() <= h_start + tan_start * (d - ground_d).max(0.0)
                || (sensor_ref && (z + sensor_height_m).abs() <= h_start);
            let start_ground = near_ground && dz <= tan_slope * dd.max(0.0);
            let is_ground = if in_ground {
                // Gradient from the anchor: steeper than the threshold, or a point no farther
                // out than the anchor, ends the ground run. With a zero baseline the anchor
                // is the previous point, as in the paper.
                let (ad, az) = hist
                    .iter()
                    .rev()
                    .find(|h| h.0 <= d - base)
                    .copied()
                    .unwrap_or(hist[0]);
                let (dda, dza) = (d - ad, z - az);
                // The step from the previous point still ends ground when it is steep by
                // more than the slope over the baseline allows (a vertical face).
                let step_steep = if base > 0.0 {
                    dd < -base || dz.abs() > tan_slope * (dd.max(0.0) + base)
                } else {
                    dd <= 0.0 || dz.abs() > tan_slope * dd
                };
                let threshold = step_steep || dda <= 0.0 || dza.abs() > tan_slope * dda;
                if threshold && dz > 0.0 && dd.abs() <= face_foot {
                    if let Some(k) = prev_ground_cell {
                        out[k] = 0;
                    }
                }
                // Lost returns or a distance jump hide what lies between: re-qualify.
                let suspect = missing >= lost || dd > jump;
                !threshold && (!suspect || start_ground)
            } else {
                start_ground
            };
            if is_ground {
                out[i] = 1;
                if !in_ground {
                    // A new ground run: its anchors are the last ground point and this one.
                    hist.clear();
                    hist.push((ground_d, ground_z));
                }
                if hist.len() == HISTORY {
                    hist.remove(0);
                }
                hist.push((d, z));
                ground_d = d;
                ground_z = z;
                prev_ground_cell = Some(i);
            } else {
                prev_ground_cell = None;
            }
            in_ground = is_ground;
            prev_d = d;
            prev_z = z;
            missing = 0;
        }
    }
}

/// Ground points kept per column for the gradient anchor.
const HISTORY: usize = 16;

#[cfg(test)]
mod tests {
    use super::*;

    const H: f32 = 1.9;

    /// A single-column "sensor" with beams at these elevations (row 0 highest), casting onto a
    /// profile z(d) given as a closed-form ray/scene intersection by the caller.
    fn column(
        elev_deg: &[f32],
        hit: impl Fn(f32) -> Option<(f32, f32)>,
    ) -> (Vec<[f32; 3]>, Vec<bool>) {
        let mut xyz = Vec::new();
        let mut valid = Vec::new();
        for &e in elev_deg {
            match hit(e) {
                Some((d, z)) => {
                    xyz.push([d, 0.0, z]);
                    valid.push(true);
                }
                None => {
                    xyz.push([0.0; 3]);
                    valid.push(false);
                }
            }
        }
        (xyz, valid)
    }

    fn elevations() -> Vec<f32> {
        // 16 beams from +2° down to -25°, row 0 highest.
        (0..16).map(|i| 2.0 - 27.0 * i as f32 / 15.0).collect()
    }

    /// Flat ground at z = -H, a box face at d = box_d from 0 to box_h high (above ground),
    /// nothing beyond 100 m.
    fn plane_and_box(e_deg: f32, box_d: f32, box_h: f32) -> Option<(f32, f32)> {
        let t = e_deg.to_radians().tan();
        // Box face first: z on the ray at d = box_d.
        let z_face = t * box_d;
        if z_face >= -H && z_face <= -H + box_h {
            return Some((box_d, z_face));
        }
        if t < 0.0 {
            let d = H / -t;
            if d < box_d {
                return Some((d, -H));
            }
            // Beyond the box: ground behind it (the ray passed above the box top).
            if d < 100.0 {
                return Some((d, -H));
            }
        }
        None
    }

    fn run(xyz: &[[f32; 3]], valid: &[bool]) -> Vec<u8> {
        let mut out = Vec::new();
        segment(
            &GroundConfig::default(),
            xyz.len(),
            1,
            xyz,
            valid,
            H,
            &mut out,
        );
        out
    }

    #[test]
    fn flat_plane_and_box() {
        let el = elevations();
        let (xyz, valid) = column(&el, |e| plane_and_box(e, 15.0, 1.5));
        let out = run(&xyz, &valid);
        for i in 0..el.len() {
            if !valid[i] {
                assert_eq!(out[i], 0);
                continue;
            }
            // Face hits within start_ground_height_m of the ground cannot be told from it by
            // gradient or height; only the higher ones must be obstacles.
            let on_box = xyz[i][0] == 15.0 && xyz[i][2] > -H + 1e-4;
            if !on_box {
                assert_eq!(out[i], 1, "ground row {i} {:?}", xyz[i]);
            } else if xyz[i][2] > -H + 0.2 {
                assert_eq!(out[i], 0, "box row {i} {:?}", xyz[i]);
            }
        }
        assert!(out.iter().filter(|&&f| f == 0).count() >= 2);
    }

    #[test]
    fn ground_resumes_behind_a_low_box() {
        // A 0.5 m box at 6 m: beams passing over it land on ground far behind.
        let el = elevations();
        let (xyz, valid) = column(&el, |e| plane_and_box(e, 6.0, 0.5));
        let out = run(&xyz, &valid);
        let behind: Vec<usize> = (0..el.len())
            .filter(|&i| valid[i] && xyz[i][0] > 6.0)
            .collect();
        assert!(!behind.is_empty());
        for i in behind {
            assert_eq!(out[i], 1, "ground behind the box, row {i}");
        }
        for i in 0..el.len() {
            if valid[i] && xyz[i][0] == 6.0 && xyz[i][2] > -H + 0.2 {
                assert_eq!(out[i], 0, "box face, row {i}");
            }
        }
    }

    #[test]
    fn slope_below_threshold_stays_ground() {
        // Ground rising at 6° from d = 3 m (below the 10° threshold): z = -H + (d-3)·tan 6°.
        let s = 6f32.to_radians().tan();
        let el: Vec<f32> = elevations().into_iter().filter(|&e| e < -1.0).collect();
        let (xyz, valid) = column(&el, |e| {
            let t = e.to_radians().tan();
            // Flat part: d = H / -t when d < 3; ramp: t·d = -H + (d-3)s → d = (-H - 3s)/(t - s).
            if t < 0.0 && H / -t < 3.0 {
                return Some((H / -t, -H));
            }
            let d = (-H - 3.0 * s) / (t - s);
            (d > 0.0 && d < 100.0).then(|| (d, -H + (d - 3.0) * s))
        });
        let out = run(&xyz, &valid);
        for i in 0..el.len() {
            assert_eq!(out[i], valid[i] as u8, "row {i} {:?}", xyz[i]);
        }
        // The same ramp at 20° is not ground past its foot.
        let s = 20f32.to_radians().tan();
        let (xyz, valid) = column(&el, |e| {
            let t = e.to_radians().tan();
            if t < 0.0 && H / -t < 3.0 {
                return Some((H / -t, -H));
            }
            let d = (-H - 3.0 * s) / (t - s);
            (d > 0.0 && d < 100.0).then(|| (d, -H + (d - 3.0) * s))
        });
        let out = run(&xyz, &valid);
        let steep: Vec<usize> = (0..el.len())
            .filter(|&i| valid[i] && xyz[i][2] > -H + 0.5)
            .collect();
        assert!(!steep.is_empty());
        for i in steep {
            assert_eq!(out[i], 0, "steep ramp, row {i}");
        }
    }

    #[test]
    fn curb_step() {
        // Road at -H up to 8 m, a vertical curb face, sidewalk 0.12 m higher beyond.
        let curb = 0.12;
        let el = elevations();
        let hit = |e: f32| {
            let t = e.to_radians().tan();
            if t >= 0.0 {
                return None;
            }
            let d = H / -t;
            if d < 8.0 {
                return Some((d, -H));
            }
            let z = t * 8.0;
            if z <= -H + curb {
                return Some((8.0, z));
            }
            Some(((H - curb) / -t, -H + curb))
        };
        let (xyz, valid) = column(&el, hit);
        let out = run(&xyz, &valid);
        // Road is ground; the first point past the step is its threshold point, and the
        // sidewalk resumes as ground after it (the step is below start_ground_height_m).
        let mut sidewalk = 0;
        for i in (0..el.len()).rev() {
            if !valid[i] {
                continue;
            }
            if (xyz[i][2] + H).abs() < 1e-4 {
                assert_eq!(out[i], 1, "road row {i} {:?}", xyz[i]);
            } else if (xyz[i][2] + H - curb).abs() < 1e-4 {
                sidewalk += 1;
                if sidewalk > 1 {
                    assert_eq!(out[i], 1, "sidewalk row {i} {:?}", xyz[i]);
                }
            }
        }
        assert!(sidewalk >= 3, "{sidewalk} sidewalk points");
        // A 0.4 m step (a wall foot) is not ground beyond.
        let wall = 0.4;
        let (xyz, valid) = column(&el, |e| {
            let t = e.to_radians().tan();
            if t >= 0.0 {
                return None;
            }
            let d = H / -t;
            if d < 8.0 {
                return Some((d, -H));
            }
            let z = t * 8.0;
            if z <= -H + wall {
                return Some((8.0, z));
            }
            Some(((H - wall) / -t, -H + wall))
        });
        let out = run(&xyz, &valid);
        for i in 0..el.len() {
            if valid[i] && xyz[i][2] > -H + 0.05 {
                assert_eq!(out[i], 0, "above the 0.4 m step, row {i} {:?}", xyz[i]);
            }
        }
    }

    #[test]
    fn lost_points_require_start_ground() {
        let el = elevations();
        // Flat ground, with beams 4–6 (counted from the bottom) lost; the next point is 1 m
        // higher (an obstacle top seen across the gap): not ground, though its gradient over
        // the long gap is small.
        let n = el.len();
        let (mut xyz, mut valid) = column(&el, |e| plane_and_box(e, 1e9, 0.0));
        for k in 4..7 {
            valid[n - 1 - k] = false;
        }
        let up = n - 1 - 7;
        assert!(valid[up]);
        xyz[up][2] += 1.0;
        xyz[up][0] += 40.0;
        let out = run(&xyz, &valid);
        assert_eq!(out[up], 0, "suspect point 1 m above the last ground");
        // Without the raise, the point after the gap is ground again.
        let (mut xyz, mut valid) = column(&el, |e| plane_and_box(e, 1e9, 0.0));
        for k in 4..7 {
            valid[n - 1 - k] = false;
        }
        let _ = &mut xyz;
        let out = run(&xyz, &valid);
        for i in 0..n {
            assert_eq!(out[i], valid[i] as u8, "row {i}");
        }
    }

    #[test]
    fn all_invalid_column_and_short_input() {
        let mut out = vec![7u8; 3];
        let xyz = vec![[1.0, 0.0, -H]; 8];
        let valid = vec![false; 8];
        segment(&GroundConfig::default(), 4, 2, &xyz, &valid, H, &mut out);
        assert_eq!(out, vec![0; 8]);
        // Buffers shorter than rows × cols: all zero, no panic.
        segment(&GroundConfig::default(), 4, 4, &xyz, &valid, H, &mut out);
        assert_eq!(out, vec![0; 16]);
    }

    #[test]
    fn face_foot_is_not_ground() {
        // Flat ground, a wall at 20 m whose lowest hit is 3 cm above its foot: by gradient and
        // height that hit looks like ground; the next hit up the same face reveals it.
        let el = [-4.0f32, -4.8, -5.5, -6.5, -8.0, -12.0, -25.0];
        let wall_d = 20.0;
        let mut xyz: Vec<[f32; 3]> = el
            .iter()
            .map(|e| {
                let t = e.to_radians().tan();
                let d = H / -t;
                if d < wall_d {
                    [d, 0.0, -H]
                } else {
                    [wall_d, 0.0, t * wall_d]
                }
            })
            .collect();
        // Beam -5.5° hits the ground at 19.7 m; make the -4.8° beam the wall's foot hit.
        xyz[1] = [wall_d + 0.01, 0.0, -H + 0.03];
        let valid = vec![true; el.len()];
        let out = run(&xyz, &valid);
        assert_eq!(out[1], 0, "foot of the wall");
        assert_eq!(out[0], 0, "wall");
        assert!(out[2..].iter().all(|&f| f == 1), "{out:?}");
        let paper = GroundConfig {
            face_foot_m: 0.0,
            ..Default::default()
        };
        let mut out = Vec::new();
        segment(&paper, el.len(), 1, &xyz, &valid, H, &mut out);
        assert_eq!(out[1], 1, "without the deviation the foot is ground");
    }

    #[test]
    fn sensor_ground_reference_finds_road_beyond_a_raised_verge() {
        // Road to 10 m, a grass verge rising at 4 % to 0.5 m (ground: gentle), a drop at 30 m
        // back to road level. Ray-marched profile.
        let z_of = |d: f32| {
            if d < 10.0 {
                -H
            } else if d < 30.0 {
                -H + (0.04 * (d - 10.0)).min(0.5)
            } else {
                -H
            }
        };
        let el: Vec<f32> = (0..24).map(|i| -0.3 - 0.35 * i as f32).collect();
        let (xyz, valid) = column(&el, |e| {
            let t = e.to_radians().tan();
            let mut d = 0.5f32;
            while d < 150.0 {
                if t * d <= z_of(d) {
                    return Some((d, z_of(d)));
                }
                d += 0.002;
            }
            None
        });
        let beyond: Vec<usize> = (0..el.len())
            .filter(|&i| valid[i] && xyz[i][0] > 30.5)
            .collect();
        assert!(!beyond.is_empty());
        let out = run(&xyz, &valid);
        for &i in &beyond {
            assert_eq!(out[i], 1, "road beyond the verge, row {i} {:?}", xyz[i]);
        }
        let paper = GroundConfig {
            sensor_ground_reference: false,
            ..Default::default()
        };
        let mut out = Vec::new();
        segment(&paper, el.len(), 1, &xyz, &valid, H, &mut out);
        // The paper's last ground point is the verge top, 0.5 m above the road beyond.
        assert_eq!(out[beyond[beyond.len() - 1]], 0, "{out:?}");
    }
}
