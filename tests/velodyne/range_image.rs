//! Range image layout and the cell rule, against a brute-force oracle over the scan's points.

use labeler::sensor::velodyne::testing::Synth;
use labeler::sensor::velodyne::{
    Calibration, DecodeConfig, Model, RangeImage, ReturnMode, Scan, ScanAssembler, CHANNELS,
    NO_POINT, RETURN_STRONGEST,
};

fn scans(model: Model, mode: ReturnMode, step: u32, n: u64, cut_deg: f64) -> Vec<Scan> {
    let s = Synth {
        model,
        mode,
        step_cdeg: step,
        start_az_cdeg: 100,
        start_toh_us: 5e8,
    };
    let config = DecodeConfig {
        cut_azimuth_deg: cut_deg,
        ..DecodeConfig::default()
    };
    let mut asm = ScanAssembler::new(&config, model, false, &Calibration::builtin(model)).unwrap();
    let mut out = Vec::new();
    for k in 0..n {
        let p = s.packet(k, |f, ch| {
            let h = (k as usize * 31 + f * 7 + ch * 13) % 97;
            let d = if h == 0 { 0 } else { 300 + h as u16 * 50 };
            [(d, h as u8), (d + (h % 2) as u16 * 100, 200)]
        });
        let stamp = 1_700_000_000_000_000_000 + (s.packet_toh_us(k) * 1000.0) as i64;
        out.extend(asm.push(stamp, &p).unwrap());
    }
    out.extend(asm.finish());
    out
}

/// Winner of each cell by brute force: smallest |u - centre|, then strongest return of the
/// same firing, then the earliest point.
fn oracle(scan: &Scan, cols: usize) -> Vec<u32> {
    let rows = scan.row_elevation_deg.len();
    let mut best: Vec<Option<(f64, usize)>> = vec![None; rows * cols];
    for (i, p) in scan.points.iter().enumerate() {
        let phase = ((p.azimuth_deg as f64 - scan.cut_azimuth_deg).rem_euclid(360.0)) as f32;
        let u = phase * (cols as f32 / 360.0);
        let col = (u as usize).min(cols - 1);
        let key = (u - (col as f32 + 0.5)).abs() as f64;
        let cell = p.ring as usize * cols + col;
        let better = match best[cell] {
            None => true,
            Some((k, j)) => {
                let q = &scan.points[j];
                key < k
                    || (key == k
                        && q.stamp_ns == p.stamp_ns
                        && q.returns & RETURN_STRONGEST == 0
                        && p.returns & RETURN_STRONGEST != 0)
            }
        };
        if better {
            best[cell] = Some((key, i));
        }
    }
    best.into_iter()
        .map(|b| b.map_or(NO_POINT, |(_, i)| i as u32))
        .collect()
}

fn check(scan: &Scan, cols: usize) {
    let img = RangeImage::from_scan(scan, cols);
    let rows = scan.row_elevation_deg.len();
    assert_eq!((img.rows, img.cols), (rows, cols));
    assert_eq!(img.data.len(), rows * cols * CHANNELS.len());
    assert_eq!(img.point_cell.len(), scan.points.len());
    assert_eq!(img.cell_point, oracle(scan, cols));
    for (cell, &pi) in img.cell_point.iter().enumerate() {
        let (r, c) = (cell / cols, cell % cols);
        if pi == NO_POINT {
            assert!((0..CHANNELS.len()).all(|ch| img.get(r, c, ch) == 0.0));
            continue;
        }
        let p = &scan.points[pi as usize];
        assert_eq!(img.point_cell[pi as usize], (r as u16, c as u16));
        let got: Vec<f32> = (0..CHANNELS.len()).map(|ch| img.get(r, c, ch)).collect();
        assert_eq!(&got[..3], &[p.x_m, p.y_m, p.z_m]);
        assert_eq!(got[3], p.intensity as f32);
        assert_eq!(got[4], p.range_m);
        assert_eq!(got[5], p.azimuth_deg);
        assert_eq!(got[6], scan.row_elevation_deg[r]);
        assert_eq!(got[7], 1.0);
        let dt_us = (p.stamp_ns - scan.start_ns) as f64 / 1000.0;
        assert!(
            (got[8] as f64 - dt_us).abs() < 0.01,
            "{} vs {dt_us}",
            got[8]
        );
        // Row = elevation rank: z / range is the elevation's sine.
        let el = (p.z_m / p.range_m).asin().to_degrees();
        assert!((el - scan.row_elevation_deg[r]).abs() < 0.01);
        // Column from the azimuth, 0.2° wide from the cut.
        let phase = (p.azimuth_deg as f64 - scan.cut_azimuth_deg).rem_euclid(360.0);
        let w = 360.0 / cols as f64;
        assert!(
            phase >= c as f64 * w - 1e-4 && phase < (c + 1) as f64 * w + 1e-4,
            "column {c} for {phase}°"
        );
    }
    // Rows run from the highest laser down.
    assert!(scan.row_elevation_deg.windows(2).all(|w| w[0] >= w[1]));
}

#[test]
fn vlp32c_image_matches_oracle_with_collisions() {
    // 0.19° per firing (~573 RPM): 1895 firings per rotation into 1800 columns, so some
    // cells get two firings.
    let s = scans(Model::Vlp32c, ReturnMode::Strongest, 19, 330, 0.0);
    let full: Vec<&Scan> = s.iter().filter(|s| s.complete).collect();
    assert!(!full.is_empty());
    for scan in full {
        assert_eq!(scan.row_elevation_deg.len(), 32);
        let img = RangeImage::from_scan(scan, 1800);
        let placed = img.cell_point.iter().filter(|&&p| p != NO_POINT).count();
        assert!(placed < scan.points.len(), "expected collisions");
        check(scan, 1800);
    }
}

#[test]
fn vlp16_dual_image_prefers_strongest_and_other_widths() {
    let s = scans(Model::Vlp16, ReturnMode::Dual, 40, 320, 45.0);
    let scan = s.iter().find(|s| s.complete).unwrap();
    assert_eq!(scan.row_elevation_deg.len(), 16);
    for cols in [1800, 1024, 360, 1] {
        check(scan, cols);
    }
}

#[test]
fn refilled_image_equals_fresh_one() {
    let s = scans(Model::Vlp16, ReturnMode::Strongest, 40, 200, 10.0);
    let mut img = RangeImage::from_scan(&s[1], 900);
    img.fill(&s[0], 1800);
    assert_eq!(img, RangeImage::from_scan(&s[0], 1800));
}
