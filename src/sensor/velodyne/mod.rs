//! Velodyne decoding (sans I/O: bytes in, values out).
//!
//! Layers, bottom up:
//! - [`raw`]: the 1206-byte data packet exactly as it is on the wire, with layout checks.
//! - [`Calibration`]: per-laser geometry, built in or read from ROS `velodyne_pointcloud` YAML.
//! - [`ScanAssembler`]: packets → points (per-point time, azimuth interpolation, calibration)
//!   → rotations ([`Scan`]) split at a cut azimuth, with counters for what was skipped.
//! - [`RangeImage`]: one scan as rows (lasers by elevation) × columns (azimuth) × channels.

mod calib;
mod decode;
mod point;
mod range_image;
pub mod raw;
mod scan;
#[doc(hidden)]
pub mod testing;

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

pub use calib::{Calibration, LaserCalibration, VLP32C_LASERS_DEG};
pub use point::{Point, RETURN_LAST, RETURN_STRONGEST};
pub use range_image::{RangeImage, CHANNELS, NO_POINT};
pub use raw::{packet_info, PacketInfo, RawError, RawPacket};
pub use scan::{ClockSource, Counters, Scan, ScanAssembler, SkipPoints, SKIP_SPAN_MARGIN_NS};

/// Errors of the Velodyne stage above the raw layout. The caller adds file and message index.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VelodyneError {
    #[error(transparent)]
    Raw(#[from] RawError),
    #[error("calibration YAML: {0}")]
    CalibrationYaml(String),
    #[error("calibration: {0}")]
    Calibration(String),
    #[error("unknown sensor {found:?}, expected one of VLP-32C, VLP-16, HDL-32E")]
    UnknownSensor { found: String },
    #[error(
        "packet product id 0x{found:02X} ({found_model}) does not match the stream's model {expected}; \
         set the sensor override if the firmware reports a wrong id"
    )]
    ModelMismatch {
        expected: Model,
        found: u8,
        found_model: &'static str,
    },
    #[error("calibration has {found} lasers, model {model} has {expected}")]
    LaserCount {
        model: Model,
        expected: usize,
        found: usize,
    },
}

/// Sensor model; decides packet timing, distance unit and laser count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Model {
    Vlp32c,
    Vlp16,
    Hdl32e,
}

impl Model {
    /// Model from the packet's product id byte (offset 1205).
    pub fn from_product_id(id: u8) -> Result<Model, RawError> {
        match id {
            0x21 => Ok(Model::Hdl32e),
            0x22 => Ok(Model::Vlp16),
            0x28 => Ok(Model::Vlp32c),
            found => Err(RawError::UnknownProduct { found }),
        }
    }

    /// The product id this model reports.
    pub fn product_id(self) -> u8 {
        match self {
            Model::Hdl32e => 0x21,
            Model::Vlp16 => 0x22,
            Model::Vlp32c => 0x28,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Model::Vlp32c => "VLP-32C",
            Model::Vlp16 => "VLP-16",
            Model::Hdl32e => "HDL-32E",
        }
    }

    /// Number of lasers (= range image rows).
    pub fn lasers(self) -> usize {
        match self {
            Model::Vlp16 => 16,
            Model::Vlp32c | Model::Hdl32e => 32,
        }
    }

    /// Duration of one data block's firings in µs: the time the block azimuth step spans.
    /// VLP-16: two 55.296 µs firing sequences per block; VLP-32C: one 55.296 µs sequence;
    /// HDL-32E: one 46.08 µs sequence (manuals, "firing timing").
    pub(crate) fn block_duration_us(self) -> f64 {
        match self {
            Model::Vlp16 => 110.592,
            Model::Vlp32c => 55.296,
            Model::Hdl32e => 46.08,
        }
    }

    /// Firing time of channel `ch` (0..32) relative to the start of its block, µs.
    pub(crate) fn channel_offset_us(self, ch: usize) -> f64 {
        match self {
            // 16 lasers one after the other every 2.304 µs, twice per block.
            Model::Vlp16 => 55.296 * (ch / 16) as f64 + 2.304 * (ch % 16) as f64,
            // Lasers fire in pairs every 2.304 µs.
            Model::Vlp32c => 2.304 * (ch / 2) as f64,
            // One laser every 1.152 µs.
            Model::Hdl32e => 1.152 * ch as f64,
        }
    }

    /// Laser id of channel `ch` in a block.
    pub(crate) fn laser_of_channel(self, ch: usize) -> usize {
        match self {
            Model::Vlp16 => ch % 16,
            Model::Vlp32c | Model::Hdl32e => ch,
        }
    }
}

impl fmt::Display for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Model {
    type Err = VelodyneError;
    fn from_str(s: &str) -> Result<Model, VelodyneError> {
        match s.to_ascii_lowercase().as_str() {
            "vlp-32c" | "vlp32c" => Ok(Model::Vlp32c),
            "vlp-16" | "vlp16" => Ok(Model::Vlp16),
            "hdl-32e" | "hdl32e" => Ok(Model::Hdl32e),
            _ => Err(VelodyneError::UnknownSensor {
                found: s.to_string(),
            }),
        }
    }
}

/// Return mode reported by the packet (byte 1204).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReturnMode {
    Strongest,
    Last,
    Dual,
}

impl ReturnMode {
    pub fn from_byte(b: u8) -> Result<ReturnMode, RawError> {
        match b {
            0x37 => Ok(ReturnMode::Strongest),
            0x38 => Ok(ReturnMode::Last),
            0x39 => Ok(ReturnMode::Dual),
            found => Err(RawError::ReturnMode { found }),
        }
    }

    pub fn byte(self) -> u8 {
        match self {
            ReturnMode::Strongest => 0x37,
            ReturnMode::Last => 0x38,
            ReturnMode::Dual => 0x39,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            ReturnMode::Strongest => "strongest",
            ReturnMode::Last => "last",
            ReturnMode::Dual => "dual",
        }
    }
}

impl fmt::Display for ReturnMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Which returns of a dual-return stream are kept. Single-return streams carry one return per
/// firing, which is kept whatever this says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReturnFilter {
    /// Both returns, each flagged; a return that is both strongest and last is one point.
    #[default]
    All,
    /// Only points flagged strongest.
    Strongest,
    /// Only points flagged last.
    Last,
}

/// `[decode]` section: Velodyne decoding and scan assembly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecodeConfig {
    /// Azimuth where one rotation ends and the next begins, degrees in [0, 360), Velodyne
    /// convention (0 = +x forward, growing clockwise seen from above). Default 0.
    pub cut_azimuth_deg: f64,
    /// Points at or below this range are dropped, metres. Default 0.3.
    pub min_range_m: f64,
    /// Points at or beyond this range are dropped, metres. Default 300.
    pub max_range_m: f64,
    /// Range image columns per rotation (360° / columns each). Default 1800 (0.2°).
    pub columns: usize,
    /// Dual-return streams: "all" (both, flagged), "strongest" or "last". Default "all".
    pub returns: ReturnFilter,
    /// Sensor model override ("VLP-32C", "VLP-16", "HDL-32E"), for firmware that reports a
    /// wrong product id. Default: none (model from the product id byte).
    pub sensor: Option<String>,
    /// ROS `velodyne_pointcloud` calibration YAML. Default: none (built-in table of the model).
    pub calibration: Option<PathBuf>,
    /// Largest accepted difference between a packet's sensor time (recorder hour + the
    /// packet's µs past the hour) and its recorder stamp, seconds. Beyond it the sensor clock
    /// is taken as unsynchronised and only used for relative timing, shifted onto the
    /// recorder clock by one offset. Default 1.0 (recorder latency is milliseconds).
    pub clock_tolerance_s: f64,
}

impl Default for DecodeConfig {
    fn default() -> Self {
        DecodeConfig {
            cut_azimuth_deg: 0.0,
            min_range_m: 0.3,
            max_range_m: 300.0,
            columns: 1800,
            returns: ReturnFilter::All,
            sensor: None,
            calibration: None,
            clock_tolerance_s: 1.0,
        }
    }
}

impl DecodeConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.cut_azimuth_deg.is_finite() && (0.0..360.0).contains(&self.cut_azimuth_deg)) {
            return Err(format!(
                "cut_azimuth_deg = {}, expected a value in [0, 360)",
                self.cut_azimuth_deg
            ));
        }
        if !(self.min_range_m.is_finite() && self.min_range_m >= 0.0) {
            return Err(format!("min_range_m = {}, expected >= 0", self.min_range_m));
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > self.min_range_m) {
            return Err(format!(
                "max_range_m = {}, expected a finite value > min_range_m = {}",
                self.max_range_m, self.min_range_m
            ));
        }
        // Below an hour/2: the sensor's µs-past-the-hour only fixes the time modulo one hour.
        if !(self.clock_tolerance_s.is_finite()
            && self.clock_tolerance_s > 0.0
            && self.clock_tolerance_s < 1800.0)
        {
            return Err(format!(
                "clock_tolerance_s = {}, expected a value in (0, 1800)",
                self.clock_tolerance_s
            ));
        }
        if !(1..=36000).contains(&self.columns) {
            return Err(format!("columns = {}, expected 1..=36000", self.columns));
        }
        self.sensor_model().map_err(|e| e.to_string())?;
        Ok(())
    }

    /// The parsed sensor override.
    pub fn sensor_model(&self) -> Result<Option<Model>, VelodyneError> {
        self.sensor.as_deref().map(Model::from_str).transpose()
    }
}

/// The model a stream is decoded as: the override when given, else the packet's product id.
pub fn resolve_model(override_model: Option<Model>, product_id: u8) -> Result<Model, RawError> {
    match override_model {
        Some(m) => Ok(m),
        None => Model::from_product_id(product_id),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_names_and_ids() {
        for m in [Model::Vlp32c, Model::Vlp16, Model::Hdl32e] {
            assert_eq!(Model::from_product_id(m.product_id()), Ok(m));
            assert_eq!(m.as_str().parse::<Model>().unwrap(), m);
            assert_eq!(m.as_str().to_lowercase().parse::<Model>().unwrap(), m);
        }
        assert_eq!("vlp32c".parse::<Model>().unwrap(), Model::Vlp32c);
        assert_eq!(
            Model::from_product_id(0x24),
            Err(RawError::UnknownProduct { found: 0x24 })
        );
        let e = "VLP-64".parse::<Model>().unwrap_err().to_string();
        assert!(e.contains("VLP-64"), "{e}");
    }

    #[test]
    fn return_mode_bytes() {
        for m in [ReturnMode::Strongest, ReturnMode::Last, ReturnMode::Dual] {
            assert_eq!(ReturnMode::from_byte(m.byte()), Ok(m));
        }
        assert_eq!(ReturnMode::Dual.as_str(), "dual");
        assert!(ReturnMode::from_byte(0x3A).is_err());
    }

    #[test]
    fn config_defaults_valid_and_bad_values_named() {
        DecodeConfig::default().validate().unwrap();
        let bad = [
            (
                DecodeConfig {
                    cut_azimuth_deg: 360.0,
                    ..Default::default()
                },
                "cut_azimuth_deg = 360",
            ),
            (
                DecodeConfig {
                    min_range_m: -1.0,
                    ..Default::default()
                },
                "min_range_m = -1",
            ),
            (
                DecodeConfig {
                    max_range_m: 0.1,
                    ..Default::default()
                },
                "max_range_m = 0.1",
            ),
            (
                DecodeConfig {
                    clock_tolerance_s: 0.0,
                    ..Default::default()
                },
                "clock_tolerance_s = 0",
            ),
            (
                DecodeConfig {
                    columns: 0,
                    ..Default::default()
                },
                "columns = 0",
            ),
            (
                DecodeConfig {
                    sensor: Some("VLP-64".into()),
                    ..Default::default()
                },
                "VLP-64",
            ),
        ];
        for (c, want) in bad {
            let e = c.validate().unwrap_err();
            assert!(e.contains(want), "{e} should mention {want}");
        }
        let c: DecodeConfig =
            toml::from_str("returns = \"strongest\"\nsensor = \"vlp16\"").unwrap();
        assert_eq!(c.returns, ReturnFilter::Strongest);
        assert_eq!(c.sensor_model().unwrap(), Some(Model::Vlp16));
    }
}
