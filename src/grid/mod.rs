//! (placeholder until this stage lands)

use serde::{Deserialize, Serialize};

/// `[grid]` section (placeholder).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {}

impl GridConfig {
    pub fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}
