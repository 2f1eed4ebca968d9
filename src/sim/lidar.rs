//! VLP-32C model: laser table, firing timing and the 1206-byte packet encoder.

use crate::recording::VELODYNE_PACKET_LEN;

/// VLP-32C laser table in firing order: (elevation °, ROS `rot_correction` °), the decoder's
/// built-in table (checked against the VeloView calibration file in the decoder's tests).
pub use crate::sensor::velodyne::VLP32C_LASERS_DEG;

/// Lasers per block.
pub const LASERS: usize = 32;
/// Blocks per packet.
pub const BLOCKS: usize = 12;
/// One firing sequence (all 32 lasers, in pairs, plus recharge), µs.
pub const FIRING_SEQUENCE_US: f64 = 55.296;
/// Delay between laser pairs inside a sequence, µs.
pub const PAIR_DELAY_US: f64 = 2.304;
/// Range unit of the VLP-32C, m.
pub const DISTANCE_UNIT_M: f64 = 0.004;
/// Product id byte of the VLP-32C.
pub const PRODUCT_ID_VLP32C: u8 = 0x28;

/// Return mode byte 1204.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReturnMode {
    Strongest,
    Last,
    Dual,
}

impl ReturnMode {
    pub fn byte(self) -> u8 {
        match self {
            ReturnMode::Strongest => 0x37,
            ReturnMode::Last => 0x38,
            ReturnMode::Dual => 0x39,
        }
    }
    /// Blocks that share one firing sequence (2 in dual mode).
    pub fn blocks_per_sequence(self) -> usize {
        if self == ReturnMode::Dual {
            2
        } else {
            1
        }
    }
}

/// Firing time of `laser` relative to the start of its firing sequence, µs.
pub fn laser_offset_us(laser: usize) -> f64 {
    PAIR_DELAY_US * (laser / 2) as f64
}

/// Unit beam direction in the sensor frame (REP 103) for rotor azimuth `azimuth_deg`.
/// x = cosω·cos(α−rc), y = −cosω·sin(α−rc), z = sinω.
pub fn beam_dir_sensor(laser: usize, azimuth_deg: f64) -> [f64; 3] {
    let (elev, rc) = VLP32C_LASERS_DEG[laser];
    let w = elev.to_radians();
    let a = (azimuth_deg - rc).to_radians();
    [w.cos() * a.cos(), -w.cos() * a.sin(), w.sin()]
}

/// One channel of one block as it goes on the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Channel {
    /// Distance in 4 mm units, 0 = no return.
    pub distance_raw: u16,
    pub reflectivity: u8,
}

/// One block: rotor azimuth in 0.01° and 32 channels.
#[derive(Debug, Clone, Copy, Default)]
pub struct Block {
    pub azimuth_cdeg: u16,
    pub channels: [Channel; LASERS],
}

/// Encode 12 blocks into a VLP-32C data packet. `stamp_us_of_hour` is the time of the first
/// firing of block 0, µs past the top of the hour.
pub fn encode_packet(
    blocks: &[Block; BLOCKS],
    stamp_us_of_hour: u32,
    mode: ReturnMode,
) -> [u8; VELODYNE_PACKET_LEN] {
    let mut p = [0u8; VELODYNE_PACKET_LEN];
    for (i, b) in blocks.iter().enumerate() {
        let o = i * 100;
        p[o] = 0xFF;
        p[o + 1] = 0xEE;
        p[o + 2..o + 4].copy_from_slice(&b.azimuth_cdeg.to_le_bytes());
        for (j, c) in b.channels.iter().enumerate() {
            let q = o + 4 + 3 * j;
            p[q..q + 2].copy_from_slice(&c.distance_raw.to_le_bytes());
            p[q + 2] = c.reflectivity;
        }
    }
    p[1200..1204].copy_from_slice(&stamp_us_of_hour.to_le_bytes());
    p[1204] = mode.byte();
    p[1205] = PRODUCT_ID_VLP32C;
    p
}

/// Quantise a measured range to the 4 mm wire unit; None past the u16 range.
pub fn quantise_range(range_m: f64) -> Option<u16> {
    let q = (range_m / DISTANCE_UNIT_M).round();
    if (1.0..=u16::MAX as f64).contains(&q) {
        Some(q as u16)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packet_layout_matches_spec() {
        let mut blocks = [Block::default(); BLOCKS];
        blocks[3].azimuth_cdeg = 35999;
        blocks[3].channels[31] = Channel {
            distance_raw: 0x1234,
            reflectivity: 77,
        };
        let p = encode_packet(&blocks, 3_599_999_999, ReturnMode::Dual);
        assert_eq!(&p[300..302], &[0xFF, 0xEE]);
        assert_eq!(u16::from_le_bytes([p[302], p[303]]), 35999);
        let q = 300 + 4 + 3 * 31;
        assert_eq!(u16::from_le_bytes([p[q], p[q + 1]]), 0x1234);
        assert_eq!(p[q + 2], 77);
        assert_eq!(
            u32::from_le_bytes([p[1200], p[1201], p[1202], p[1203]]),
            3_599_999_999
        );
        assert_eq!(p[1204], 0x39);
        assert_eq!(p[1205], 0x28);
    }

    #[test]
    fn beam_direction_follows_ros_convention() {
        // Laser 5: elevation 0, rc 1.4 → at α = 1.4° the beam points straight ahead.
        let d = beam_dir_sensor(5, 1.4);
        assert!((d[0] - 1.0).abs() < 1e-12 && d[1].abs() < 1e-12 && d[2].abs() < 1e-12);
        // Azimuth grows clockwise: α = 90°+rc points to −y (right).
        let d = beam_dir_sensor(5, 91.4);
        assert!((d[1] + 1.0).abs() < 1e-12);
        let d = beam_dir_sensor(0, 0.0);
        assert!((d[2] - (-25f64).to_radians().sin()).abs() < 1e-12);
    }

    #[test]
    fn quantisation_is_4mm() {
        assert_eq!(quantise_range(1.0), Some(250));
        assert_eq!(quantise_range(1.0019), Some(250));
        assert_eq!(quantise_range(0.0), None);
        assert_eq!(quantise_range(300.0), None);
    }
}
