//! Fuzz the CDR reader and the VelodyneScan / VelodynePacket views: any bytes must give
//! values or errors, never a panic, and a scan that parses must yield every packet it claims.
#![no_main]

use labeler::recording::{velodyne_msgs, CdrReader, ScanView};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(view) = ScanView::parse(data) {
        assert_eq!(view.packets().count(), view.len());
    }
    let _ = velodyne_msgs::parse_packet(data);
    // Drive the generic reader with ops chosen by the input itself.
    if let Ok(mut r) = CdrReader::new(data) {
        for &op in data.iter().take(64) {
            let ok = match op % 8 {
                0 => r.u8().is_ok(),
                1 => r.u16().is_ok(),
                2 => r.u32().is_ok(),
                3 => r.f64().is_ok(),
                4 => r.string().is_ok(),
                5 => r.byte_sequence().is_ok(),
                6 => r.sequence_len(1214).is_ok(),
                _ => r.ros_time_ns().is_ok(),
            };
            if !ok {
                break;
            }
        }
    }
});
