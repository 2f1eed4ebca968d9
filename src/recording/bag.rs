//! A rosbag2 folder: `metadata.yaml` naming one or more split storage files (.db3 or .mcap).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::RecordingError;

#[derive(Debug, Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: BagInfo,
}

#[derive(Debug, Deserialize)]
struct BagInfo {
    #[serde(default)]
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    /// "", "FILE" or "MESSAGE" (rosbag2 compression).
    #[serde(default)]
    compression_mode: String,
}

/// Storage files of a bag folder in recording order, checked to exist.
pub(crate) fn storage_files(folder: &Path) -> Result<Vec<PathBuf>, RecordingError> {
    let meta_path = folder.join("metadata.yaml");
    let shown = meta_path.display().to_string();
    let text = std::fs::read_to_string(&meta_path).map_err(|source| RecordingError::Io {
        path: shown.clone(),
        source,
    })?;
    let meta: MetadataFile =
        serde_saphyr::from_str(&text).map_err(|e| RecordingError::Metadata {
            path: shown.clone(),
            message: format!("expected a rosbag2_bagfile_information mapping: {e}"),
        })?;
    let info = meta.rosbag2_bagfile_information;
    if !matches!(info.storage_identifier.as_str(), "sqlite3" | "mcap" | "") {
        return Err(RecordingError::Metadata {
            path: shown,
            message: format!(
                "storage_identifier {:?} is not supported (expected sqlite3 or mcap)",
                info.storage_identifier
            ),
        });
    }
    if info.compression_mode.eq_ignore_ascii_case("message") {
        return Err(RecordingError::Metadata {
            path: shown,
            message: "compression_mode MESSAGE (each message zstd-compressed) is not supported; \
                      decompress the bag first (ros2 bag convert)"
                .into(),
        });
    }
    if info.relative_file_paths.is_empty() {
        return Err(RecordingError::Metadata {
            path: shown,
            message: "relative_file_paths is empty: the bag names no storage file".into(),
        });
    }
    info.relative_file_paths
        .iter()
        .map(|rel| {
            // Older rosbag2 wrote paths that include the bag folder's own name.
            let direct = folder.join(rel);
            let by_name = Path::new(rel).file_name().map(|n| folder.join(n));
            if direct.is_file() {
                Ok(direct)
            } else if let Some(p) = by_name.filter(|p| p.is_file()) {
                Ok(p)
            } else {
                Err(RecordingError::Metadata {
                    path: shown.clone(),
                    message: format!("storage file {rel:?} is not in {}", folder.display()),
                })
            }
        })
        .collect()
}
