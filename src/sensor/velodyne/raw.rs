//! The Velodyne data packet exactly as sent: 1206-byte UDP payload, 12 blocks of
//! (flag `FF EE`, azimuth u16 LE in 0.01°, 32 × (distance u16 LE, reflectivity u8)),
//! then u32 LE µs past the top of the hour, return mode byte and product id byte.

use super::{Model, ReturnMode};

pub const PACKET_LEN: usize = 1206;
pub const BLOCKS: usize = 12;
pub const CHANNELS: usize = 32;
pub const BLOCK_LEN: usize = 100;
/// `FF EE` read as a little-endian u16.
pub const BLOCK_FLAG: u16 = 0xEEFF;
pub const STAMP_OFFSET: usize = 1200;
pub const RETURN_MODE_OFFSET: usize = 1204;
pub const PRODUCT_ID_OFFSET: usize = 1205;
/// µs in one hour: the top-of-hour stamp is always below this.
pub const HOUR_US: u32 = 3_600_000_000;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum RawError {
    #[error("packet is {found} bytes, expected {expected}")]
    Length { expected: usize, found: usize },
    #[error("block {block}: flag bytes {found:02X?}, expected [FF, EE]")]
    BlockFlag { block: usize, found: [u8; 2] },
    #[error("block {block}: azimuth {found} (0.01°), expected 0..=35999")]
    Azimuth { block: usize, found: u16 },
    #[error(
        "return mode byte 0x{found:02X}, expected 0x37 (strongest), 0x38 (last) or 0x39 (dual)"
    )]
    ReturnMode { found: u8 },
    #[error("product id 0x{found:02X} unknown, expected 0x21 (HDL-32E), 0x22 (VLP-16) or 0x28 (VLP-32C)")]
    UnknownProduct { found: u8 },
    #[error("top-of-hour stamp {found} µs, expected < 3600000000")]
    Stamp { found: u32 },
    #[error("dual-return packet: blocks {first} and {second} have azimuths {first_cdeg} and {second_cdeg} (0.01°), expected equal")]
    DualPair {
        first: usize,
        second: usize,
        first_cdeg: u16,
        second_cdeg: u16,
    },
}

/// A checked view of one data packet: length, all 12 flags, azimuths, stamp and return mode
/// are valid. The product id is not checked here (a sensor override may apply).
#[derive(Debug, Clone, Copy)]
pub struct RawPacket<'a> {
    bytes: &'a [u8; PACKET_LEN],
    return_mode: ReturnMode,
}

impl<'a> RawPacket<'a> {
    pub fn parse(bytes: &'a [u8]) -> Result<RawPacket<'a>, RawError> {
        let bytes: &[u8; PACKET_LEN] = bytes.try_into().map_err(|_| RawError::Length {
            expected: PACKET_LEN,
            found: bytes.len(),
        })?;
        for block in 0..BLOCKS {
            let o = block * BLOCK_LEN;
            let flag = [bytes[o], bytes[o + 1]];
            if u16::from_le_bytes(flag) != BLOCK_FLAG {
                return Err(RawError::BlockFlag { block, found: flag });
            }
            let az = u16::from_le_bytes([bytes[o + 2], bytes[o + 3]]);
            if az >= 36000 {
                return Err(RawError::Azimuth { block, found: az });
            }
        }
        let return_mode = ReturnMode::from_byte(bytes[RETURN_MODE_OFFSET])?;
        let p = RawPacket { bytes, return_mode };
        let stamp = p.stamp_toh_us();
        if stamp >= HOUR_US {
            return Err(RawError::Stamp { found: stamp });
        }
        if return_mode == ReturnMode::Dual {
            for first in (0..BLOCKS).step_by(2) {
                let (a, b) = (p.azimuth_cdeg(first), p.azimuth_cdeg(first + 1));
                if a != b {
                    return Err(RawError::DualPair {
                        first,
                        second: first + 1,
                        first_cdeg: a,
                        second_cdeg: b,
                    });
                }
            }
        }
        Ok(p)
    }

    pub fn bytes(&self) -> &'a [u8; PACKET_LEN] {
        self.bytes
    }

    /// Block azimuth, 0.01°.
    #[inline]
    pub fn azimuth_cdeg(&self, block: usize) -> u16 {
        let o = block * BLOCK_LEN + 2;
        u16::from_le_bytes([self.bytes[o], self.bytes[o + 1]])
    }

    /// Raw distance of `channel` in `block`, in the model's distance unit; 0 = no return.
    #[inline]
    pub fn distance_raw(&self, block: usize, channel: usize) -> u16 {
        let o = block * BLOCK_LEN + 4 + channel * 3;
        u16::from_le_bytes([self.bytes[o], self.bytes[o + 1]])
    }

    #[inline]
    pub fn reflectivity(&self, block: usize, channel: usize) -> u8 {
        self.bytes[block * BLOCK_LEN + 4 + channel * 3 + 2]
    }

    /// µs past the top of the hour of the first firing of block 0.
    pub fn stamp_toh_us(&self) -> u32 {
        let o = STAMP_OFFSET;
        u32::from_le_bytes([
            self.bytes[o],
            self.bytes[o + 1],
            self.bytes[o + 2],
            self.bytes[o + 3],
        ])
    }

    /// The 100 bytes of `block`: flag, azimuth, 32 × (distance, reflectivity). Panics when
    /// `block` >= [`BLOCKS`] (a caller's bug, not bad input).
    #[inline]
    pub fn block(&self, block: usize) -> &'a [u8; BLOCK_LEN] {
        let (blocks, _) = self.bytes.as_chunks::<BLOCK_LEN>();
        &blocks[block]
    }

    pub fn return_mode(&self) -> ReturnMode {
        self.return_mode
    }

    pub fn product_id(&self) -> u8 {
        self.bytes[PRODUCT_ID_OFFSET]
    }
}

/// What `inspect` needs from one packet, read cheaply (full layout check included).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PacketInfo {
    pub product_id: u8,
    /// `Err` when the product id is unknown (a sensor override may still decode it).
    pub model: Result<Model, RawError>,
    pub return_mode: ReturnMode,
    pub stamp_toh_us: u32,
    pub first_azimuth_cdeg: u16,
}

pub fn packet_info(bytes: &[u8]) -> Result<PacketInfo, RawError> {
    let p = RawPacket::parse(bytes)?;
    Ok(PacketInfo {
        product_id: p.product_id(),
        model: Model::from_product_id(p.product_id()),
        return_mode: p.return_mode(),
        stamp_toh_us: p.stamp_toh_us(),
        first_azimuth_cdeg: p.azimuth_cdeg(0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::velodyne::testing::encode_packet;

    fn good(mode: ReturnMode) -> [u8; PACKET_LEN] {
        let az: [u16; BLOCKS] = std::array::from_fn(|b| (b as u16 / 2) * 40);
        encode_packet(
            0x28,
            mode,
            123_456,
            &az,
            &[[7; CHANNELS]; BLOCKS],
            &[[9; CHANNELS]; BLOCKS],
        )
    }

    #[test]
    fn fields_read_back() {
        let bytes = good(ReturnMode::Dual);
        let p = RawPacket::parse(&bytes).unwrap();
        assert_eq!(p.stamp_toh_us(), 123_456);
        assert_eq!(p.return_mode(), ReturnMode::Dual);
        assert_eq!(
            (
                p.azimuth_cdeg(11),
                p.distance_raw(3, 31),
                p.reflectivity(3, 31)
            ),
            (200, 7, 9)
        );
        let info = packet_info(&bytes).unwrap();
        assert_eq!(
            (info.model, info.first_azimuth_cdeg),
            (Ok(Model::Vlp32c), 0)
        );
    }

    #[test]
    fn layout_errors_name_what_was_wrong() {
        let base = good(ReturnMode::Dual);
        let err = |f: &dyn Fn(&mut Vec<u8>)| {
            let mut b = base.to_vec();
            f(&mut b);
            RawPacket::parse(&b).unwrap_err()
        };
        assert_eq!(
            err(&|b| b.truncate(1200)),
            RawError::Length {
                expected: 1206,
                found: 1200
            }
        );
        assert_eq!(
            err(&|b| b[500] = 0xAA),
            RawError::BlockFlag {
                block: 5,
                found: [0xAA, 0xEE]
            }
        );
        let e = err(&|b| b[702..704].copy_from_slice(&36000u16.to_le_bytes()));
        assert_eq!(
            e,
            RawError::Azimuth {
                block: 7,
                found: 36000
            }
        );
        assert_eq!(
            err(&|b| b[1204] = 0x3A),
            RawError::ReturnMode { found: 0x3A }
        );
        let e = err(&|b| b[1200..1204].copy_from_slice(&HOUR_US.to_le_bytes()));
        assert_eq!(e, RawError::Stamp { found: HOUR_US });
        let e = err(&|b| b[302..304].copy_from_slice(&41u16.to_le_bytes()));
        assert!(
            matches!(
                e,
                RawError::DualPair {
                    first: 2,
                    second: 3,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("blocks 2 and 3"), "{e}");
        // Single return: blocks need not pair up.
        let mut single = base;
        single[1204] = 0x37;
        single[302..304].copy_from_slice(&41u16.to_le_bytes());
        RawPacket::parse(&single).unwrap();
    }
}
