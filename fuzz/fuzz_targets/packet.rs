//! Arbitrary bytes → packet parse → decode → scans → range images, any model, return mode
//! and return filter. Must never panic; invariants of the outputs are checked.
#![no_main]

use labeler::sensor::velodyne::raw::{BLOCKS, BLOCK_LEN, PACKET_LEN, RETURN_MODE_OFFSET};
use labeler::sensor::velodyne::{
    packet_info, Calibration, DecodeConfig, Model, RangeImage, RawPacket, ReturnFilter, Scan,
    ScanAssembler, NO_POINT,
};
use libfuzzer_sys::fuzz_target;

/// Record size in the input: 8-byte recorder stamp + one packet.
const RECORD: usize = 8 + PACKET_LEN;

fuzz_target!(|data: &[u8]| {
    let Some((head, rest)) = data.split_first_chunk::<4>() else {
        return;
    };
    let model = [Model::Vlp32c, Model::Vlp16, Model::Hdl32e][head[0] as usize % 3];
    let returns = [ReturnFilter::All, ReturnFilter::Strongest, ReturnFilter::Last][head[1] as usize % 3];
    let forced = head[2] & 1 != 0;
    // Bit 1: repair the framing (flags, azimuth range, mode, product id, dual pairs) so the
    // payload reaches the decoder and the assembler instead of stopping at the layout check.
    let repair = head[2] & 2 != 0;
    let columns = [1800, 1, 7, 1024, 36000][(head[2] >> 2) as usize % 5];
    let config = DecodeConfig {
        cut_azimuth_deg: head[3] as f64 * (360.0 / 256.0),
        min_range_m: [0.0, 0.3, 5.0][(head[2] >> 5) as usize % 3],
        returns,
        columns,
        ..DecodeConfig::default()
    };
    if config.validate().is_err() {
        return;
    }
    let Ok(mut asm) = ScanAssembler::new(&config, model, forced, &Calibration::builtin(model)) else {
        return;
    };
    let mut img: Option<RangeImage> = None;
    let mut check = |s: Scan| {
        assert!(s.points.iter().all(|p| (0.0..360.0).contains(&p.azimuth_deg)));
        assert!(s.points.iter().all(|p| (p.ring as usize) < s.row_elevation_deg.len()));
        let i = img.get_or_insert_with(|| RangeImage::from_scan(&s, columns));
        i.fill(&s, columns);
        assert_eq!(i.point_cell.len(), s.points.len());
        for (cell, &pi) in i.cell_point.iter().enumerate() {
            if pi != NO_POINT {
                let (r, c) = i.point_cell[pi as usize];
                assert_eq!(r as usize * i.cols + c as usize, cell);
            }
        }
    };
    for record in rest.chunks(RECORD) {
        let (stamp, bytes) = record.split_at(record.len().min(8));
        let mut s = [0u8; 8];
        s[..stamp.len()].copy_from_slice(stamp);
        let stamp_ns = i64::from_le_bytes(s);
        let mut packet = bytes.to_vec();
        if repair && packet.len() == PACKET_LEN {
            frame(&mut packet, model);
            assert!(RawPacket::parse(&packet).is_ok());
        }
        let _ = packet_info(&packet);
        if let Ok(scans) = asm.push(stamp_ns, &packet) {
            scans.into_iter().for_each(&mut check);
        }
    }
    asm.finish().into_iter().for_each(&mut check);
});

/// Make `p` pass the layout check while keeping as much of the fuzzer's payload as possible.
fn frame(p: &mut [u8], model: Model) {
    let mode = 0x37 + p[RETURN_MODE_OFFSET] % 3;
    p[RETURN_MODE_OFFSET] = mode;
    p[RETURN_MODE_OFFSET + 1] = model.product_id();
    let toh = u32::from_le_bytes([p[1200], p[1201], p[1202], p[1203]]) % 3_600_000_000;
    p[1200..1204].copy_from_slice(&toh.to_le_bytes());
    for b in 0..BLOCKS {
        let o = b * BLOCK_LEN;
        p[o] = 0xFF;
        p[o + 1] = 0xEE;
        let mut az = u16::from_le_bytes([p[o + 2], p[o + 3]]) % 36000;
        if mode == 0x39 && b % 2 == 1 {
            az = u16::from_le_bytes([p[o - BLOCK_LEN + 2], p[o - BLOCK_LEN + 3]]);
        }
        p[o + 2..o + 4].copy_from_slice(&az.to_le_bytes());
    }
}
