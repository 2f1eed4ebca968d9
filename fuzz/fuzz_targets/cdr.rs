//! Arbitrary bytes → the CDR reader: `velodyne_msgs/msg/VelodyneScan` and `VelodynePacket`
//! messages (packets then go through the decoder), and a byte-driven sequence of primitive
//! reads. Must never panic; reads never run past the buffer.
#![no_main]

use labeler::recording::velodyne_msgs::parse_packet;
use labeler::recording::{CdrReader, ScanView};
use labeler::sensor::velodyne::{Calibration, DecodeConfig, Model, ScanAssembler};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The whole input as a scan message; its packets into the assembler.
    if let Ok(scan) = ScanView::parse(data) {
        assert!(scan.len() <= data.len() / 1214);
        let model = Model::Vlp32c;
        let asm = ScanAssembler::new(&DecodeConfig::default(), model, true, &Calibration::builtin(model));
        if let Ok(mut asm) = asm {
            let mut n = 0;
            for (stamp_ns, bytes) in scan.packets() {
                let _ = asm.push(stamp_ns, bytes);
                n += 1;
            }
            assert_eq!(n, scan.len());
            let _ = asm.finish();
        }
    }
    let _ = parse_packet(data);
    // First byte: number of op codes that follow; the rest is the message.
    let Some((&n, rest)) = data.split_first() else {
        return;
    };
    let n = (n as usize % 32).min(rest.len());
    let (ops, message) = rest.split_at(n);
    let Ok(mut r) = CdrReader::new(message) else {
        return;
    };
    let payload_len = message.len() - 4;
    for &op in ops {
        let ok = match op % 16 {
            0 => r.u8().is_ok(),
            1 => r.u16().is_ok(),
            2 => r.u32().is_ok(),
            3 => r.u64().is_ok(),
            4 => r.f32().is_ok(),
            5 => r.f64().is_ok(),
            6 => r.string().is_ok(),
            7 => r.byte_sequence().is_ok(),
            8 => r.sequence_len((op / 16) as usize).is_ok(),
            9 => r.align([1, 2, 4, 8][(op / 16) as usize % 4]).is_ok(),
            10 => r.ros_time_ns().is_ok(),
            11 => r.f64_array::<9>().is_ok(),
            12 => r.byte_array::<7>().is_ok(),
            13 => r.bytes((op / 16) as usize).is_ok(),
            14 => r.bool().is_ok(),
            _ => {
                r.seek((op / 16) as usize);
                true
            }
        };
        if ok && op % 16 != 15 {
            assert!(r.position() <= payload_len);
        }
        assert_eq!(r.remaining(), payload_len.saturating_sub(r.position()));
    }
});
