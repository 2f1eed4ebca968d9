//! Motion: the recording's auxiliary streams (GNSS fixes, heading, CAN / twist speed and yaw
//! rate, `/tf_static` extrinsics) → a base_link trajectory in the map's metric CRS → per-scan
//! poses and motion compensation of the points.
//!
//! Flow: [`read_inputs`] (one pass over the recording) → [`Trajectory::new`] (projection,
//! lever arm) → [`Trajectory::pose_at`] / [`Trajectory::speed_at`] per scan → [`compensate`]
//! and [`lidar_pose_in_map`].

pub mod candump;
mod compensate;
mod config;
mod dbc;
mod file_inputs;
mod inputs;
mod iso3;
pub mod nmea;
mod trajectory;

pub use candump::{parse_candump, CanFrame, CandumpLog};
pub use compensate::{compensate, compensate_scan, lidar_pose_in_map};
pub use config::{
    default_vehicles, Compensation, HeadingSource, MotionConfig, VehicleProfile, Vehicles,
};
pub use dbc::CanSignal;
pub use file_inputs::read_file_inputs;
pub use inputs::{
    decode_can_rates, read_inputs, Extrinsics, Fix, Heading, Inputs, RateSource, Speed, YawRate,
    TF_TYPE,
};
pub use iso3::Iso3;
pub use nmea::{parse_iso_date, NmeaError};
pub use trajectory::{Trajectory, VehiclePose};

/// Why motion inputs could not be read or used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MotionError {
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    #[error(transparent)]
    Nmea(#[from] NmeaError),
    #[error("cannot read {path}")]
    ReadFile {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot read DBC {path}")]
    DbcRead {
        path: String,
        source: std::io::Error,
    },
    #[error("DBC {path}: parse error: {message}")]
    DbcParse { path: String, message: String },
    #[error("DBC {path}: no message {message:?} (configured [motion] {key}); it has: {available}")]
    DbcNoMessage {
        path: String,
        message: String,
        key: &'static str,
        available: String,
    },
    #[error(
        "DBC {path}: message {message} has no signal {signal:?} (configured [motion] {key}); \
         it has: {available}"
    )]
    DbcNoSignal {
        path: String,
        message: String,
        signal: String,
        key: &'static str,
        available: String,
    },
    #[error("DBC {path}: signal {message}.{signal}: {problem}")]
    DbcSignal {
        path: String,
        message: String,
        signal: String,
        problem: String,
    },
    #[error("{path}: {count} topics of type {msg_type} ({topics}); set [motion] {key}")]
    AmbiguousTopic {
        path: String,
        msg_type: &'static str,
        topics: String,
        count: usize,
        key: &'static str,
    },
    #[error("{path}: configured [motion] {key} = {topic:?} is not in the recording (or has type other than {msg_type})")]
    MissingTopic {
        path: String,
        key: &'static str,
        topic: String,
        msg_type: &'static str,
    },
    #[error("{path}: no vehicle profile {name:?} ([motion] vehicle); known: {known}")]
    NoVehicle {
        path: String,
        name: String,
        known: String,
    },
    #[error(
        "{path}: no heading: heading_source = {source_name} but no {msg_type} message was usable"
    )]
    NoHeading {
        path: String,
        source_name: &'static str,
        msg_type: &'static str,
    },
    #[error("projecting fix {index} (lat {lat_deg}, lon {lon_deg}): {message}")]
    Projection {
        index: usize,
        lat_deg: f64,
        lon_deg: f64,
        message: String,
    },
}
