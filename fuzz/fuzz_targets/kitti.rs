//! SemanticKITTI frame: the input's first 16·⌊n/20⌋ bytes as a .bin (float32 x y z remission),
//! the next 4 bytes per point as its .label → `parse_kitti_bin`, both ground methods
//! (`segment_cloud`), `Tally::of` and its report. Counts must add up.
#![no_main]

use labeler::ground::eval::{parse_kitti_bin, segment_cloud, CloudOptions, Tally};
use labeler::ground::organise::SphericalParams;
use labeler::ground::{GroundConfig, Method, PatchworkState};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = parse_kitti_bin(data);
    let n = data.len() / 20;
    let (bin, rest) = data.split_at(16 * n);
    let Ok((xyz, remission)) = parse_kitti_bin(bin) else {
        panic!("{} bytes is a multiple of 16", bin.len());
    };
    assert_eq!(xyz.len(), n);
    assert_eq!(remission.len(), n);
    let labels: Vec<u32> = rest[..4 * n]
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let cfg = GroundConfig::default();
    let opts = CloudOptions {
        sensor: None,
        cols: 2048,
        spherical: SphericalParams {
            rows: 64,
            fov_up_deg: 3.0,
            fov_down_deg: -25.0,
        },
        sensor_height_m: 1.73,
    };
    for method in [Method::Chu, Method::Patchwork] {
        let mut state = PatchworkState::new(&cfg.patchwork);
        let (flags, _) = segment_cloud(
            &cfg,
            method,
            &xyz,
            Some(&remission),
            None,
            &opts,
            &mut state,
        );
        assert_eq!(flags.len(), n, "{method:?}");
        let tally = Tally::of(&xyz, &labels, &flags);
        let _ = tally.report();
    }
});
