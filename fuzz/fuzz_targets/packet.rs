//! Arbitrary bytes into the Velodyne packet decoder and scan assembler.
//! Input: 8-byte recorder stamp, 1-byte model selector, then packets of 1206 bytes (a short
//! tail is fed as a short packet).
#![no_main]

use labeler::sensor::velodyne::{
    packet_info, Calibration, DecodeConfig, Model, RangeImage, ScanAssembler,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 9 {
        return;
    }
    let stamp = i64::from_le_bytes(data[..8].try_into().unwrap());
    let model = [Model::Vlp32c, Model::Vlp16, Model::Hdl32e][data[8] as usize % 3];
    let forced = data[8] & 0x80 != 0;
    let config = DecodeConfig::default();
    let Ok(mut asm) = ScanAssembler::new(&config, model, forced, &Calibration::builtin(model))
    else {
        return;
    };
    for (i, chunk) in data[9..].chunks(1206).enumerate() {
        let _ = packet_info(chunk);
        if let Ok(scans) = asm.push(stamp.wrapping_add(i as i64 * 1_000_000), chunk) {
            for s in scans {
                let _ = RangeImage::from_scan(&s, 1800);
            }
        }
    }
    for s in asm.finish() {
        let _ = RangeImage::from_scan(&s, 1800);
    }
});
