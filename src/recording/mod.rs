//! Recording input: ROS 2 bags (MCAP, sqlite3 .db3) and pcap/pcapng captures, read as
//! time-ordered streams. Everything streams: memory does not grow with the recording's length.
//!
//! Contract used by the rest of the crate (owned by this module):
//! - [`open`] sniffs the format from the file's magic bytes (and a bag folder's metadata.yaml).
//! - [`Recording::topics`] lists what the file holds (pcap: one pseudo-topic per UDP port).
//! - [`Recording::lidar_packets`] streams every Velodyne data packet in file order as
//!   [`LidarPacket`]s, unpacking `velodyne_msgs/msg/VelodyneScan` (or one `VelodynePacket` per
//!   message). An `Err` item is a skipped message (counted by the caller), iteration goes on;
//!   a fatal error (file unreadable past that point) is yielded once and ends the stream.

/// Length of a Velodyne data packet's UDP payload.
pub const VELODYNE_PACKET_LEN: usize = 1206;
/// Length of a Velodyne position packet's UDP payload.
pub const POSITION_PACKET_LEN: usize = 512;

/// One Velodyne data packet as recorded.
#[derive(Clone)]
pub struct LidarPacket {
    /// Time the recorder gave the packet, ns since the Unix epoch: the `stamp` of the packet
    /// inside a VelodyneScan, or the capture time of the pcap frame.
    pub stamp_ns: i64,
    /// Index of the bag message (or pcap frame) it came from, 0-based, for error messages.
    pub msg_index: u64,
    /// The 1206-byte UDP payload.
    pub data: [u8; VELODYNE_PACKET_LEN],
}

impl std::fmt::Debug for LidarPacket {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LidarPacket")
            .field("stamp_ns", &self.stamp_ns)
            .field("msg_index", &self.msg_index)
            .finish_non_exhaustive()
    }
}
