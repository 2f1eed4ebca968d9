//! Velodyne decoding (sans I/O: bytes in, values out).

use serde::{Deserialize, Serialize};

/// `[decode]` section (placeholder until the decoder lands).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecodeConfig {}

impl DecodeConfig {
    pub fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}
