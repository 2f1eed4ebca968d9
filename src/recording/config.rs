//! `[recording]` settings.

use serde::{Deserialize, Serialize};

use super::Ports;

/// Recording input settings (`[recording]` in labeler.toml).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingConfig {
    /// UDP destination port of Velodyne data packets in pcap captures. Default 2368.
    pub data_port: u16,
    /// UDP destination port of Velodyne position (NMEA) packets in pcap captures. Default 8308.
    pub position_port: u16,
}

impl Default for RecordingConfig {
    fn default() -> Self {
        RecordingConfig {
            data_port: 2368,
            position_port: 8308,
        }
    }
}

impl RecordingConfig {
    /// Ports must be non-zero and distinct.
    pub fn validate(&self) -> Result<(), String> {
        if self.data_port == 0 || self.position_port == 0 {
            return Err(format!(
                "data_port {} and position_port {} must be 1..=65535",
                self.data_port, self.position_port
            ));
        }
        if self.data_port == self.position_port {
            return Err(format!(
                "data_port and position_port are both {}; they must differ",
                self.data_port
            ));
        }
        Ok(())
    }

    pub(super) fn ports(&self) -> Ports {
        Ports {
            data: self.data_port,
            position: self.position_port,
        }
    }
}
