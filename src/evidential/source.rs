//! Mass sources: anything that turns a decoder range image into one mass per pixel. The grid
//! mapper only knows this trait and [`load_source`].

use super::features;
use super::glr::{GlrError, GlrModel};
use super::mass::Mass;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvidentialError {
    #[error("{path}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a JSON model: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: model kind {found:?}, expected glr (JSON) or a network (safetensors)")]
    UnknownKind { path: String, found: String },
    #[error(transparent)]
    Glr(#[from] GlrError),
}

pub trait MassSource: Send + Sync {
    fn name(&self) -> &str;
    /// One mass per pixel (row-major rows×cols) of a range image in the decoder's channel order
    /// (sensor::velodyne::CHANNELS first; `channels` ≥ 9 per pixel); pixels with valid = 0 get
    /// Mass::VACUOUS. An image of the wrong shape (fewer than 9 channels, or a length other
    /// than rows·cols·channels) gives vacuous masses only, with a warning in the log.
    fn masses(&self, image: &[f32], rows: usize, cols: usize, channels: usize) -> Vec<Mass>;
}

impl MassSource for GlrModel {
    fn name(&self) -> &str {
        self.features.name()
    }

    fn masses(&self, image: &[f32], rows: usize, cols: usize, channels: usize) -> Vec<Mass> {
        let mut out = vec![Mass::VACUOUS; rows * cols];
        let dim = self.features.dim();
        // Masses row by row as the features come: the image's features are never held whole.
        let per_row = features::compute_rows(
            self.features,
            image,
            rows,
            cols,
            channels,
            &|pixels: &[usize], values: &[f64]| -> Vec<(usize, Mass)> {
                pixels
                    .iter()
                    .enumerate()
                    .map(|(k, &pix)| (pix, self.mass(&values[k * dim..][..dim]).0))
                    .collect()
            },
        );
        match per_row {
            Ok(rows) => {
                for (pix, m) in rows.into_iter().flatten() {
                    out[pix] = m;
                }
            }
            Err(e) => log::warn!("{} classifier: {e}; all masses vacuous", self.name()),
        }
        out
    }
}
