//! (placeholder until this stage lands)

use serde::{Deserialize, Serialize};

/// `[map]` section (placeholder).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapConfig {}

impl MapConfig {
    pub fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}
