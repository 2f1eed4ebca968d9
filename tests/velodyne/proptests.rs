//! Random bytes into the packet decoder and assembler: errors, never panics.

use labeler::sensor::velodyne::testing::Synth;
use labeler::sensor::velodyne::{
    packet_info, Calibration, DecodeConfig, Model, RangeImage, ReturnMode, ScanAssembler,
};
use proptest::prelude::*;

fn assembler(model: Model, forced: bool) -> ScanAssembler {
    ScanAssembler::new(
        &DecodeConfig::default(),
        model,
        forced,
        &Calibration::builtin(model),
    )
    .unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1300), stamp in any::<i64>()) {
        let _ = packet_info(&bytes);
        let mut asm = assembler(Model::Vlp32c, true);
        let _ = asm.push(stamp, &bytes);
        prop_assert!(asm.counters().packets + asm.counters().corrupt == 1);
    }

    /// Valid framing (flags, azimuths in range, known modes) with random payload: decodes,
    /// and every scan turns into a range image.
    #[test]
    fn framed_random_packets_decode(
        seeds in proptest::collection::vec((any::<[u8; 32]>(), 0u16..36000, any::<u32>(), 0u8..3, any::<i64>()), 1..40),
        model_i in 0usize..3,
    ) {
        let model = [Model::Vlp32c, Model::Vlp16, Model::Hdl32e][model_i];
        let mut asm = assembler(model, false);
        let synth = Synth { model, mode: ReturnMode::Strongest, step_cdeg: 20, start_az_cdeg: 0, start_toh_us: 0.0 };
        let mut images = 0;
        for (fill, az, toh, mode, stamp) in seeds {
            let mut p = synth.packet(0, |f, ch| {
                let b = fill[(f + ch) % 32];
                [(u16::from_le_bytes([b, fill[ch]]), b), (b as u16 * 3, b)]
            });
            for b in 0..12 {
                let a = (az as u32 + b as u32 * (fill[b] as u32)) % 36000;
                let a = if mode == 2 { (az as u32 + (b as u32 / 2) * 7) % 36000 } else { a };
                p[b * 100 + 2..b * 100 + 4].copy_from_slice(&(a as u16).to_le_bytes());
            }
            p[1200..1204].copy_from_slice(&(toh % 3_600_000_000).to_le_bytes());
            p[1204] = 0x37 + mode;
            for s in asm.push(stamp, &p).unwrap() {
                let img = RangeImage::from_scan(&s, 1800);
                prop_assert_eq!(img.point_cell.len(), s.points.len());
                images += 1;
            }
        }
        for s in asm.finish() {
            let _ = RangeImage::from_scan(&s, 7);
            images += 1;
        }
        prop_assert!(images >= 1);
    }

    #[test]
    fn arbitrary_calibration_text_never_panics(text in "\\PC{0,200}") {
        let _ = Calibration::from_ros_yaml(&text);
    }
}
