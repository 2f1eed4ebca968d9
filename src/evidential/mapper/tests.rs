use super::*;
use crate::evidential::combine;
use crate::evidential::mass::Mass;
use crate::grid::GridSpec;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn mass(r: f64, n: f64) -> Mass {
    Mass {
        road: r,
        not_road: n,
        omega: 1.0 - r - n,
    }
}

fn random_mass(rng: &mut ChaCha8Rng) -> Mass {
    // Uniform on the simplex.
    let (a, b): (f64, f64) = (rng.random(), rng.random());
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    Mass {
        road: lo,
        not_road: hi - lo,
        omega: 1.0 - hi,
    }
}

fn small_spec() -> GridSpec {
    GridSpec {
        rows: 20,
        cols: 30,
        resolution_m: 0.5,
    }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-3)
}

#[test]
fn log_commonality_histogram_equals_folding_dempster_over_each_cell() {
    let spec = small_spec();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut points = Vec::new();
    for _ in 0..3000 {
        let x = rng.random_range(-4.99..4.99f32);
        let y = rng.random_range(-7.49..7.49f32);
        points.push(GridPoint {
            x_m: x,
            y_m: y,
            z_m: rng.random_range(-2.4..-0.1),
            mass: random_mass(&mut rng),
        });
    }
    let mut hist = LogCommonalityHistogram::new(spec);
    let counts = hist.accumulate(&points, -2.5, 0.0);
    assert_eq!(counts.used, 3000);
    // Oracle: fold `combine` over the points of each cell, found by brute force.
    let mut checked = 0;
    for r in 0..spec.rows {
        for c in 0..spec.cols {
            let [cx, cy] = spec.cell_centre_sensor(r, c);
            let mut fold = Mass::VACUOUS;
            let mut n = 0u32;
            let mut z = 0.0;
            for p in &points {
                let (x, y) = (f64::from(p.x_m), f64::from(p.y_m));
                if (x - cx).abs() < 0.25 && (y - cy).abs() < 0.25 {
                    fold = combine(&fold, &p.mass).0;
                    n += 1;
                    z += f64::from(p.z_m);
                }
            }
            let i = r * spec.cols + c;
            assert_eq!(hist.points[i], n);
            let got = hist.cell_mass(i);
            for (g, w) in [
                (got.road, fold.road),
                (got.not_road, fold.not_road),
                (got.omega, fold.omega),
            ] {
                assert!(
                    close(g, w, 1e-9),
                    "cell {r},{c} ({n} pts): {got:?} vs {fold:?}"
                );
            }
            if n > 0 {
                assert!((hist.z_sum_m[i] - z).abs() < 1e-9);
                checked += 1;
            }
        }
    }
    assert!(checked > 200, "{checked} cells");
}

#[test]
fn zero_omega_points_and_vacuous_cells() {
    let spec = small_spec();
    let mut hist = LogCommonalityHistogram::new(spec);
    let p = |m: Mass| GridPoint {
        x_m: 0.1,
        y_m: 0.1,
        z_m: -1.0,
        mass: m,
    };
    // m(Ω) = 0 on one point: ln Q(Ω) = −∞, the cell keeps no ignorance.
    let pts = [p(mass(0.6, 0.4)), p(mass(0.5, 0.2)), p(mass(0.1, 0.3))];
    hist.accumulate(&pts, -2.5, 0.0);
    let i = cell_index(&spec, 0.1, 0.1).unwrap();
    let fold = pts
        .iter()
        .fold(Mass::VACUOUS, |acc, q| combine(&acc, &q.mass).0);
    let got = hist.cell_mass(i);
    assert_eq!(got.omega, 0.0);
    assert!(close(got.road, fold.road, 1e-12) && close(got.not_road, fold.not_road, 1e-12));
    // Total conflict (m(R) = 1 then m(¬R) = 1): vacuous, as `combine`.
    hist.clear();
    hist.accumulate(&[p(mass(1.0, 0.0)), p(mass(0.0, 1.0))], -2.5, 0.0);
    assert_eq!(hist.cell_mass(i), Mass::VACUOUS);
    // Cells without points are vacuous; 400 points of m(Ω) = 0.3 do not underflow.
    hist.clear();
    assert_eq!(hist.cell_mass(i), Mass::VACUOUS);
    let many = vec![p(mass(0.7, 0.0)); 400];
    hist.accumulate(&many, -2.5, 0.0);
    let m = hist.cell_mass(i);
    assert!(m.road > 0.999_999 && m.omega >= 0.0 && m.omega < 1e-100);
    // Points outside z, outside the grid, or invalid are counted, not used.
    hist.clear();
    let bad = [
        GridPoint {
            z_m: 0.5,
            ..p(mass(0.5, 0.1))
        },
        GridPoint {
            z_m: -2.6,
            ..p(mass(0.5, 0.1))
        },
        GridPoint {
            x_m: 5.01,
            ..p(mass(0.5, 0.1))
        }, // beyond the front edge, L/2 = 5 m
        GridPoint {
            y_m: f32::NAN,
            ..p(mass(0.5, 0.1))
        },
        p(Mass {
            road: -0.1,
            not_road: 0.6,
            omega: 0.5,
        }),
        GridPoint {
            x_m: 4.99,
            y_m: -7.49,
            ..p(mass(0.5, 0.1))
        },
    ];
    let counts = hist.accumulate(&bad, -2.5, 0.0);
    assert_eq!(
        counts,
        ProjectionCounts {
            used: 1,
            outside: 1,
            z_rejected: 2,
            invalid: 2
        }
    );
    assert_eq!(hist.touched, vec![(spec.cols - 1) as u32]); // row 0, last column
}

#[test]
fn conflict_masses_match_hand_computed_values() {
    // ν = 4, ξ = 1.5: α(−2) = e^(−2), α(−1.5) = 1, α(−1) = 1 (capped).
    assert!((alpha(-2.0, 4.0, 1.5) - (-2.0f64).exp()).abs() < 1e-15);
    assert_eq!(alpha(-1.5, 4.0, 1.5), 1.0);
    assert_eq!(alpha(-1.0, 4.0, 1.5), 1.0);
    let prev = mass(0.8, 0.1);
    let cur = mass(0.2, 0.7);
    let (o, d) = conflict_masses(&prev, &cur, -2.0, 4.0, 1.5);
    let a = (-2.0f64).exp();
    assert!((o - a * 0.8 * 0.7).abs() < 1e-15);
    assert!((d - (1.0 - a) * 0.2 * 0.1).abs() < 1e-15);
    // Obstacle above the ξ plane: no discount, m_obs = 0.8·0.7 = 0.56, no displacement.
    assert_eq!(
        conflict_masses(&prev, &cur, -1.0, 4.0, 1.5),
        (0.8 * 0.7, 0.0)
    );
}

fn flood_fill(mask: &[u8], rows: usize, cols: usize) -> Vec<u32> {
    let mut out = vec![0u32; rows * cols];
    let mut next = 0;
    for start in 0..rows * cols {
        if mask[start] == 0 || out[start] != 0 {
            continue;
        }
        next += 1;
        let mut stack = vec![start];
        out[start] = next;
        while let Some(i) = stack.pop() {
            let (r, c) = ((i / cols) as i64, (i % cols) as i64);
            for dr in -1..=1 {
                for dc in -1..=1 {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= rows as i64 || cc >= cols as i64 {
                        continue;
                    }
                    let j = rr as usize * cols + cc as usize;
                    if mask[j] != 0 && out[j] == 0 {
                        out[j] = next;
                        stack.push(j);
                    }
                }
            }
        }
    }
    out
}

#[test]
fn labelling_equals_brute_force_flood_fill_on_random_grids() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut labels = Vec::new();
    for trial in 0..300 {
        let rows = rng.random_range(1..40);
        let cols = rng.random_range(1..40);
        let p = rng.random_range(0.05..0.7);
        let mask: Vec<u8> = (0..rows * cols)
            .map(|_| u8::from(rng.random_bool(p)))
            .collect();
        let n = label_8connected(&mask, rows, cols, &mut labels);
        let want = flood_fill(&mask, rows, cols);
        assert_eq!(labels, want, "trial {trial}: {rows}×{cols}");
        assert_eq!(n, want.iter().copied().max().unwrap_or(0));
    }
    // A U shape joins at the bottom; diagonal touch connects (8-connectivity).
    let mask = [1, 0, 1, 1, 0, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 1];
    // Rows 1011 / 0111 / 1000 / 0001: the first three rows join diagonally, (3, 3) is alone.
    assert_eq!(label_8connected(&mask, 4, 4, &mut labels), 2);
    assert_eq!((labels[0], labels[8], labels[15]), (1, 1, 2));
    let diag = [1, 0, 0, 1];
    assert_eq!(label_8connected(&diag, 2, 2, &mut labels), 1);
}

#[test]
fn max_filter_equals_brute_force_dilation() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut out = Vec::new();
    for _ in 0..100 {
        let rows = rng.random_range(1..30);
        let cols = rng.random_range(1..30);
        let size = [1, 3, 5, 7][rng.random_range(0..4)];
        let mask: Vec<u8> = (0..rows * cols)
            .map(|_| u8::from(rng.random_bool(0.03)))
            .collect();
        max_filter(&mask, rows, cols, size, &mut out);
        let h = (size / 2) as i64;
        for r in 0..rows as i64 {
            for c in 0..cols as i64 {
                let mut any = 0u8;
                for rr in (r - h).max(0)..=(r + h).min(rows as i64 - 1) {
                    for cc in (c - h).max(0)..=(c + h).min(cols as i64 - 1) {
                        any |= mask[rr as usize * cols + cc as usize];
                    }
                }
                assert_eq!(
                    out[r as usize * cols + c as usize],
                    any,
                    "{size} at {r},{c}"
                );
            }
        }
    }
}

fn random_grid(spec: GridSpec, rng: &mut ChaCha8Rng) -> RoadGrid {
    let mut g = RoadGrid::vacuous(spec);
    for i in 0..g.len() {
        let m = random_mass(rng);
        g.road[i] = m.road as f32;
        g.not_road[i] = m.not_road as f32;
        g.omega[i] = m.omega as f32;
        g.observed[i] = u8::from(rng.random_bool(0.5));
        g.points[i] = 3;
    }
    g
}

#[test]
fn reprojection_by_whole_cells_shifts_exactly() {
    let spec = small_spec();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let prev = random_grid(spec, &mut rng);
    let mut out = RoadGrid::vacuous(spec);
    // Forward 3 cells (1.5 m) and left 2 cells (1 m): new cell (r, c) is old (r − 3, c − 2).
    reproject(
        &prev,
        EgoMotion {
            dx_m: 1.5,
            dy_m: 1.0,
            dyaw_rad: 0.0,
        },
        &mut out,
    );
    for r in 0..spec.rows {
        for c in 0..spec.cols {
            let i = r * spec.cols + c;
            assert_eq!(out.points[i], 0);
            if r >= 3 && c >= 2 {
                let j = (r - 3) * spec.cols + c - 2;
                assert_eq!(
                    (out.road[i], out.not_road[i], out.omega[i], out.observed[i]),
                    (
                        prev.road[j],
                        prev.not_road[j],
                        prev.omega[j],
                        prev.observed[j]
                    )
                );
            } else {
                assert_eq!((out.road[i], out.omega[i], out.observed[i]), (0.0, 1.0, 0));
            }
        }
    }
}

#[test]
fn reprojection_equals_a_brute_force_transform_of_cell_centres() {
    let spec = small_spec();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let prev = random_grid(spec, &mut rng);
    let mut out = RoadGrid::vacuous(spec);
    for _ in 0..20 {
        let m = EgoMotion {
            dx_m: rng.random_range(-3.0..3.0),
            dy_m: rng.random_range(-2.0..2.0),
            dyaw_rad: rng.random_range(-0.8..0.8),
        };
        reproject(&prev, m, &mut out);
        let (s, c) = m.dyaw_rad.sin_cos();
        let mut mismatches = 0;
        for r in 0..spec.rows {
            for k in 0..spec.cols {
                let [x, y] = spec.cell_centre_sensor(r, k);
                let (px, py) = (m.dx_m + c * x - s * y, m.dy_m + s * x + c * y);
                // Nearest old cell centre by search over all cells (within half a cell).
                let mut want = None;
                for j in 0..prev.len() {
                    let [qx, qy] = spec.cell_centre_sensor(j / spec.cols, j % spec.cols);
                    if (px - qx).abs() <= 0.25 && (py - qy).abs() <= 0.25 {
                        want = Some(j);
                        break;
                    }
                }
                let i = r * spec.cols + k;
                match want {
                    Some(j) => {
                        if out.road[i] != prev.road[j] || out.omega[i] != prev.omega[j] {
                            mismatches += 1; // only on a cell edge (ties)
                        }
                    }
                    None => {
                        if out.omega[i] != 1.0 || out.observed[i] != 0 {
                            mismatches += 1;
                        }
                    }
                }
            }
        }
        assert!(mismatches <= 2, "{m:?}: {mismatches} cells differ");
    }
}

#[test]
fn tracked_reprojection_does_not_drift_over_many_fractional_steps() {
    let spec = GridSpec {
        rows: 400,
        cols: 50,
        resolution_m: 0.2,
    };
    let mut grid = RoadGrid::vacuous(spec);
    let mark = 10 * spec.cols + 20; // centre (37.9, 0.9)
    grid.road[mark] = 1.0;
    grid.omega[mark] = 0.0;
    let [mut x, y] = spec.cell_centre_sensor(10, 20);
    let motion = EgoMotion {
        dx_m: 0.83,
        dy_m: 0.0,
        dyaw_rad: 0.0,
    };
    let (mut plain, mut out) = (grid.clone(), RoadGrid::vacuous(spec));
    let (mut off, mut off_out) = (vec![[0.0f32; 2]; grid.len()], Vec::new());
    for _ in 0..60 {
        reproject_tracked(&grid, &off, motion, &mut out, &mut off_out);
        std::mem::swap(&mut grid, &mut out);
        std::mem::swap(&mut off, &mut off_out);
        reproject(&plain, motion, &mut out);
        std::mem::swap(&mut plain, &mut out);
        x -= 0.83;
    }
    // The world point is now at x = 37.9 − 49.8 = −11.9 m.
    let found = |g: &RoadGrid| {
        let i = g.road.iter().position(|&r| r == 1.0).unwrap();
        spec.cell_centre_sensor(i / spec.cols, i % spec.cols)
    };
    let [gx, gy] = found(&grid);
    assert!(
        (gx - x).abs() <= 0.1 + 1e-9 && (gy - y).abs() < 1e-9,
        "{gx} vs {x}"
    );
    let i = grid.road.iter().position(|&r| r == 1.0).unwrap();
    assert!(
        (f64::from(off[i][0]) - (x - gx)).abs() < 1e-5,
        "{:?}",
        off[i]
    );
    // Plain nearest neighbour slips 3 cm a step: 1.8 m behind after 60 steps.
    let [px, _] = found(&plain);
    assert!((px - x - 1.8).abs() < 0.11, "{px} vs {x}");
}

#[test]
fn tracked_reprojection_follows_a_turn() {
    let spec = GridSpec {
        rows: 200,
        cols: 200,
        resolution_m: 0.2,
    };
    let motion = EgoMotion {
        dx_m: 0.37,
        dy_m: 0.02,
        dyaw_rad: 0.023,
    };
    let (s, c) = motion.dyaw_rad.sin_cos();
    for (r0, c0) in [(30usize, 40usize), (100, 20), (170, 150)] {
        let mut grid = RoadGrid::vacuous(spec);
        let mut plain = RoadGrid::vacuous(spec);
        // A 3 × 3 block (single cells can be dropped or doubled by any nearest-neighbour
        // resampling under rotation); its centroid is compared with the world point.
        for g in [&mut grid, &mut plain] {
            for i in [r0 - 1, r0, r0 + 1] {
                for j in [c0 - 1, c0, c0 + 1] {
                    g.road[i * spec.cols + j] = 1.0;
                    g.omega[i * spec.cols + j] = 0.0;
                }
            }
        }
        let mut q = spec.cell_centre_sensor(r0, c0);
        let (mut off, mut off_out, mut out) = (
            vec![[0.0f32; 2]; grid.len()],
            Vec::new(),
            RoadGrid::vacuous(spec),
        );
        let (mut worst, mut worst_plain) = (0.0f64, 0.0f64);
        for _ in 0..40 {
            reproject_tracked(&grid, &off, motion, &mut out, &mut off_out);
            std::mem::swap(&mut grid, &mut out);
            std::mem::swap(&mut off, &mut off_out);
            reproject(&plain, motion, &mut out);
            std::mem::swap(&mut plain, &mut out);
            // Where the world point now is: Rᵀ (q − t).
            let (dx, dy) = (q[0] - motion.dx_m, q[1] - motion.dy_m);
            q = [c * dx + s * dy, -s * dx + c * dy];
            if q[0].abs() > 19.0 || q[1].abs() > 19.0 {
                break;
            }
            let at = |g: &RoadGrid| {
                let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
                for i in (0..g.len()).filter(|&i| g.road[i] == 1.0) {
                    let [x, y] = spec.cell_centre_sensor(i / spec.cols, i % spec.cols);
                    n += 1.0;
                    sx += x;
                    sy += y;
                }
                assert!(n > 0.0, "block lost at {q:?}");
                ((sx / n - q[0]).powi(2) + (sy / n - q[1]).powi(2)).sqrt()
            };
            worst = worst.max(at(&grid));
            worst_plain = worst_plain.max(at(&plain));
        }
        // Within a cell all along, where plain nearest neighbour drifts away.
        eprintln!("({r0}, {c0}): tracked {worst:.3} m, plain {worst_plain:.3} m");
        assert!(worst <= 0.2, "({r0}, {c0}): tracked off by {worst} m");
        assert!(
            worst_plain > 2.0 * worst,
            "({r0}, {c0}): plain {worst_plain} m"
        );
    }
}

#[test]
fn combine_f32_matches_combine() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    for _ in 0..1000 {
        let (a, b) = (random_mass(&mut rng), random_mass(&mut rng));
        let (m, k) = combine(&a, &b);
        let f = |m: &Mass| [m.road as f32, m.not_road as f32, m.omega as f32];
        let (g, kg) = combine_f32(f(&a), f(&b));
        assert!((f64::from(kg) - k).abs() < 1e-6);
        let tol = 1e-5 / (1.0 - k).max(1e-3);
        assert!((f64::from(g[0]) - m.road).abs() < tol, "{a:?} {b:?}");
        assert!((f64::from(g[1]) - m.not_road).abs() < tol);
        assert!((f64::from(g[2]) - m.omega).abs() < tol);
    }
}

fn pt(x: f32, y: f32, z: f32, m: Mass) -> GridPoint {
    GridPoint {
        x_m: x,
        y_m: y,
        z_m: z,
        mass: m,
    }
}

#[test]
fn step_detects_an_obstacle_on_known_road_and_keeps_the_road() {
    let cfg = MapperConfig {
        length_m: 20.0,
        width_m: 10.0,
        ..MapperConfig::default()
    };
    let spec = cfg.spec();
    let mut mapper = Mapper::new(&cfg);
    let road = mass(0.7, 0.0);
    let ground: Vec<GridPoint> = (0..spec.rows * spec.cols)
        .flat_map(|i| {
            let [x, y] = spec.cell_centre_sensor(i / spec.cols, i % spec.cols);
            [pt(x as f32, y as f32, -1.9, road); 2]
        })
        .collect();
    // Scan 1: all road (two points per cell: m(R) = 1 − 0.3² = 0.91), nothing to detect.
    let r1 = mapper.step(&ground, EgoMotion::default());
    assert_eq!(
        (r1.points_used, r1.obstacle_cells, r1.objects.len()),
        (ground.len(), 0, 0)
    );
    let i = 26 * spec.cols + 24; // centre of the obstacle below, (4.7, 0.1)
    assert!((mapper.road_grid().road[i] - 0.91).abs() < 1e-6);
    assert_eq!(mapper.road_grid().observed[i], 1);
    // Scan 2: an obstacle on cells rows 24..29 × cols 22..27, 0.8 m above the ground: the
    // cells conflict (m_obs = 1·0.91·0.91 > 0.5), form one cluster after the 5 × 5 filter
    // (rows 22..=30, cols 20..=28), and the road under it keeps its previous mass.
    let block =
        |k: usize| (24..29).contains(&(k / spec.cols)) && (22..27).contains(&(k % spec.cols));
    let obstacle = mass(0.0, 0.7);
    let mut scan2 = Vec::new();
    for k in 0..spec.rows * spec.cols {
        let [x, y] = spec.cell_centre_sensor(k / spec.cols, k % spec.cols);
        let p = if block(k) {
            pt(x as f32, y as f32, -1.1, obstacle)
        } else {
            pt(x as f32, y as f32, -1.9, road)
        };
        scan2.extend([p; 2]);
    }
    let r2 = mapper.step(&scan2, EgoMotion::default());
    assert_eq!(r2.obstacle_cells, 25, "{r2:?}");
    assert_eq!(r2.objects.len(), 1);
    let o = &r2.objects[0];
    assert_eq!((o.id, o.cells), (1, 81)); // 5 × 5 dilated by ±2 cells
                                          // Edges: x = 10 − 0.2·22 = 5.6 down to 10 − 0.2·31 = 3.8; y = 5 − 0.2·20 = 1.0 to −0.8.
    assert!(
        (o.max_x_m - 5.6).abs() < 1e-9 && (o.min_x_m - 3.8).abs() < 1e-9,
        "{o:?}"
    );
    assert!(
        (o.max_y_m - 1.0).abs() < 1e-9 && (o.min_y_m + 0.8).abs() < 1e-9,
        "{o:?}"
    );
    assert!((o.centroid_x_m - 4.7).abs() < 1e-9 && (o.centroid_y_m - 0.1).abs() < 1e-9);
    assert!(
        (o.mean_m_obs - 25.0 * 0.91 * 0.91 / 81.0).abs() < 1e-5,
        "{o:?}"
    );
    assert!((r2.conflict_mean).abs() < 1e-12); // road on road elsewhere
    let g = mapper.road_grid();
    let m = g.mass(i);
    // Unchanged by the obstacle's evidence.
    assert!((m.road - 0.91).abs() < 1e-6 && m.not_road == 0.0, "{m:?}");
    assert_eq!(mapper.cluster_map()[i], 1);
    assert_eq!(mapper.scan_grid().omega[i], 1.0);
    assert_eq!(g.points[i], 2);
    // Elsewhere road accumulated: 0.91 ⊕ 0.91 → 1 − 0.09².
    let j = cell_index(&spec, -5.1, 3.1).unwrap();
    assert!((g.road[j] - (1.0 - 0.0081)).abs() < 1e-6);
    assert_eq!(mapper.cluster_map()[j], 0);
    // Scan 3, same obstacle: still detected (the RoadGrid kept its road).
    let r3 = mapper.step(&scan2, EgoMotion::default());
    assert_eq!((r3.obstacle_cells, r3.objects.len()), (25, 1));
}

#[test]
fn step_resets_a_cell_vacated_by_a_parked_car() {
    let cfg = MapperConfig {
        length_m: 10.0,
        width_m: 10.0,
        ..MapperConfig::default()
    };
    let spec = cfg.spec();
    let mut mapper = Mapper::new(&cfg);
    let i = cell_index(&spec, 2.1, 2.1).unwrap();
    let [x, y] = spec.cell_centre_sensor(i / spec.cols, i % spec.cols);
    let (x, y) = (x as f32, y as f32);
    // A car seen from the start: ground-level ¬R evidence accumulates (no prior road).
    for _ in 0..3 {
        mapper.step(&[pt(x, y, -1.9, mass(0.0, 0.7))], EgoMotion::default());
    }
    let before = mapper.road_grid().mass(i);
    assert!(before.not_road > 0.97, "{before:?}");
    // It leaves: road points at z = −1.9 (α = e^(−1.6)), m_displaced = (1 − α)·0.91·m(¬R) > 0.5.
    let r = mapper.step(&[pt(x, y, -1.9, mass(0.7, 0.0)); 2], EgoMotion::default());
    assert_eq!(r.displaced_cells, 1);
    assert_eq!(r.objects.len(), 0);
    let after = mapper.road_grid().mass(i);
    // Reset to vacuous, then fused with this scan only.
    assert!(
        (after.road - 0.91).abs() < 1e-6 && after.not_road == 0.0,
        "{after:?}"
    );
}

#[test]
fn min_cluster_cells_drops_small_clusters_and_renumbers() {
    let cfg = MapperConfig {
        length_m: 20.0,
        width_m: 20.0,
        max_filter_cells: 1,
        min_cluster_cells: 2,
        ..MapperConfig::default()
    };
    let spec = cfg.spec();
    let mut mapper = Mapper::new(&cfg);
    let road: Vec<GridPoint> = [(5.1f32, 5.1f32), (-3.1, -3.1), (-3.1, -3.3)]
        .iter()
        .flat_map(|&(x, y)| [pt(x, y, -1.9, mass(0.7, 0.0)); 2])
        .collect();
    mapper.step(&road, EgoMotion::default());
    let obst: Vec<GridPoint> = road
        .iter()
        .map(|p| GridPoint {
            z_m: -1.0,
            mass: mass(0.0, 0.9),
            ..*p
        })
        .collect();
    let r = mapper.step(&obst, EgoMotion::default());
    assert_eq!(r.obstacle_cells, 3);
    assert_eq!(r.objects.len(), 1);
    assert_eq!((r.objects[0].id, r.objects[0].cells), (1, 2));
    let lone = cell_index(&spec, 5.1, 5.1).unwrap();
    assert_eq!(mapper.cluster_map()[lone], 0);
    assert_eq!(mapper.cluster_map().iter().filter(|&&c| c == 1).count(), 2);
    // The dropped cluster's evidence was fused.
    assert!(mapper.road_grid().not_road[lone] > 0.0);
}

#[test]
fn config_defaults_are_the_papers_and_validate() {
    let c = MapperConfig::default();
    assert!(c.validate().is_ok());
    assert_eq!(
        c.spec(),
        GridSpec {
            rows: 400,
            cols: 250,
            resolution_m: 0.2
        }
    );
    for bad in [
        MapperConfig {
            max_filter_cells: 4,
            ..c
        },
        MapperConfig { z_min_m: 0.0, ..c },
        MapperConfig {
            obstacle_threshold: 1.0,
            ..c
        },
        MapperConfig {
            min_cluster_cells: 0,
            ..c
        },
        MapperConfig {
            resolution_m: 0.0,
            ..c
        },
    ] {
        assert!(bad.validate().is_err(), "{bad:?}");
    }
}

#[test]
fn npy_and_png_layouts() {
    let spec = small_spec();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let g = random_grid(spec, &mut rng);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("road.npy");
    write_road_grid_npy(&path, &g).unwrap();
    let (shape, values) = crate::dataset::npy::read_npy_f32(&path).unwrap();
    assert_eq!(shape, vec![spec.rows, spec.cols, 5]);
    let i = 7 * spec.cols + 11;
    assert_eq!(
        &values[i * 5..i * 5 + 5],
        &[
            g.road[i],
            g.not_road[i],
            g.omega[i],
            3.0,
            f32::from(g.observed[i])
        ]
    );
    let mut clusters = vec![0u32; g.len()];
    clusters[i] = 2;
    let img = road_grid_png(&g, &clusters);
    assert_eq!(img.dimensions(), (4 * spec.cols as u32, spec.rows as u32));
    let grey = (g.not_road[i] * 255.0).round() as u8;
    assert_eq!(img.get_pixel((spec.cols + 11) as u32, 7).0, [grey; 3]);
    assert_ne!(img.get_pixel((3 * spec.cols + 11) as u32, 7).0, [0, 0, 0]);
    assert_eq!(img.get_pixel((3 * spec.cols + 12) as u32, 7).0, [0, 0, 0]);
}
