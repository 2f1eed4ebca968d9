//! One pass over a recording's auxiliary topics (found by message type) → checked, time-sorted
//! samples. Every message that is not used is counted with its reason.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::recording::{CdrError, CdrReader, Recording};

use super::candump::CanFrame as RawFrame;
use super::config::{HeadingSource, MotionConfig, VehicleProfile};
use super::dbc::{self, CanSignal, Quantity};
use super::iso3::Iso3;
use super::MotionError;

const FIX_TYPE: &str = "sensor_msgs/NavSatFix";
const IMU_TYPE: &str = "sensor_msgs/Imu";
const ODOM_TYPE: &str = "nav_msgs/Odometry";
const CAN_TYPE: &str = "can_msgs/Frame";
const TWIST_TYPE: &str = "geometry_msgs/TwistStamped";
/// Type of `/tf_static` messages.
pub const TF_TYPE: &str = "tf2_msgs/msg/TFMessage";

/// One GNSS fix of the antenna, as reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Header stamp, ns since the epoch.
    pub stamp_ns: i64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Ellipsoidal altitude, m.
    pub alt_m: f64,
    /// East and north variances (ENU covariance indices 0 and 4), m².
    pub var_e_m2: f64,
    pub var_n_m2: f64,
    /// East–north covariance (index 1), m²; 0 unless the covariance type is 3 (known).
    pub cov_en_m2: f64,
    /// NavSatStatus status (0 fix, 1 SBAS, 2 GBAS/RTK).
    pub status: i8,
    /// Index of the message in the recording.
    pub msg_index: u64,
}

/// Vehicle attitude (ENU, base_link assumed aligned with the heading sensor's frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heading {
    pub stamp_ns: i64,
    /// Roll, pitch, yaw (fixed axes x, y, z; yaw counter-clockwise from east), rad.
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    /// Reported yaw variance (orientation covariance index 8), rad².
    pub var_yaw_rad2: f64,
}

/// Longitudinal speed of base_link.
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Speed {
    pub stamp_ns: i64,
    pub speed_mps: f64,
}

/// Yaw rate of base_link, counter-clockwise positive.
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct YawRate {
    pub stamp_ns: i64,
    pub yaw_rate_rps: f64,
}

/// Where speeds or yaw rates came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RateSource {
    Can,
    Imu,
    Odometry,
    Twist,
    /// NMEA speed over ground (drives recorded as files, without CAN).
    Nmea,
    None,
}

/// Sensor mounting on base_link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extrinsics {
    /// base_link ← lidar.
    pub lidar_in_base: Iso3,
    /// GNSS antenna phase centre in base_link, m.
    pub gnss_in_base_m: [f64; 3],
}

impl Extrinsics {
    pub fn from_profile(v: &VehicleProfile) -> Extrinsics {
        let r = v.lidar_rpy_deg.map(f64::to_radians);
        Extrinsics {
            lidar_in_base: Iso3::from_rpy(r[0], r[1], r[2], v.lidar_xyz_m),
            gnss_in_base_m: v.gnss_xyz_m,
        }
    }
}

/// Everything the trajectory and compensation need from one recording.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// Valid fixes, sorted by stamp.
    pub fixes: Vec<Fix>,
    /// Valid headings, sorted by stamp.
    pub headings: Vec<Heading>,
    /// Speeds, sorted by stamp, from `speed_source`.
    pub speeds: Vec<Speed>,
    /// Yaw rates, sorted by stamp, from `yaw_rate_source`.
    pub yaw_rates: Vec<YawRate>,
    pub speed_source: RateSource,
    pub yaw_rate_source: RateSource,
    pub extrinsics: Extrinsics,
    /// "tf_static", "vehicle profile NAME", or one per sensor when they differ.
    pub extrinsics_source: String,
    /// Topic the fixes / headings came from (None when the recording has none).
    pub fix_topic: Option<String>,
    pub heading_topic: Option<String>,
    /// DBC file the CAN frames were decoded with.
    pub dbc_path: Option<PathBuf>,
    /// Messages not used, by reason ("/gnss/fix: status -1 (no fix)" → count).
    pub skipped: BTreeMap<String, u64>,
}

impl Inputs {
    /// Empties the fix, heading, speed and yaw-rate series (their memory freed), keeping the
    /// sources, extrinsics and skips: for callers done with them once a [`super::Trajectory`]
    /// is built.
    pub fn clear_series(&mut self) {
        self.fixes = Vec::new();
        self.headings = Vec::new();
        self.speeds = Vec::new();
        self.yaw_rates = Vec::new();
    }
}

#[derive(Default)]
struct Collected {
    fixes: BTreeMap<String, Vec<Fix>>,
    fix_frame: BTreeMap<String, String>,
    imu: BTreeMap<String, (Vec<Heading>, Vec<YawRate>)>,
    odom: BTreeMap<String, (Vec<Heading>, Vec<YawRate>)>,
    can: Vec<RawFrame>,
    twist: (Vec<Speed>, Vec<YawRate>),
    /// child → (parent, parent ← child).
    tf: BTreeMap<String, (String, Iso3)>,
    skipped: BTreeMap<String, u64>,
}

impl Collected {
    fn skip(&mut self, reason: String) {
        *self.skipped.entry(reason).or_default() += 1;
    }
}

/// `sensor_msgs/msg/NavSatFix` and `sensor_msgs/NavSatFix` name the same type.
fn norm_type(t: &str) -> String {
    t.replacen("/msg/", "/", 1)
}

/// Read fixes, headings, speeds, yaw rates and extrinsics in one pass over `rec`.
///
/// `dbc`: the DBC file; None → `cfg.dbc`, else `<recording stem>.dbc` beside the recording.
/// `vehicles`: the `[vehicles]` profiles, `cfg.vehicle` picks the one used without `/tf_static`.
pub fn read_inputs(
    rec: &Recording,
    cfg: &MotionConfig,
    vehicles: &BTreeMap<String, VehicleProfile>,
    dbc: Option<&Path>,
) -> Result<Inputs, MotionError> {
    let path = rec.path().to_string();
    let mut c = Collected::default();
    let want_imu = matches!(cfg.heading_source, HeadingSource::Auto | HeadingSource::Imu);
    let want_odom = matches!(
        cfg.heading_source,
        HeadingSource::Auto | HeadingSource::Odometry
    );
    // Velodyne packets are most of a bag's bytes and none of this pass's business.
    let keep = |_: &str, ty: &str| !Recording::is_lidar_type(ty);
    rec.for_each_kept(&keep, &mut |item| {
        let m = match item {
            Ok(m) => m,
            Err(e) => {
                c.skip(format!(
                    "recording: {}",
                    short_reason(&crate::error::error_chain(&e))
                ));
                return;
            }
        };
        let ty = norm_type(&m.msg_type);
        let topic: &str = &m.topic;
        let res = match ty.as_str() {
            FIX_TYPE if cfg.fix_topic.as_deref().is_none_or(|t| t == topic) => {
                decode_fix(&m.data, m.msg_index).map(|(r, frame)| match r {
                    Ok(f) => {
                        // A receiver's stamps only go forward: a repeated or earlier stamp is
                        // a replayed or clock-stepped fix, not a second measurement.
                        let last_ns = c
                            .fixes
                            .get(topic)
                            .and_then(|v| v.last())
                            .map(|l| l.stamp_ns);
                        match last_ns {
                            Some(l) if f.stamp_ns == l => {
                                c.skip(format!("{topic}: duplicate stamp"))
                            }
                            Some(l) if f.stamp_ns < l => {
                                c.skip(format!("{topic}: stamp goes backwards"))
                            }
                            _ => {
                                c.fixes.entry(topic.to_string()).or_default().push(f);
                                c.fix_frame
                                    .entry(topic.to_string())
                                    .or_insert_with(|| frame.to_string());
                            }
                        }
                    }
                    Err(reason) => {
                        c.fixes.entry(topic.to_string()).or_default();
                        c.skip(format!("{topic}: {reason}"));
                    }
                })
            }
            IMU_TYPE if want_imu && cfg.heading_topic.as_deref().is_none_or(|t| t == topic) => {
                decode_imu(&m.data).map(|(h, w)| {
                    let e = c.imu.entry(topic.to_string()).or_default();
                    if let Some(w) = w {
                        e.1.push(w);
                    }
                    match h {
                        Ok(h) => e.0.push(h),
                        Err(reason) => c.skip(format!("{topic}: {reason}")),
                    }
                })
            }
            ODOM_TYPE if want_odom && cfg.heading_topic.as_deref().is_none_or(|t| t == topic) => {
                decode_odometry(&m.data).map(|(h, w)| {
                    let e = c.odom.entry(topic.to_string()).or_default();
                    if let Some(w) = w {
                        e.1.push(w);
                    }
                    match h {
                        Ok(h) => e.0.push(h),
                        Err(reason) => c.skip(format!("{topic}: {reason}")),
                    }
                })
            }
            CAN_TYPE => decode_can(&m.data).map(|r| match r {
                Ok(f) => c.can.push(f),
                Err(reason) => c.skip(format!("{topic}: {reason}")),
            }),
            TWIST_TYPE => decode_twist(&m.data).map(|r| match r {
                Ok((s, w)) => {
                    c.twist.0.push(s);
                    c.twist.1.push(w);
                }
                Err(reason) => c.skip(format!("{topic}: {reason}")),
            }),
            "tf2_msgs/TFMessage" if topic == "/tf_static" => decode_tf(&m.data).map(|tfs| {
                for (parent, child, t) in tfs {
                    c.tf.insert(child, (parent, t));
                }
            }),
            _ => Ok(()),
        };
        if let Err(e) = res {
            c.skip(format!(
                "{topic}: malformed {} ({})",
                m.msg_type,
                short_reason(&crate::error::error_chain(&e))
            ));
        }
    });

    // Fixes: one topic.
    let (fix_topic, mut fixes) = pick(
        &path,
        c.fixes,
        cfg.fix_topic.as_deref(),
        FIX_TYPE,
        "fix_topic",
    )?;
    fixes.sort_by_key(|f| f.stamp_ns);
    let fix_frame = fix_topic.as_ref().and_then(|t| c.fix_frame.get(t).cloned());

    // Heading: Imu, else Odometry (auto), or the configured one.
    let (source, groups, ty) = match cfg.heading_source {
        HeadingSource::Imu => (RateSource::Imu, c.imu, IMU_TYPE),
        HeadingSource::Odometry => (RateSource::Odometry, c.odom, ODOM_TYPE),
        HeadingSource::Auto if !c.imu.is_empty() => (RateSource::Imu, c.imu, IMU_TYPE),
        HeadingSource::Auto => (RateSource::Odometry, c.odom, ODOM_TYPE),
    };
    let (heading_topic, (mut headings, mut heading_rates)) = pick(
        &path,
        groups,
        cfg.heading_topic.as_deref(),
        ty,
        "heading_topic",
    )?;
    headings.sort_by_key(|h| h.stamp_ns);
    heading_rates.sort_by_key(|w| w.stamp_ns);
    if cfg.heading_source != HeadingSource::Auto && headings.is_empty() && !fixes.is_empty() {
        return Err(MotionError::NoHeading {
            path,
            source_name: if ty == IMU_TYPE { "imu" } else { "odometry" },
            msg_type: ty,
        });
    }

    // Speed and yaw rate: CAN with the DBC, else twist.
    let mut speeds = Vec::new();
    let mut yaw_rates = Vec::new();
    let (mut speed_source, mut yaw_rate_source) = (RateSource::None, RateSource::None);
    let mut dbc_path = None;
    if !c.can.is_empty() {
        let explicit = dbc
            .map(Path::to_path_buf)
            .or(cfg.dbc.as_ref().map(PathBuf::from));
        let found = match explicit {
            Some(p) => Some(p), // a configured DBC must exist: parse_dbc reports it
            None => default_dbc(rec.path()),
        };
        match found {
            Some(p) => {
                let (v, w) = decode_can_rates(&c.can, &p, cfg, &mut c.skipped)?;
                speeds = v;
                yaw_rates = w;
                speed_source = RateSource::Can;
                yaw_rate_source = RateSource::Can;
                dbc_path = Some(p);
            }
            None => {
                let stem = rec.path();
                c.skipped.insert(
                    format!("can: no DBC beside {stem} (set [motion] dbc)"),
                    c.can.len() as u64,
                );
            }
        }
    }
    if speeds.is_empty() && cfg.twist_fallback && !c.twist.0.is_empty() {
        speeds = std::mem::take(&mut c.twist.0);
        speed_source = RateSource::Twist;
    }
    if yaw_rates.is_empty() && !heading_rates.is_empty() {
        yaw_rates = heading_rates;
        yaw_rate_source = source;
    }
    if yaw_rates.is_empty() && cfg.twist_fallback && !c.twist.1.is_empty() {
        yaw_rates = std::mem::take(&mut c.twist.1);
        yaw_rate_source = RateSource::Twist;
    }
    if speeds.is_empty() {
        speed_source = RateSource::None;
    }
    if yaw_rates.is_empty() {
        yaw_rate_source = RateSource::None;
    }
    speeds.sort_by_key(|s| s.stamp_ns);
    yaw_rates.sort_by_key(|s| s.stamp_ns);

    // Extrinsics: /tf_static per sensor, else the vehicle profile.
    let gnss_frame = cfg.gnss_frame.clone().or(fix_frame);
    let lidar_tf = chain(&c.tf, &cfg.lidar_frame, &cfg.base_frame);
    let gnss_tf = gnss_frame
        .as_deref()
        .and_then(|f| chain(&c.tf, f, &cfg.base_frame));
    let profile = || {
        vehicles
            .get(&cfg.vehicle)
            .map(Extrinsics::from_profile)
            .ok_or_else(|| MotionError::NoVehicle {
                path: path.clone(),
                name: cfg.vehicle.clone(),
                known: vehicles.keys().cloned().collect::<Vec<_>>().join(", "),
            })
    };
    let prof_name = format!("vehicle profile {}", cfg.vehicle);
    let (extrinsics, extrinsics_source) = match (lidar_tf, gnss_tf) {
        (Some(l), Some(g)) => (
            Extrinsics {
                lidar_in_base: l,
                gnss_in_base_m: g.t,
            },
            "tf_static".to_string(),
        ),
        (Some(l), None) => (
            Extrinsics {
                lidar_in_base: l,
                gnss_in_base_m: profile()?.gnss_in_base_m,
            },
            format!("tf_static (lidar), {prof_name} (gnss)"),
        ),
        (None, Some(g)) => (
            Extrinsics {
                lidar_in_base: profile()?.lidar_in_base,
                gnss_in_base_m: g.t,
            },
            format!("{prof_name} (lidar), tf_static (gnss)"),
        ),
        (None, None) => (profile()?, prof_name),
    };

    Ok(Inputs {
        fixes,
        headings,
        speeds,
        yaw_rates,
        speed_source,
        yaw_rate_source,
        extrinsics,
        extrinsics_source,
        fix_topic,
        heading_topic,
        dbc_path,
        skipped: c.skipped,
    })
}

/// Speeds and yaw rates of `frames` through the DBC at `dbc_path` with the `[motion]` CAN
/// signals; frames too short for a signal are counted in `skipped`.
pub fn decode_can_rates(
    frames: &[RawFrame],
    dbc_path: &Path,
    cfg: &MotionConfig,
    skipped: &mut BTreeMap<String, u64>,
) -> Result<(Vec<Speed>, Vec<YawRate>), MotionError> {
    let db = dbc::parse_dbc(dbc_path)?;
    let sv = dbc::find_signal(
        &db,
        dbc_path,
        &cfg.can_speed_message,
        &cfg.can_speed_signal,
        ("can_speed_message", "can_speed_signal"),
        Quantity::Speed,
        cfg.can_speed_unit.as_deref(),
    )?;
    let sw = dbc::find_signal(
        &db,
        dbc_path,
        &cfg.can_yaw_rate_message,
        &cfg.can_yaw_rate_signal,
        ("can_yaw_rate_message", "can_yaw_rate_signal"),
        Quantity::YawRate,
        cfg.can_yaw_rate_unit.as_deref(),
    )?;
    let (mut speeds, mut rates) = (Vec::new(), Vec::new());
    decode_frames(frames, &sv, &sw, &mut speeds, &mut rates, skipped);
    Ok((speeds, rates))
}

/// Error text up to its first line, for use as a count key.
fn short_reason(s: &str) -> String {
    s.lines().next().unwrap_or("").chars().take(160).collect()
}

/// The single topic of a type (or the configured one).
fn pick<T: Default>(
    path: &str,
    mut groups: BTreeMap<String, T>,
    configured: Option<&str>,
    msg_type: &'static str,
    key: &'static str,
) -> Result<(Option<String>, T), MotionError> {
    if let Some(t) = configured {
        return match groups.remove(t) {
            Some(v) => Ok((Some(t.to_string()), v)),
            None => Err(MotionError::MissingTopic {
                path: path.to_string(),
                key,
                topic: t.to_string(),
                msg_type,
            }),
        };
    }
    match groups.len() {
        0 => Ok((None, T::default())),
        1 => {
            let (k, v) = groups.into_iter().next().unwrap_or_default();
            Ok((Some(k), v))
        }
        n => Err(MotionError::AmbiguousTopic {
            path: path.to_string(),
            msg_type,
            topics: groups.keys().cloned().collect::<Vec<_>>().join(", "),
            count: n,
            key,
        }),
    }
}

/// `<stem>.dbc` beside the recording (or inside a bag folder).
fn default_dbc(rec_path: &str) -> Option<PathBuf> {
    let p = Path::new(rec_path);
    let stem = p.file_stem()?.to_string_lossy().to_string();
    let mut candidates = vec![p.with_file_name(format!("{stem}.dbc"))];
    if p.is_dir() {
        candidates.push(p.join(format!("{stem}.dbc")));
    }
    candidates.into_iter().find(|c| c.is_file())
}

/// base ← frame, walking `/tf_static` parents (at most 16 links).
fn chain(tf: &BTreeMap<String, (String, Iso3)>, frame: &str, base: &str) -> Option<Iso3> {
    let mut acc = Iso3::IDENTITY;
    let mut cur = frame.to_string();
    for _ in 0..16 {
        if cur == base {
            return Some(acc);
        }
        let (parent, t) = tf.get(&cur)?;
        acc = t.compose(&acc);
        cur = parent.clone();
    }
    None
}

fn decode_frames(
    frames: &[RawFrame],
    sv: &CanSignal,
    sw: &CanSignal,
    speeds: &mut Vec<Speed>,
    rates: &mut Vec<YawRate>,
    skipped: &mut BTreeMap<String, u64>,
) {
    for f in frames {
        for (sig, is_speed) in [(sv, true), (sw, false)] {
            if !sig.matches(f.id, f.extended) {
                continue;
            }
            match sig.decode(&f.data, f.dlc) {
                Some(v) if v.is_finite() => {
                    if is_speed {
                        speeds.push(Speed {
                            stamp_ns: f.stamp_ns,
                            speed_mps: v,
                        });
                    } else {
                        rates.push(YawRate {
                            stamp_ns: f.stamp_ns,
                            yaw_rate_rps: v,
                        });
                    }
                }
                _ => {
                    *skipped
                        .entry(format!(
                            "can: {} frame shorter than signal {}",
                            sig.message, sig.signal
                        ))
                        .or_default() += 1
                }
            }
        }
    }
}

type Reason = String;

fn header(r: &mut CdrReader) -> Result<(i64, String), CdrError> {
    let t = r.ros_time_ns()?;
    let frame = r.string()?.to_string();
    Ok((t, frame))
}

fn decode_fix(data: &[u8], msg_index: u64) -> Result<(Result<Fix, Reason>, String), CdrError> {
    let mut r = CdrReader::new(data)?;
    let (stamp_ns, frame) = header(&mut r)?;
    let status = r.i8()?;
    let _service = r.u16()?;
    let lat_deg = r.f64()?;
    let lon_deg = r.f64()?;
    let alt_m = r.f64()?;
    let cov: [f64; 9] = r.f64_array()?;
    let cov_type = r.u8()?;
    let f = Fix {
        stamp_ns,
        lat_deg,
        lon_deg,
        alt_m,
        var_e_m2: cov[0],
        var_n_m2: cov[4],
        // Types 1 and 2 carry no off-diagonal term by definition (REP 145 / NavSatFix.msg).
        cov_en_m2: if cov_type == 3 { cov[1] } else { 0.0 },
        status,
        msg_index,
    };
    let verdict = if status < 0 {
        Err(format!("status {status} (no fix)"))
    } else if !(lat_deg.is_finite() && lon_deg.is_finite() && alt_m.is_finite()) {
        Err("non-finite position".into())
    } else if lat_deg.abs() > 90.0 || lon_deg.abs() > 180.0 {
        Err("position out of range".into())
    } else if cov_type == 0 {
        Err("covariance type 0 (unknown)".into())
    } else if !(cov[0].is_finite() && cov[4].is_finite()) {
        Err("covariance not finite".into())
    } else if cov[0] < 0.0 || cov[4] < 0.0 {
        Err("negative variance".into())
    } else if !(f.cov_en_m2.is_finite() && f.cov_en_m2.powi(2) <= cov[0] * cov[4] * (1.0 + 1e-9)) {
        Err(format!(
            "covariance not positive semi-definite: cov_en {} m² with var_e {} and var_n {} m²",
            f.cov_en_m2, cov[0], cov[4]
        ))
    } else {
        Ok(f)
    };
    Ok((verdict, frame))
}

/// Roll, pitch, yaw (ZYX) of a unit quaternion; Err when it is not unit.
fn rpy_of_quat(q: [f64; 4]) -> Result<[f64; 3], Reason> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !n.is_finite() || (n - 1.0).abs() > 0.01 {
        return Err("orientation is not a unit quaternion".into());
    }
    Ok(Iso3::from_quat(q.map(|v| v / n), [0.0; 3]).rpy())
}

type HeadingItem = (Result<Heading, Reason>, Option<YawRate>);

fn decode_imu(data: &[u8]) -> Result<HeadingItem, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (stamp_ns, _) = header(&mut r)?;
    let q: [f64; 4] = r.f64_array()?;
    let qcov: [f64; 9] = r.f64_array()?;
    let w: [f64; 3] = r.f64_array()?;
    let wcov: [f64; 9] = r.f64_array()?;
    let rate = (wcov[0] != -1.0 && w[2].is_finite()).then_some(YawRate {
        stamp_ns,
        yaw_rate_rps: w[2],
    });
    // REP 145: covariance[0] = −1 means the field is not provided.
    let h = if qcov[0] == -1.0 {
        Err("orientation not provided (covariance[0] = -1)".into())
    } else {
        rpy_of_quat(q).map(|rpy| Heading {
            stamp_ns,
            roll_rad: rpy[0],
            pitch_rad: rpy[1],
            yaw_rad: rpy[2],
            var_yaw_rad2: qcov[8],
        })
    };
    Ok((h, rate))
}

fn decode_odometry(data: &[u8]) -> Result<HeadingItem, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (stamp_ns, _) = header(&mut r)?;
    let _child = r.string()?;
    let _pos: [f64; 3] = r.f64_array()?;
    let q: [f64; 4] = r.f64_array()?;
    let pcov: [f64; 36] = r.f64_array()?;
    let _lin: [f64; 3] = r.f64_array()?;
    let ang: [f64; 3] = r.f64_array()?;
    let rate = ang[2].is_finite().then_some(YawRate {
        stamp_ns,
        yaw_rate_rps: ang[2],
    });
    let h = rpy_of_quat(q).map(|rpy| Heading {
        stamp_ns,
        roll_rad: rpy[0],
        pitch_rad: rpy[1],
        yaw_rad: rpy[2],
        var_yaw_rad2: pcov[35],
    });
    Ok((h, rate))
}

fn decode_can(data: &[u8]) -> Result<Result<RawFrame, Reason>, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (stamp_ns, _) = header(&mut r)?;
    let id = r.u32()?;
    let is_rtr = r.bool()?;
    let extended = r.bool()?;
    let is_error = r.bool()?;
    let dlc = r.u8()?;
    let data = *r.byte_array::<8>()?;
    Ok(if is_error || is_rtr {
        Err("error or remote CAN frame".into())
    } else if dlc > 8 {
        Err(format!("dlc {dlc} > 8"))
    } else {
        Ok(RawFrame {
            stamp_ns,
            id,
            extended,
            dlc,
            data,
        })
    })
}

fn decode_twist(data: &[u8]) -> Result<Result<(Speed, YawRate), Reason>, CdrError> {
    let mut r = CdrReader::new(data)?;
    let (stamp_ns, _) = header(&mut r)?;
    let lin: [f64; 3] = r.f64_array()?;
    let ang: [f64; 3] = r.f64_array()?;
    Ok(if lin[0].is_finite() && ang[2].is_finite() {
        Ok((
            Speed {
                stamp_ns,
                speed_mps: lin[0],
            },
            YawRate {
                stamp_ns,
                yaw_rate_rps: ang[2],
            },
        ))
    } else {
        Err("non-finite twist".into())
    })
}

type TfItem = (String, String, Iso3);

fn decode_tf(data: &[u8]) -> Result<Vec<TfItem>, CdrError> {
    let mut r = CdrReader::new(data)?;
    // Each transform is at least header (8 + 4) + child (4) + 7 f64.
    let n = r.sequence_len(76)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let (_, parent) = header(&mut r)?;
        let child = r.string()?.to_string();
        let t: [f64; 3] = r.f64_array()?;
        let q: [f64; 4] = r.f64_array()?;
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm.is_finite() && norm > 0.5 && t.iter().all(|v| v.is_finite()) {
            out.push((
                parent.trim_start_matches('/').to_string(),
                child.trim_start_matches('/').to_string(),
                Iso3::from_quat(q.map(|v| v / norm), t),
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod fix_tests {
    use super::*;

    /// A NavSatFix with var_e 0.0625, var_n 0.04 and the given E–N term and covariance type.
    fn fix_bytes(cov_en: f64, cov_type: u8) -> Vec<u8> {
        let mut b =
            crate::sim::msgs::nav_sat_fix(5, "gnss", 0, [48.0, 2.0, 100.0], [0.0625, 0.04, 1.0]);
        let at = b
            .windows(8)
            .position(|w| w == 0.0625f64.to_le_bytes())
            .expect("var_e in the message");
        b[at + 8..at + 16].copy_from_slice(&cov_en.to_le_bytes());
        b[at + 24..at + 32].copy_from_slice(&cov_en.to_le_bytes());
        *b.last_mut().expect("type byte") = cov_type;
        b
    }

    #[test]
    fn each_bad_fix_has_its_own_reason() {
        let fix = |status: i8, var: [f64; 3]| {
            crate::sim::msgs::nav_sat_fix(5, "gnss", status, [48.0, 2.0, 100.0], var)
        };
        let reason = |b: Vec<u8>| decode_fix(&b, 0).expect("cdr").0.expect_err("refused");
        assert_eq!(
            reason(fix(0, [f64::NAN, 0.04, 1.0])),
            "covariance not finite"
        );
        assert_eq!(reason(fix(0, [0.04, -0.01, 1.0])), "negative variance");
        assert_eq!(reason(fix(-1, [0.04, 0.04, 1.0])), "status -1 (no fix)");
        assert_eq!(reason(fix_bytes(0.0, 0)), "covariance type 0 (unknown)");
        assert!(decode_fix(&fix(0, [0.04, 0.04, 1.0]), 0)
            .expect("cdr")
            .0
            .is_ok());
    }

    #[test]
    fn east_north_covariance_is_read_only_when_known() {
        let (f, _) = decode_fix(&fix_bytes(0.03, 3), 0).expect("cdr");
        assert_eq!(f.expect("valid fix").cov_en_m2, 0.03);
        // Type 2 (diagonal known): an off-diagonal value is not part of the contract.
        let (f, _) = decode_fix(&fix_bytes(0.03, 2), 0).expect("cdr");
        assert_eq!(f.expect("valid fix").cov_en_m2, 0.0);
        // |cov_en| > σe·σn = 0.05 is no covariance: the fix is refused with the numbers.
        let (f, _) = decode_fix(&fix_bytes(0.06, 3), 0).expect("cdr");
        let e = f.expect_err("not PSD");
        assert!(
            e.contains("0.06") && e.contains("positive semi-definite"),
            "{e}"
        );
    }
}
