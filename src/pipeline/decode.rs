//! Decoding (used by `inspect` and `decode`):
//! 1. recording::open → stream of Velodyne packets with recorder stamps (one message at a time);
//! 2. the first packet fixes the model (unless overridden) and so the built-in calibration;
//! 3. ScanAssembler turns packets into rotations cut at the configured azimuth;
//! 4. each finished rotation goes to the caller (write it, count it), then is dropped.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::recording::{self, Recording, RecordingConfig, RecordingError};
use crate::sensor::velodyne::{
    self, Calibration, Counters, DecodeConfig, Model, ReturnMode, Scan, ScanAssembler, SkipPoints,
    VelodyneError,
};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("{path}")]
    Velodyne { path: String, source: VelodyneError },
    #[error("calibration {path}")]
    CalibrationRead {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("calibration {path}")]
    CalibrationParse {
        path: PathBuf,
        source: VelodyneError,
    },
    #[error(
        "{path}: topic {topic} holds no Velodyne data packet that decodes ({skipped} skipped)"
    )]
    NoPackets {
        path: String,
        topic: String,
        skipped: u64,
    },
    #[error("{0}")]
    Sink(String),
}

/// A skipped record, for the end-of-run report.
#[derive(Debug, Clone, Serialize)]
pub struct Skip {
    /// Bag message or pcap frame index.
    pub msg_index: Option<u64>,
    pub reason: String,
}

/// What decoding a recording found, for summaries.
#[derive(Debug, Clone, Serialize)]
pub struct DecodeSummary {
    pub file: String,
    pub format: String,
    pub topic: String,
    pub model: String,
    pub return_mode: String,
    pub calibration: String,
    pub cut_azimuth_deg: f64,
    pub packets: u64,
    pub corrupt_packets: u64,
    pub duplicate_packets: u64,
    pub out_of_order_packets: u64,
    pub gaps: u64,
    pub dropped_packets: u64,
    pub late_points: u64,
    /// Bag messages or pcap frames that could not be read or unpacked.
    pub bad_messages: u64,
    /// True when the file ended in a way that stopped reading early (truncation).
    pub truncated: bool,
    pub rotations: u64,
    pub complete_rotations: u64,
    pub partial_rotations: u64,
    pub points: u64,
    /// Median RPM over complete rotations (all rotations when none is complete).
    pub rpm: Option<f64>,
    /// Mean packets per complete rotation.
    pub packets_per_rotation: Option<f64>,
    pub first_stamp_ns: Option<i64>,
    pub last_stamp_ns: Option<i64>,
    /// Clock of the last packet: "sensor (synchronised)" or "recorder-aligned".
    pub clock: String,
    /// Offset added to sensor time to put it on the recorder clock, ns (0 when synchronised).
    pub clock_offset_ns: i64,
    /// Times the clock was re-chosen after the first packet (jumps, sync lost or regained).
    pub clock_changes: u64,
    /// The first skipped records with their reasons (at most 20).
    pub skips: Vec<Skip>,
}

impl DecodeSummary {
    /// Records lost: what makes a run end with exit code 3.
    pub fn lost(&self) -> u64 {
        self.corrupt_packets + self.dropped_packets + self.bad_messages + self.truncated as u64
    }
}

const MAX_SKIPS: usize = 20;

/// The calibration for `model`: the configured YAML file, else the built-in table.
pub fn resolve_calibration(
    config: &DecodeConfig,
    model: Model,
) -> Result<(Calibration, String), PipelineError> {
    match &config.calibration {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).map_err(|source| PipelineError::CalibrationRead {
                    path: path.clone(),
                    source,
                })?;
            let calib = Calibration::from_ros_yaml(&text).map_err(|source| {
                PipelineError::CalibrationParse {
                    path: path.clone(),
                    source,
                }
            })?;
            calib
                .check_model(model)
                .map_err(|source| PipelineError::CalibrationParse {
                    path: path.clone(),
                    source,
                })?;
            Ok((calib, path.display().to_string()))
        }
        None => Ok((Calibration::builtin(model), format!("built-in {model}"))),
    }
}

/// Model (the override, else the product id) and return mode of a packet, or why it cannot
/// tell them.
fn packet_model(data: &[u8], override_model: Option<Model>) -> Result<(Model, ReturnMode), String> {
    let info = velodyne::packet_info(data).map_err(|e| e.to_string())?;
    match (override_model, info.model) {
        (Some(m), _) | (None, Ok(m)) => Ok((m, info.return_mode)),
        (None, Err(e)) => Err(e.to_string()),
    }
}

/// Open `path` and decode its Velodyne stream, handing each rotation to `on_scan` as soon as
/// it is complete (memory holds one message and the open rotations only).
pub fn decode_recording(
    path: &Path,
    topic: Option<&str>,
    rec_config: &RecordingConfig,
    config: &DecodeConfig,
    mut on_scan: impl FnMut(Scan) -> Result<(), String>,
) -> Result<DecodeSummary, PipelineError> {
    let rec = recording::open_with(path, rec_config)?;
    decode_opened(&rec, topic, config, &mut on_scan)
}

/// [`decode_recording`] on an opened recording.
pub fn decode_opened(
    rec: &Recording,
    topic: Option<&str>,
    config: &DecodeConfig,
    on_scan: &mut dyn FnMut(Scan) -> Result<(), String>,
) -> Result<DecodeSummary, PipelineError> {
    let file = rec.path().to_string();
    let topic = rec.lidar_topic(topic)?;
    let mut packets = rec.lidar_packets(Some(&topic))?;
    let override_model = config
        .sensor_model()
        .map_err(|source| PipelineError::Velodyne {
            path: file.clone(),
            source,
        })?;

    let mut skips: Vec<Skip> = Vec::new();
    let record_skip = |skips: &mut Vec<Skip>, msg_index: Option<u64>, reason: String| {
        log::warn!(
            "{file}: skipped {}: {reason}",
            msg_index.map_or("record".to_string(), |i| format!("message {i}"))
        );
        if skips.len() < MAX_SKIPS {
            skips.push(Skip { msg_index, reason });
        }
    };

    let mut assembler: Option<ScanAssembler> = None;
    let mut calibration_name = String::new();
    let mut return_mode: Option<ReturnMode> = None;
    let mut model: Option<Model> = None;
    let mut tally = Tally::default();
    let mut unusable_before_model = 0u64;

    for item in packets.by_ref() {
        let packet = match item {
            Ok(p) => p,
            Err(e) => {
                record_skip(&mut skips, None, crate::error::error_chain(&e));
                continue;
            }
        };
        if assembler.is_none() {
            // The first packet that parses decides the model (and so the calibration).
            let (m, mode) = match packet_model(&packet.data, override_model) {
                Ok(v) => v,
                Err(reason) => {
                    unusable_before_model += 1;
                    record_skip(&mut skips, Some(packet.msg_index), reason);
                    continue;
                }
            };
            let (calib, name) = resolve_calibration(config, m)?;
            calibration_name = name;
            model = Some(m);
            return_mode = Some(mode);
            assembler = Some(
                ScanAssembler::new(config, m, override_model.is_some(), &calib).map_err(
                    |source| PipelineError::Velodyne {
                        path: file.clone(),
                        source,
                    },
                )?,
            );
        }
        let Some(asm) = assembler.as_mut() else {
            continue;
        };
        match asm.push(packet.stamp_ns, &packet.data) {
            Ok(scans) => {
                for scan in scans {
                    tally.add(&scan);
                    on_scan(scan).map_err(PipelineError::Sink)?;
                }
            }
            Err(e) => record_skip(
                &mut skips,
                Some(packet.msg_index),
                crate::error::error_chain(&e),
            ),
        }
    }
    let stats = packets.stats();
    let Some(mut asm) = assembler else {
        return Err(PipelineError::NoPackets {
            path: file,
            topic,
            skipped: unusable_before_model + stats.errors,
        });
    };
    for scan in asm.finish() {
        tally.add(&scan);
        on_scan(scan).map_err(PipelineError::Sink)?;
    }
    let c: Counters = asm.counters();
    let clock = asm.clock().unwrap_or_default();
    let model = model.map(Model::as_str).unwrap_or("unknown");
    Ok(DecodeSummary {
        file,
        format: rec.format().to_string(),
        topic,
        model: model.to_string(),
        return_mode: return_mode
            .map(ReturnMode::as_str)
            .unwrap_or("unknown")
            .to_string(),
        calibration: calibration_name,
        cut_azimuth_deg: config.cut_azimuth_deg,
        packets: c.packets,
        corrupt_packets: c.corrupt + unusable_before_model,
        duplicate_packets: c.duplicates,
        out_of_order_packets: c.out_of_order,
        gaps: c.gaps,
        dropped_packets: c.dropped_packets,
        late_points: c.late_points,
        bad_messages: stats.errors,
        truncated: stats.truncated,
        rotations: tally.rotations,
        complete_rotations: tally.complete,
        partial_rotations: tally.rotations - tally.complete,
        points: tally.points,
        rpm: tally.median_rpm(),
        packets_per_rotation: (tally.complete > 0)
            .then(|| tally.complete_packets as f64 / tally.complete as f64),
        first_stamp_ns: tally.first_ns,
        last_stamp_ns: tally.last_ns,
        clock: clock.as_str().to_string(),
        clock_offset_ns: clock.offset_ns(),
        clock_changes: c.clock_changes,
        skips,
    })
}

#[derive(Default)]
struct Tally {
    rotations: u64,
    complete: u64,
    complete_packets: u64,
    points: u64,
    rpm_complete: Vec<f32>,
    rpm_all: Vec<f32>,
    first_ns: Option<i64>,
    last_ns: Option<i64>,
}

impl Tally {
    fn add(&mut self, scan: &Scan) {
        self.rotations += 1;
        self.points += scan.points.len() as u64;
        if let Some(rpm) = scan.rpm {
            self.rpm_all.push(rpm);
            if scan.complete {
                self.rpm_complete.push(rpm);
            }
        }
        if scan.complete {
            self.complete += 1;
            self.complete_packets += scan.packets as u64;
        }
        if !scan.points.is_empty() {
            self.first_ns = Some(
                self.first_ns
                    .map_or(scan.start_ns, |f| f.min(scan.start_ns)),
            );
            self.last_ns = Some(self.last_ns.map_or(scan.end_ns, |l| l.max(scan.end_ns)));
        }
    }

    fn median_rpm(&self) -> Option<f64> {
        let v = if self.rpm_complete.is_empty() {
            &self.rpm_all
        } else {
            &self.rpm_complete
        };
        if v.is_empty() {
            return None;
        }
        let mut v = v.clone();
        v.sort_by(f32::total_cmp);
        Some(v[v.len() / 2] as f64)
    }
}

/// A rotation that starts less than this after the first point an assembler saw may lack the
/// points of lasers that passed the cut in packets before the window (the per-laser azimuth
/// corrections spread a cut over a few degrees: 1.7 ms at 600 rpm for a VLP-32C).
const LEAD_IN_NS: i64 = 10_000_000;

/// Whether `scan` is an artefact of starting an assembler mid-stream; `first_ns` remembers
/// the first point's time.
fn is_lead_in(first_ns: &mut Option<i64>, scan: &Scan) -> bool {
    if scan.points.is_empty() && !scan.points_skipped {
        return first_ns.is_none();
    }
    let t0 = *first_ns.get_or_insert(scan.start_ns);
    scan.start_ns < t0 + LEAD_IN_NS
}

/// What [`decode_selected`] saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SelectedSummary {
    pub model: String,
    pub packets: u64,
    /// Packets fed to a scan assembler (the due ones); their points are decoded unless
    /// their rotation's are skipped.
    pub decoded_packets: u64,
    pub corrupt_packets: u64,
    pub dropped_packets: u64,
    pub bad_messages: u64,
    pub truncated: bool,
    pub rotations: u64,
    /// Rotations among those handed to `on_scan` whose points were left undecoded.
    pub points_skipped: u64,
    /// Velodyne messages in MCAP chunks left compressed (no due packet could be in them).
    pub skipped_messages: u64,
    pub skips: Vec<Skip>,
}

impl SelectedSummary {
    pub fn lost(&self) -> u64 {
        self.corrupt_packets + self.dropped_packets + self.bad_messages + self.truncated as u64
    }
}

/// Decode only the rotations that are due: while `due(packet_stamp_ns)` is false packets are
/// read but not decoded; when it turns true a scan assembler starts, the rotation it starts
/// inside is dropped (it is cut by the window, not by the data), and every following
/// rotation goes to `on_scan` until `due` turns false again. Labelling one scan every 10 m
/// so decodes about one rotation in ten at 30 km/h.
///
/// `never_due(a_ns, b_ns)`, when given, says that no packet stamped within [a, b] can be due
/// given what `on_scan` has taken so far. The chunks of an indexed MCAP file whose packets'
/// stamps span [a, b] (as noted by the inputs pass, [`Recording::messages_kept`]) are then
/// left compressed; a skipped chunk ends the rotation being assembled, as its packets would
/// have (they are not due).
///
/// The rotations `skip` names reach `on_scan` without their points (see [`SkipPoints`]).
pub fn decode_selected(
    rec: &Recording,
    topic: Option<&str>,
    config: &DecodeConfig,
    due: &mut dyn FnMut(i64) -> bool,
    never_due: Option<&dyn Fn(i64, i64) -> bool>,
    skip: &SkipPoints,
    on_scan: &mut dyn FnMut(Scan) -> Result<(), String>,
) -> Result<SelectedSummary, PipelineError> {
    let file = rec.path().to_string();
    let topic = rec.lidar_topic(topic)?;
    let mut packets = match never_due {
        Some(f) => rec.lidar_packets_skipping(Some(&topic), f)?,
        None => rec.lidar_packets(Some(&topic))?,
    };
    let mut skipped_seen = 0u64;
    let override_model = config
        .sensor_model()
        .map_err(|source| PipelineError::Velodyne {
            path: file.clone(),
            source,
        })?;
    let mut out = SelectedSummary::default();
    let mut setup: Option<(Model, Calibration)> = None;
    let mut asm: Option<(ScanAssembler, Option<i64>)> = None;
    // Each assembler starts with the previous one's point capacity, so no scan buffer grows.
    let mut points_hint = 0usize;
    let record_skip = |out: &mut SelectedSummary, msg_index: Option<u64>, reason: String| {
        log::warn!(
            "{file}: skipped {}: {reason}",
            msg_index.map_or("record".to_string(), |i| format!("message {i}"))
        );
        if out.skips.len() < MAX_SKIPS {
            out.skips.push(Skip { msg_index, reason });
        }
    };
    let absorb = |out: &mut SelectedSummary, a: &ScanAssembler, hint: &mut usize| {
        let c = a.counters();
        out.corrupt_packets += c.corrupt;
        out.dropped_packets += c.dropped_packets;
        *hint = a.points_hint();
    };
    // Packets that are not due (or chunks skipped for holding none) end the rotation.
    let drop_assembler = |out: &mut SelectedSummary,
                          asm: &mut Option<(ScanAssembler, Option<i64>)>,
                          hint: &mut usize| {
        if let Some((a, _)) = asm.take() {
            absorb(out, &a, hint);
        }
    };
    while let Some(item) = packets.next() {
        let skipped = packets.stats().skipped;
        if skipped != skipped_seen {
            skipped_seen = skipped;
            drop_assembler(&mut out, &mut asm, &mut points_hint);
        }
        let packet = match item {
            Ok(p) => p,
            Err(e) => {
                record_skip(&mut out, None, crate::error::error_chain(&e));
                continue;
            }
        };
        out.packets += 1;
        if !due(packet.stamp_ns) {
            drop_assembler(&mut out, &mut asm, &mut points_hint);
            continue;
        }
        if setup.is_none() {
            let (m, _) = match packet_model(&packet.data, override_model) {
                Ok(v) => v,
                Err(reason) => {
                    out.corrupt_packets += 1;
                    record_skip(&mut out, Some(packet.msg_index), reason);
                    continue;
                }
            };
            let (calib, _) = resolve_calibration(config, m)?;
            out.model = m.as_str().to_string();
            setup = Some((m, calib));
        }
        let Some((model, calib)) = setup.as_ref() else {
            continue;
        };
        if asm.is_none() {
            let mut a = ScanAssembler::new(config, *model, override_model.is_some(), calib)
                .map_err(|source| PipelineError::Velodyne {
                    path: file.clone(),
                    source,
                })?;
            a.skip_points(skip.clone());
            a.set_points_hint(points_hint);
            asm = Some((a, None));
        }
        let Some((a, lead_in)) = asm.as_mut() else {
            continue;
        };
        out.decoded_packets += 1;
        match a.push(packet.stamp_ns, &packet.data) {
            Ok(scans) => {
                for scan in scans {
                    let lead = is_lead_in(lead_in, &scan);
                    log::debug!(
                        "{file}: rotation from {} ns, {} points, complete {}, lead-in {lead}",
                        scan.start_ns,
                        scan.points.len(),
                        scan.complete,
                    );
                    if lead {
                        continue;
                    }
                    out.rotations += 1;
                    out.points_skipped += u64::from(scan.points_skipped);
                    on_scan(scan).map_err(PipelineError::Sink)?;
                }
            }
            Err(e) => record_skip(
                &mut out,
                Some(packet.msg_index),
                crate::error::error_chain(&e),
            ),
        }
    }
    if packets.stats().skipped != skipped_seen {
        // Chunks skipped at the end: their packets would have ended the rotation unfinished.
        drop_assembler(&mut out, &mut asm, &mut points_hint);
    }
    if let Some((mut a, mut lead_in)) = asm.take() {
        for scan in a.finish() {
            if is_lead_in(&mut lead_in, &scan) {
                continue;
            }
            out.rotations += 1;
            out.points_skipped += u64::from(scan.points_skipped);
            on_scan(scan).map_err(PipelineError::Sink)?;
        }
        absorb(&mut out, &a, &mut points_hint);
    }
    let stats = packets.stats();
    out.bad_messages = stats.errors;
    out.truncated = stats.truncated;
    out.skipped_messages = stats.skipped;
    log::info!(
        "{file}: {} packets read, {} assembled; {} rotations, {} of them without decoding \
         their points; {} Velodyne messages left compressed",
        out.packets,
        out.decoded_packets,
        out.rotations,
        out.points_skipped,
        stats.skipped
    );
    if setup.is_none() && out.packets > 0 && out.decoded_packets == 0 && out.corrupt_packets > 0 {
        return Err(PipelineError::NoPackets {
            path: file,
            topic,
            skipped: out.corrupt_packets + stats.errors,
        });
    }
    Ok(out)
}
