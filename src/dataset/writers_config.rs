//! `[writers]` section: knobs of the dataset writers (Parquet, preview PNG).

use serde::{Deserialize, Serialize};

use super::parquet::ParquetOptions;
use super::preview::PreviewOptions;

/// `[writers]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WritersConfig {
    /// Scans per Parquet row group (bounds the writer's memory: about 2.8 MB per 32 × 1800 ×
    /// 12 scan). Default 8.
    pub row_group_scans: usize,
    /// zstd compression level of dataset.parquet, 1 (fast) to 22 (small). Default 1 (level 3 saves
    /// 1.5 % of the file for 20 % more time).
    pub zstd_level: i32,
    /// Pixel rows per range-image row in PNG previews (vertical stretch). Default 2.
    pub preview_row_scale: u32,
    /// Range shown white in the preview's range panel, metres. Default 80.
    pub preview_max_range_m: f32,
    /// "single": one `dataset.parquet`; "partitioned": `dataset/part-NNNNN.parquet`, one file
    /// per recording, a folder that `pyarrow.dataset`, `polars.scan_parquet` and Spark read
    /// as one table. Default "single".
    pub parquet_layout: ParquetLayout,
}

/// How the dataset's Parquet rows are laid out in files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ParquetLayout {
    #[default]
    Single,
    Partitioned,
}

impl Default for WritersConfig {
    fn default() -> Self {
        WritersConfig {
            row_group_scans: 8,
            zstd_level: 1,
            preview_row_scale: 2,
            preview_max_range_m: 80.0,
            parquet_layout: ParquetLayout::Single,
        }
    }
}

impl WritersConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=4096).contains(&self.row_group_scans) {
            return Err(format!(
                "row_group_scans = {}, expected 1 to 4096",
                self.row_group_scans
            ));
        }
        if !(1..=22).contains(&self.zstd_level) {
            return Err(format!(
                "zstd_level = {}, expected 1 to 22",
                self.zstd_level
            ));
        }
        if !(1..=16).contains(&self.preview_row_scale) {
            return Err(format!(
                "preview_row_scale = {}, expected 1 to 16",
                self.preview_row_scale
            ));
        }
        if !(self.preview_max_range_m.is_finite() && self.preview_max_range_m > 0.0) {
            return Err(format!(
                "preview_max_range_m = {}, expected a positive number of metres",
                self.preview_max_range_m
            ));
        }
        Ok(())
    }

    pub fn parquet(&self) -> ParquetOptions {
        ParquetOptions {
            row_group_scans: self.row_group_scans,
            zstd_level: self.zstd_level,
            ..Default::default()
        }
    }

    pub fn preview(&self) -> PreviewOptions {
        PreviewOptions {
            row_scale: self.preview_row_scale,
            max_range_m: self.preview_max_range_m,
        }
    }
}
