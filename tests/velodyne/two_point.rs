//! The ROS driver's two-point distance correction (`two_pt_correction_available`), checked
//! against the formula written out here in f64 from the HDL-64E manual / ROS
//! `velodyne_pointcloud` conventions, on synthetic HDL-32E packets with per-laser offsets.

use labeler::sensor::velodyne::testing::Synth;
use labeler::sensor::velodyne::{
    Calibration, DecodeConfig, Model, ReturnMode, Scan, ScanAssembler,
};

const RES_M: f64 = 0.002;
const BLOCK_US: f64 = 46.08;
const LASER_US: f64 = 1.152;

#[derive(Clone, Copy)]
struct Laser {
    vert: f64,
    rot: f64,
    dc: f64,
    dcx: f64,
    dcy: f64,
    vo: f64,
    ho: f64,
    two_pt: bool,
}

fn lasers() -> Vec<Laser> {
    (0..32)
        .map(|i| {
            let f = i as f64;
            Laser {
                vert: (-30.0 + 1.3 * f).to_radians(),
                rot: ((f % 5.0) - 2.0).to_radians() * 0.7,
                dc: 1.1 + 0.01 * f,
                dcx: 1.1 + 0.01 * f + 0.05 * ((f % 3.0) - 1.0) + 0.02,
                dcy: 1.1 + 0.01 * f - 0.04 * ((f % 4.0) - 1.5),
                vo: 0.2 - 0.005 * f,
                ho: if i % 2 == 0 { 0.026 } else { -0.026 },
                // One laser without the flag: its x/y values equal dist_correction.
                two_pt: i != 7,
            }
        })
        .map(|mut l| {
            if !l.two_pt {
                (l.dcx, l.dcy) = (l.dc, l.dc);
            }
            l
        })
        .collect()
}

fn yaml(ls: &[Laser]) -> String {
    let mut s = String::from("num_lasers: 32\ndistance_resolution: 0.002\nlasers:\n");
    for (i, l) in ls.iter().enumerate() {
        s += &format!(
            "- {{laser_id: {i}, vert_correction: {}, rot_correction: {}, dist_correction: {}, dist_correction_x: {}, dist_correction_y: {}, vert_offset_correction: {}, horiz_offset_correction: {}, two_pt_correction_available: {}, focal_distance: 0.0, focal_slope: 0.0}}\n",
            l.vert, l.rot, l.dc, l.dcx, l.dcy, l.vo, l.ho, l.two_pt
        );
    }
    s
}

/// Raw distance of (firing index over the stream, channel): unique per firing.
fn raw_of(firing: u64, ch: usize) -> u16 {
    (400 + 40 * firing + ch as u64) as u16
}

/// Expected sensor-frame point, f64, ROS driver formula (its frame: x right, y forward),
/// then REP 103 (x forward = its y, y left = −its x).
fn expected(l: &Laser, raw: u16, az_cdeg: f64) -> [f64; 3] {
    let d = raw as f64 * RES_M + l.dc;
    let a = (az_cdeg / 100.0).to_radians();
    let (cos_a, sin_a) = (a.cos(), a.sin());
    let (cv, sv) = (l.vert.cos(), l.vert.sin());
    let xy = d * cv - l.vo * sv;
    let xx = (xy * sin_a - l.ho * cos_a).abs();
    let yy = (xy * cos_a + l.ho * sin_a).abs();
    let (mut cx, mut cy) = (0.0, 0.0);
    if l.two_pt {
        cx = (l.dc - l.dcx) * (xx - 2.4) / (25.04 - 2.4) + l.dcx - l.dc;
        cy = (l.dc - l.dcy) * (yy - 1.93) / (25.04 - 1.93) + l.dcy - l.dc;
    }
    let xy_x = (d + cx) * cv - l.vo * sv;
    let ros_x = xy_x * sin_a - l.ho * cos_a;
    let xy_y = (d + cy) * cv - l.vo * sv;
    let ros_y = xy_y * cos_a + l.ho * sin_a;
    let z = (d + cy) * sv + l.vo * cv;
    [ros_y, -ros_x, z]
}

fn decode(calib: &Calibration, synth: &Synth, packets: u64) -> Vec<Scan> {
    let config = DecodeConfig::default();
    let mut asm = ScanAssembler::new(&config, Model::Hdl32e, false, calib).unwrap();
    let mut scans = Vec::new();
    for k in 0..packets {
        let p = synth.packet(k, |f, ch| [(raw_of(k * 12 + f as u64, ch), 9), (0, 0)]);
        let stamp = 1_700_000_000_000_000_000 + (synth.packet_toh_us(k) * 1000.0) as i64;
        scans.extend(asm.push(stamp, &p).unwrap());
    }
    scans.extend(asm.finish());
    scans
}

#[test]
fn two_point_correction_matches_the_ros_formula() {
    let ls = lasers();
    let calib = Calibration::from_ros_yaml(&yaml(&ls)).unwrap();
    assert_eq!(calib.lasers[3].two_point_m, Some((ls[3].dcx, ls[3].dcy)));
    assert_eq!(calib.lasers[7].two_point_m, None);
    let synth = Synth {
        model: Model::Hdl32e,
        mode: ReturnMode::Strongest,
        step_cdeg: 17,
        start_az_cdeg: 35_000,
        start_toh_us: 5e8,
    };
    let packets = 100;
    let scans = decode(&calib, &synth, packets);
    let (mut n, mut worst, mut moved) = (0usize, 0f64, 0f64);
    for p in scans.iter().flat_map(|s| &s.points) {
        let ch = p.laser_id as usize;
        // Which firing: the raw distance encodes it, the range gives the raw distance back.
        let raw = ((p.range_m as f64 - ls[ch].dc) / RES_M).round() as u16;
        let firing = (raw as u64 - 400 - ch as u64) / 40;
        assert_eq!(raw_of(firing, ch), raw, "laser {ch}: range {} m", p.range_m);
        let (k, f) = (firing / 12, (firing % 12) as usize);
        let block_az = synth.block_azimuth_cdeg(k, f) as f64;
        let az = block_az + synth.step_cdeg as f64 * (LASER_US * ch as f64 / BLOCK_US)
            - ls[ch].rot.to_degrees() * 100.0;
        let e = expected(&ls[ch], raw, az);
        let got = [p.x_m as f64, p.y_m as f64, p.z_m as f64];
        let err = (0..3).map(|i| (got[i] - e[i]).powi(2)).sum::<f64>().sqrt();
        worst = worst.max(err);
        // How far the correction moves the point: the test must be able to fail.
        let one = Laser {
            two_pt: false,
            ..ls[ch]
        };
        let e1 = expected(&one, raw, az);
        moved = moved.max((0..3).map(|i| (e1[i] - e[i]).powi(2)).sum::<f64>().sqrt());
        n += 1;
    }
    assert_eq!(n, packets as usize * 12 * 32, "every firing decodes");
    assert!(worst < 5e-4, "worst error {worst} m over {n} points");
    assert!(
        moved > 0.02,
        "the correction moves points by up to {moved} m"
    );
    println!("{n} points, worst error {worst:.2e} m, correction up to {moved:.3} m");
}

#[test]
fn x_y_corrections_without_the_flag_are_refused() {
    let mut ls = lasers();
    ls[5].two_pt = false;
    let e = Calibration::from_ros_yaml(&yaml(&ls))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("laser_id 5") && e.contains("two_pt_correction_available"),
        "{e}"
    );
}
