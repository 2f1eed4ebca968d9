//! (placeholder until this stage lands)

use serde::{Deserialize, Serialize};

/// `[sim]` section (placeholder).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {}

impl SimConfig {
    pub fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}
