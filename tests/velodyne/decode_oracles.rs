//! Oracles for the decode fast paths: the range-image fill against a brute-force placement on
//! random scans, and regressions found by the fuzz targets in `fuzz/`.

use labeler::sensor::velodyne::{
    ClockSource, Model, Point, RangeImage, ReturnMode, Scan, CHANNELS, NO_POINT, RETURN_LAST,
    RETURN_STRONGEST,
};

/// splitmix64: a seeded generator, so every run sees the same scans.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn f32_in(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// A random scan in firing order: stamps never decrease; some firings have two returns with one
/// azimuth and stamp (dual); azimuths are often on the 0.01° grid (exact ties, points on column
/// edges and on the cut), sometimes anywhere; rings sometimes beyond the rows (clamped).
fn random_scan(rng: &mut Rng, rows: usize, firings: usize) -> Scan {
    let cut_deg = match rng.below(4) {
        0 => 0.0,
        1 => rng.below(36000) as f64 / 100.0,
        2 => 359.99,
        _ => rng.f32_in(0.0, 359.9) as f64,
    };
    let start_ns = 1_700_000_000_000_000_000 + rng.below(1 << 30) as i64;
    let mut stamp_ns = start_ns;
    let mut points = Vec::new();
    for _ in 0..firings {
        stamp_ns += rng.below(3) as i64 * 2304;
        let azimuth_deg = match rng.below(5) {
            0 => rng.f32_in(0.0, 360.0).min(359.999),
            1 => cut_deg as f32,
            _ => rng.below(36000) as f32 / 100.0,
        };
        let ring = rng.below(rows as u64 + 2) as u8;
        let point = |rng: &mut Rng, returns: u8| Point {
            x_m: rng.f32_in(-50.0, 50.0),
            y_m: rng.f32_in(-50.0, 50.0),
            z_m: rng.f32_in(-3.0, 3.0),
            range_m: rng.f32_in(0.3, 100.0),
            azimuth_deg,
            stamp_ns,
            intensity: rng.below(256) as u8,
            laser_id: ring,
            ring,
            returns,
        };
        match rng.below(4) {
            0 => {
                // Dual: strongest and last in either order, or both flags on one point.
                let (a, b) = if rng.below(2) == 0 {
                    (RETURN_LAST, RETURN_STRONGEST)
                } else {
                    (RETURN_STRONGEST, RETURN_LAST)
                };
                points.push(point(rng, a));
                points.push(point(rng, b));
            }
            1 => points.push(point(rng, RETURN_LAST)),
            2 => points.push(point(rng, RETURN_LAST | RETURN_STRONGEST)),
            _ => points.push(point(rng, RETURN_STRONGEST)),
        }
    }
    Scan {
        index: 0,
        start_ns,
        end_ns: stamp_ns,
        model: Model::Vlp32c,
        return_mode: ReturnMode::Dual,
        complete: true,
        dropped_packets: 0,
        packets: 1,
        rpm: Some(600.0),
        cut_azimuth_deg: cut_deg,
        // Highest first, as the decoder builds them.
        row_elevation_deg: (0..rows).map(|r| 15.0 - r as f32).collect(),
        clock: ClockSource::Sensor,
        points,
        points_skipped: false,
    }
}

/// The image by brute force: every cell's candidates sorted by (distance of the azimuth to the
/// column centre, firing time, strongest first, point index); the first is shown. The column
/// coordinate is the documented f32 one: phase = azimuth − cut wrapped into [0, 360), times
/// columns / 360.
fn oracle(scan: &Scan, cols: usize) -> (Vec<(u16, u16)>, Vec<u32>, Vec<f32>) {
    let rows = scan.row_elevation_deg.len().max(1);
    let coord = |p: &Point| {
        let mut phase = p.azimuth_deg - scan.cut_azimuth_deg as f32;
        if phase < 0.0 {
            phase += 360.0;
        }
        if phase >= 360.0 {
            phase -= 360.0;
        }
        let u = phase * (cols as f32 / 360.0);
        let col = (u.floor() as usize).min(cols - 1);
        (u, col, (p.ring as usize).min(rows - 1))
    };
    let point_cell: Vec<(u16, u16)> = scan
        .points
        .iter()
        .map(|p| {
            let (_, c, r) = coord(p);
            (r as u16, c as u16)
        })
        .collect();
    let mut candidates: Vec<Vec<usize>> = vec![Vec::new(); rows * cols];
    for (i, &(r, c)) in point_cell.iter().enumerate() {
        candidates[r as usize * cols + c as usize].push(i);
    }
    let key = |k: usize| {
        let p = &scan.points[k];
        let (u, col, _) = coord(p);
        (
            (u - (col as f32 + 0.5)).abs(),
            p.stamp_ns,
            p.returns & RETURN_STRONGEST == 0,
            k,
        )
    };
    let cell_point: Vec<u32> = candidates
        .iter()
        .map(|c| {
            c.iter()
                .copied()
                .min_by(|&i, &j| key(i).partial_cmp(&key(j)).unwrap())
                .map_or(NO_POINT, |i| i as u32)
        })
        .collect();
    let mut data = vec![0f32; rows * cols * CHANNELS.len()];
    for (cell, &pi) in cell_point.iter().enumerate() {
        if pi == NO_POINT {
            continue;
        }
        let p = &scan.points[pi as usize];
        let row = cell / cols;
        let el = scan.row_elevation_deg.get(row).copied().unwrap_or(0.0);
        let dt_us = (p.stamp_ns - scan.start_ns) as f32 * 1e-3;
        let v = [
            p.x_m,
            p.y_m,
            p.z_m,
            p.intensity as f32,
            p.range_m,
            p.azimuth_deg,
            el,
            1.0,
            dt_us,
        ];
        data[cell * CHANNELS.len()..(cell + 1) * CHANNELS.len()].copy_from_slice(&v);
    }
    (point_cell, cell_point, data)
}

#[test]
fn fill_matches_brute_force_on_random_scans() {
    let mut rng = Rng(0x5EED_2026);
    // Reused across scans and sizes, as writers do: stale content must never leak through.
    let mut reused = RangeImage::from_scan(&random_scan(&mut rng, 32, 3000), 1800);
    let mut collisions = 0;
    let mut strongest_ties = 0;
    for case in 0..35 {
        let rows = [32, 16, 1, 0, 5][case % 5];
        // 36000 columns (the most allowed) once: its oracle is the slow part.
        let cols = if case == 34 {
            36000
        } else {
            [1800, 1024, 360, 7, 1, 97][case % 6]
        };
        let firings = [0, 1, 50, 400, 2500][rng.below(5) as usize];
        let scan = random_scan(&mut rng, rows, firings);
        let (point_cell, cell_point, data) = oracle(&scan, cols);
        let fresh = RangeImage::from_scan(&scan, cols);
        assert_eq!((fresh.rows, fresh.cols), (rows.max(1), cols), "case {case}");
        assert_eq!(fresh.point_cell, point_cell, "case {case}: point_cell");
        assert_eq!(fresh.cell_point, cell_point, "case {case}: cell_point");
        // Bit-exact: the fast path must not change a single value.
        let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&fresh.data), bits(&data), "case {case}: data");
        reused.fill(&scan, cols);
        assert_eq!(reused, fresh, "case {case}: refilled image");
        let placed = cell_point.iter().filter(|&&p| p != NO_POINT).count();
        collisions += scan.points.len() - placed;
        strongest_ties += cell_point
            .iter()
            .filter(|&&p| p != NO_POINT)
            .filter(|&&p| {
                let q = &scan.points[p as usize];
                let i = p as usize;
                // The winner has a same-firing, same-cell partner earlier in the list.
                i > 0
                    && scan.points[i - 1].stamp_ns == q.stamp_ns
                    && scan.points[i - 1].azimuth_deg == q.azimuth_deg
                    && scan.points[i - 1].ring == q.ring
            })
            .count();
    }
    // The cases exercise the tie-breaks, not only empty and single-point cells.
    assert!(collisions > 500, "{collisions} collisions");
    assert!(
        strongest_ties > 20,
        "{strongest_ties} strongest-after-last wins"
    );
}

/// Fuzz `cdr` target (seek op): after a seek past the end, zero-byte reads (padding, an empty
/// byte array) sliced out of range and panicked. They must fail like any other short read.
#[test]
fn cdr_zero_byte_read_after_seek_past_end_is_an_error() {
    use labeler::recording::{CdrError, CdrReader};
    let message = [0u8, 1, 0, 0, 7, 7];
    let mut r = CdrReader::new(&message).unwrap();
    r.seek(10);
    assert!(matches!(r.bytes(0), Err(CdrError::Short { needed: 0, .. })));
    assert!(matches!(r.align(1), Err(CdrError::Short { .. })));
    assert!(r.u8().is_err());
    assert_eq!(r.remaining(), 0);
    // At the exact end a zero-byte read is still fine, and one byte more is not.
    r.seek(2);
    assert_eq!(r.bytes(0).unwrap(), &[] as &[u8]);
    assert!(r.align(2).is_ok());
    assert!(r.u8().is_err());
}
