//! One configuration tree with documented defaults. `labeler.toml` at the repository root
//! lists every key with its default; a file given with `--config` may override any subset.
//! Each stage owns its section's type; this file only assembles and checks them once.

use std::path::Path;

use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("cannot read config {path}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("config {path}: {message}")]
    Parse { path: String, message: String },
    #[error("config {path}: [{section}] {message}")]
    Invalid {
        path: String,
        section: &'static str,
        message: String,
    },
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Recording input (pcap ports).
    pub recording: crate::recording::RecordingConfig,
    /// Velodyne decoding and scan assembly.
    pub decode: crate::sensor::velodyne::DecodeConfig,
    /// HD map reading, classes and projection.
    pub map: crate::map::MapConfig,
    /// Ground-truth grids.
    pub grid: crate::grid::GridConfig,
    /// Soft labels.
    pub label: crate::label::LabelConfig,
    /// Which rotations are labelled.
    pub select: crate::label::select::SelectConfig,
    /// Train/validation split.
    pub split: crate::dataset::split::SplitConfig,
    /// Sharded runs (`run --shard`).
    pub shard: crate::pipeline::window::ShardConfig,
    /// Dataset outputs.
    pub dataset: crate::dataset::DatasetConfig,
    /// Ground detection (Chu et al. 2017).
    pub ground: crate::ground::GroundConfig,
    /// Simulator.
    pub sim: crate::sim::SimConfig,
    /// Trajectory, extrinsics and motion compensation.
    pub motion: crate::motion::MotionConfig,
    /// Vehicle sensor mountings, used when a recording has no `/tf_static`.
    pub vehicles: crate::motion::Vehicles,
    /// Dataset writers (Parquet, previews).
    pub writers: crate::dataset::writers_config::WritersConfig,
    /// GLR point classifiers (`labeler classify`).
    pub classify: crate::evidential::glr::ClassifyConfig,
    /// Network training (`labeler train`).
    pub train: crate::nn::train::TrainConfig,
    /// Evidential road-grid mapper and its CAN odometry.
    pub mapper: crate::evidential::mapper::MapperConfig,
}

impl Config {
    /// Load `path`, or `./labeler.toml` when `path` is None and that file exists, else defaults.
    pub fn load(path: Option<&Path>) -> Result<Config, ConfigError> {
        let default_path = Path::new("labeler.toml");
        let path = match path {
            Some(p) => p,
            None if default_path.exists() => default_path,
            None => return Ok(Config::default()),
        };
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::from_toml(&text, &shown)
    }

    /// Parse and check a TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Range and unit checks, once, at load time.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let invalid = |section: &'static str| {
            move |message: String| ConfigError::Invalid {
                path: origin.to_string(),
                section,
                message,
            }
        };
        self.recording.validate().map_err(invalid("recording"))?;
        self.decode.validate().map_err(invalid("decode"))?;
        self.map.validate().map_err(invalid("map"))?;
        self.grid.validate().map_err(invalid("grid"))?;
        self.label.validate().map_err(invalid("label"))?;
        self.select.validate().map_err(invalid("select"))?;
        self.split.validate().map_err(invalid("split"))?;
        self.shard.validate().map_err(invalid("shard"))?;
        self.dataset.validate().map_err(invalid("dataset"))?;
        self.ground.validate().map_err(invalid("ground"))?;
        self.sim.validate().map_err(invalid("sim"))?;
        self.motion.validate().map_err(invalid("motion"))?;
        self.vehicles.validate().map_err(invalid("vehicles"))?;
        if !self.vehicles.contains_key(&self.motion.vehicle) {
            return Err(invalid("motion")(format!(
                "vehicle = {:?} has no [vehicles.{}] table (known: {})",
                self.motion.vehicle,
                self.motion.vehicle,
                self.vehicles.keys().cloned().collect::<Vec<_>>().join(", ")
            )));
        }
        self.writers.validate().map_err(invalid("writers"))?;
        self.classify.validate().map_err(invalid("classify"))?;
        self.mapper.validate().map_err(invalid("mapper"))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_through_toml() {
        let text = toml::to_string(&Config::default()).unwrap();
        let back = Config::from_toml(&text, "test").unwrap();
        assert_eq!(toml::to_string(&back).unwrap(), text);
    }

    #[test]
    fn repository_labeler_toml_holds_the_defaults() {
        let text = include_str!("../labeler.toml");
        let c = Config::from_toml(text, "labeler.toml").unwrap();
        assert_eq!(
            toml::to_string(&c).unwrap(),
            toml::to_string(&Config::default()).unwrap()
        );
    }

    #[test]
    fn unknown_key_is_rejected() {
        let err = Config::from_toml("[decode]\nno_such_key = 1\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("no_such_key"), "{err}");
    }
}
