//! The stages chained over recordings, as library calls (nothing here prints; the CLI only
//! parses arguments, calls one of these and reports):
//! - [`decode`]: a recording's Velodyne packets into rotations (`inspect`, `decode`), or only
//!   the rotations a selection wants ([`decode_selected`]);
//! - [`drive`]: recordings and maps found in folders, one drive opened with the map that
//!   holds it ([`open_drive`]);
//! - [`selection`]: which rotations of a drive are labelled ([`SelectionPlan`]);
//! - [`label`]: one rotation labelled ([`label_scan`]);
//! - [`run`]: a whole labelling run into a dataset ([`run_dataset`]), or one shard of it
//!   ([`shard`]: work units dealt to shards);
//! - [`merge`]: partial datasets of a sharded run joined into one ([`merge_datasets`]);
//! - [`roadmap`]: the evidential road mapper over a drive ([`roadmap::RoadMapping`]).

pub mod decode;
pub mod drive;
pub mod label;
pub mod merge;
pub mod roadmap;
pub mod run;
pub mod selection;
pub mod shard;
pub mod window;

pub use self::decode::{
    decode_opened, decode_recording, decode_selected, resolve_calibration, DecodeSummary,
    PipelineError, SelectedSummary, Skip,
};
pub use self::drive::{
    choose_map, find_recordings, load_maps, open_drive, Drive, DriveError, Found, MapFile,
};
pub use self::label::{
    label_scan, labelled_channels, pose_enu_yaw, scan_speed, LabelSetup, LabelledRotation,
    ScanMotion, LABEL_CHANNELS,
};
pub use self::merge::{merge_datasets, MergeError, MergePlan, MergeReport};
pub use self::run::{
    run_dataset, LabelError, NoProgress, RunError, RunPlan, RunProgress, RunReport, ShardRun,
};
pub use self::selection::{Decision, SelectionOutcome, SelectionPlan};
