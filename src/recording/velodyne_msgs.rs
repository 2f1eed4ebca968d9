//! `velodyne_msgs/msg/VelodyneScan` and `VelodynePacket` read from CDR without copying:
//!
//! ```text
//! VelodyneScan:   std_msgs/Header header (Time stamp, string frame_id), VelodynePacket[] packets
//! VelodynePacket: builtin_interfaces/Time stamp, uint8[1206] data
//! ```
//! A packet is 8 + 1206 = 1214 bytes and starts 4-aligned, so packets sit at a fixed
//! 1216-byte stride after the sequence length: the whole layout is checked once up front and
//! a packet is then read by index.

use super::cdr::{CdrError, CdrReader};
use super::VELODYNE_PACKET_LEN;

/// ROS 2 type name of a scan message.
pub const SCAN_TYPE: &str = "velodyne_msgs/msg/VelodyneScan";
/// ROS 2 type name of a single-packet message.
pub const PACKET_TYPE: &str = "velodyne_msgs/msg/VelodynePacket";

/// Serialised size of one `VelodynePacket` (stamp + data), before padding.
const PACKET_CDR_LEN: usize = 8 + VELODYNE_PACKET_LEN;
/// Distance between consecutive packets in a sequence (each starts 4-aligned).
const PACKET_STRIDE: usize = PACKET_CDR_LEN.div_ceil(4) * 4;

/// A checked VelodyneScan message; packets are read from the borrowed bytes on demand.
#[derive(Debug, Clone, Copy)]
pub struct ScanView<'a> {
    /// `header.stamp`, ns since the epoch.
    pub stamp_ns: i64,
    /// `header.frame_id`.
    pub frame_id: &'a str,
    reader: CdrReader<'a>,
    first_packet_pos: usize,
    count: usize,
}

impl<'a> ScanView<'a> {
    /// Check the header and that all packets the sequence claims are present.
    pub fn parse(message: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(message)?;
        let stamp_ns = r.ros_time_ns()?;
        let frame_id = r.string()?;
        let count = r.sequence_len(PACKET_CDR_LEN)?;
        // The first packet's stamp is 4-aligned; the last needs its full 1214 bytes.
        r.align(4)?;
        let first_packet_pos = r.position();
        if count > 0 {
            let end = first_packet_pos + (count - 1) * PACKET_STRIDE + PACKET_CDR_LEN;
            let total = first_packet_pos + r.remaining();
            if end > total {
                return Err(CdrError::SequenceTooLong {
                    offset: r.message_offset() - 4,
                    count: count as u32,
                    elem_size: PACKET_STRIDE,
                    available: r.remaining(),
                });
            }
        }
        Ok(ScanView {
            stamp_ns,
            frame_id,
            reader: r,
            first_packet_pos,
            count,
        })
    }

    /// Number of packets in the scan.
    pub fn len(&self) -> usize {
        self.count
    }

    /// True for a scan without packets.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Packet `i` (stamp ns, payload); `None` past the end. Cannot fail once `parse` passed.
    pub fn packet(&self, i: usize) -> Option<(i64, &'a [u8; VELODYNE_PACKET_LEN])> {
        if i >= self.count {
            return None;
        }
        let mut r = self.reader;
        r.seek(self.first_packet_pos + i * PACKET_STRIDE);
        read_packet(&mut r).ok()
    }

    /// All packets in order.
    pub fn packets(&self) -> impl Iterator<Item = (i64, &'a [u8; VELODYNE_PACKET_LEN])> + '_ {
        (0..self.count).filter_map(|i| self.packet(i))
    }
}

/// Read a whole `VelodynePacket` message (one packet per message).
pub fn parse_packet(message: &[u8]) -> Result<(i64, &[u8; VELODYNE_PACKET_LEN]), CdrError> {
    let mut r = CdrReader::new(message)?;
    read_packet(&mut r)
}

fn read_packet<'a>(
    r: &mut CdrReader<'a>,
) -> Result<(i64, &'a [u8; VELODYNE_PACKET_LEN]), CdrError> {
    let stamp_ns = r.ros_time_ns()?;
    let data = r.byte_array::<VELODYNE_PACKET_LEN>()?;
    Ok((stamp_ns, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    use proptest::prelude::*;

    #[test]
    fn stride_matches_cdr_padding() {
        assert_eq!(PACKET_STRIDE, 1216);
    }

    /// A little-endian scan with `n` packets, built by hand from the layout.
    fn scan_bytes(n: u32, frame_id: &str) -> Vec<u8> {
        let mut b = vec![0, 1, 0, 0];
        b.extend(5i32.to_le_bytes());
        b.extend(6u32.to_le_bytes());
        b.extend((frame_id.len() as u32 + 1).to_le_bytes());
        b.extend(frame_id.as_bytes());
        b.push(0);
        while (b.len() - 4) % 4 != 0 {
            b.push(0);
        }
        b.extend(n.to_le_bytes());
        for i in 0..n {
            while (b.len() - 4) % 4 != 0 {
                b.push(0xEE);
            }
            b.extend((i as i32).to_le_bytes());
            b.extend(7u32.to_le_bytes());
            b.extend(std::iter::repeat_n(i as u8, VELODYNE_PACKET_LEN));
        }
        b
    }

    #[test]
    fn hand_built_scan_reads_back() {
        let b = scan_bytes(3, "abc");
        let v = ScanView::parse(&b).unwrap();
        assert_eq!((v.stamp_ns, v.frame_id, v.len()), (5_000_000_006, "abc", 3));
        let p: Vec<_> = v.packets().collect();
        assert_eq!(p[2].0, 2_000_000_007);
        assert!(p[2].1.iter().all(|&x| x == 2));
        assert!(v.packet(3).is_none());
    }

    #[test]
    fn every_truncation_is_an_error_not_a_panic() {
        let b = scan_bytes(2, "velodyne");
        for cut in 0..b.len() {
            assert!(ScanView::parse(&b[..cut]).is_err(), "cut at {cut}");
        }
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..4000)) {
            if let Ok(v) = ScanView::parse(&bytes) {
                // A scan that parses yields every packet it claims.
                prop_assert_eq!(v.packets().count(), v.len());
            }
            let _ = parse_packet(&bytes);
        }

        #[test]
        fn mutated_scans_never_panic(
            n in 0u32..3,
            id in "[a-z]{0,9}",
            flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8),
            cut in any::<usize>(),
        ) {
            let mut b = scan_bytes(n, &id);
            for (at, v) in flips {
                let i = at % b.len();
                b[i] = v;
            }
            let end = cut % (b.len() + 1);
            if let Ok(v) = ScanView::parse(&b[..end]) {
                prop_assert_eq!(v.packets().count(), v.len());
            }
        }
    }
}
