//! Mass sources from model files, whatever made them: a GLR model (JSON, `"kind": "glr"`,
//! `labeler classify train`) or a network (safetensors, `labeler train`). The grid mapper and
//! `classify` only see [`MassSource`].

use std::io::Read;
use std::path::Path;

use crate::evidential::glr::GlrModel;
use crate::evidential::source::{EvidentialError, MassSource};
use crate::nn::model::{NetworkModel, NnError};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    #[error(transparent)]
    Evidential(#[from] EvidentialError),
    #[error(transparent)]
    Network(#[from] NnError),
}

/// Load a mass source, telling a safetensors file (an 8-byte header length, then a JSON
/// header) from a JSON model by its first bytes, not its name.
pub fn load_source(path: &Path) -> Result<Box<dyn MassSource>, SourceError> {
    let shown = path.display().to_string();
    let read_err = |source| EvidentialError::Read {
        path: shown.clone(),
        source,
    };
    let mut head = [0u8; 9];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut head))
        .map_err(|e| SourceError::from(read_err(e)))?;
    if n == 9 && head[8] == b'{' && u64::from_le_bytes(head[..8].try_into().unwrap()) > 1 {
        let model = NetworkModel::load(path, &burn::tensor::Device::flex())?;
        return Ok(Box::new(model));
    }
    let text = std::fs::read_to_string(path).map_err(read_err)?;
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| EvidentialError::Parse {
            path: shown.clone(),
            message: e.to_string(),
        })?;
    match value.get("kind").and_then(|k| k.as_str()) {
        Some("glr") => Ok(Box::new(
            GlrModel::from_json(&text, &shown).map_err(EvidentialError::from)?,
        )),
        other => Err(EvidentialError::UnknownKind {
            path: shown,
            found: other.unwrap_or("(none)").to_string(),
        }
        .into()),
    }
}
