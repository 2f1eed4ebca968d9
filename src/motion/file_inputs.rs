//! [`Inputs`] of a drive recorded without ROS ([`FileDrive`]): fixes, σ and headings from the
//! NMEA log (or the pcap's position packets), speed and yaw rate from the candump log through
//! the DBC, extrinsics from the `[motion] vehicle` profile. Every stamp is moved onto the
//! LiDAR clock by the drive's offsets.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::recording::file_drive::{FileDrive, NmeaSource};
use crate::recording::Recording;

use super::candump::parse_candump;
use super::config::{MotionConfig, VehicleProfile};
use super::inputs::{decode_can_rates, Extrinsics, Fix, Heading, Inputs, RateSource, Speed};
use super::nmea::{days_from_civil, parse_nmea, NmeaLog};
use super::MotionError;

/// Course over ground is the heading only while the vehicle moves forward at some speed;
/// below this the receiver's course is noise.
const MIN_COURSE_SPEED_MPS: f64 = 1.0;

fn read_text(path: &Path) -> Result<String, MotionError> {
    let bytes = std::fs::read(path).map_err(|source| MotionError::ReadFile {
        path: path.display().to_string(),
        source,
    })?;
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

fn name_of(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().to_string(),
    )
}

/// NMEA of the drive: the log's text, or the position packets' sentences one per line.
fn nmea_text(
    fd: &FileDrive,
    rec: &Recording,
    skipped: &mut BTreeMap<String, u64>,
) -> Result<(String, String), MotionError> {
    match &fd.nmea {
        NmeaSource::Log(p) => Ok((read_text(p)?, name_of(p))),
        NmeaSource::PositionPackets => {
            let mut text = String::new();
            for p in rec.position_packets()? {
                match p {
                    Ok(p) => {
                        text.push_str(&p.nmea);
                        text.push('\n');
                    }
                    Err(e) if e.is_fatal() => return Err(e.into()),
                    Err(_) => {
                        *skipped
                            .entry("pcap: bad position packet".into())
                            .or_default() += 1
                    }
                }
            }
            Ok((text, format!("{} position packets", name_of(&fd.pcap))))
        }
    }
}

fn add_skips(
    skipped: &mut BTreeMap<String, u64>,
    file: &str,
    from: &BTreeMap<String, (u64, usize)>,
) {
    for (reason, (n, line)) in from {
        *skipped
            .entry(format!("{file}: {reason} (first at line {line})"))
            .or_default() += n;
    }
}

/// Fixes with σ from the log, on the LiDAR clock.
fn fixes_of(
    log: &NmeaLog,
    fd: &FileDrive,
    file: &str,
    skipped: &mut BTreeMap<String, u64>,
) -> Vec<Fix> {
    let mut fixes: Vec<Fix> = Vec::with_capacity(log.fixes.len());
    let mut last_alt_m = 0.0;
    for f in &log.fixes {
        let (sn, se) = match (f.sigma_lat_m, f.sigma_lon_m, fd.gnss_sigma_m) {
            (Some(a), Some(b), _) => (a, b),
            (_, _, Some(s)) => (s, s),
            _ => {
                *skipped
                    .entry(format!(
                        "{file}: fix without GST σ (set gnss_sigma_m in drive.toml)"
                    ))
                    .or_default() += 1;
                continue;
            }
        };
        // RMC has no height; the last GGA's stands in (height only shifts the LiDAR vertically).
        let alt_m = if f.alt_m.is_finite() {
            last_alt_m = f.alt_m;
            f.alt_m
        } else {
            last_alt_m
        };
        let stamp_ns = f.stamp_ns.saturating_add(fd.nmea_offset_ns);
        if fixes.last().is_some_and(|l| l.stamp_ns >= stamp_ns) {
            *skipped
                .entry(format!("{file}: fix stamp repeats or goes backwards"))
                .or_default() += 1;
            continue;
        }
        fixes.push(Fix {
            stamp_ns,
            lat_deg: f.lat_deg,
            lon_deg: f.lon_deg,
            alt_m,
            var_e_m2: se * se,
            var_n_m2: sn * sn,
            cov_en_m2: 0.0,
            // NavSatStatus: 0 fix, 1 SBAS / DGPS, 2 GBAS / RTK.
            status: match f.quality {
                2 | 3 | 9 => 1,
                4 | 5 => 2,
                _ => 0,
            },
            msg_index: f.line as u64,
        });
    }
    fixes
}

/// HDT headings, else course over ground while moving; (headings, "HDT" or "course").
fn headings_of(log: &NmeaLog, fd: &FileDrive) -> (Vec<Heading>, &'static str) {
    let true_heading = log.headings.iter().any(|h| !h.from_course);
    let speed_at = |t: i64| {
        log.speeds
            .binary_search_by_key(&t, |s| s.stamp_ns)
            .ok()
            .map(|i| log.speeds[i].speed_mps)
    };
    let hs = log
        .headings
        .iter()
        .filter(|h| h.from_course != true_heading)
        .filter(|h| {
            !h.from_course || speed_at(h.stamp_ns).is_some_and(|v| v >= MIN_COURSE_SPEED_MPS)
        })
        .map(|h| Heading {
            stamp_ns: h.stamp_ns.saturating_add(fd.nmea_offset_ns),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            // Clockwise from north → counter-clockwise from east.
            yaw_rad: wrap_pi((90.0 - h.heading_deg).to_radians()),
            var_yaw_rad2: 0.0,
        })
        .collect();
    (
        hs,
        if true_heading {
            "HDT"
        } else {
            "course over ground"
        },
    )
}

fn wrap_pi(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

/// Read the drive's inputs. `rec` is its opened pcap (for the position packets).
pub fn read_file_inputs(
    fd: &FileDrive,
    rec: &Recording,
    cfg: &MotionConfig,
    vehicles: &BTreeMap<String, VehicleProfile>,
) -> Result<Inputs, MotionError> {
    let mut skipped = BTreeMap::new();
    let (text, nmea_name) = nmea_text(fd, rec, &mut skipped)?;
    let date = fd.nmea_date.map(|(y, m, d)| days_from_civil(y, m, d));
    let log = parse_nmea(&text, &nmea_name, date)?;
    add_skips(&mut skipped, &nmea_name, &log.skipped);
    let fixes = fixes_of(&log, fd, &nmea_name, &mut skipped);
    let (headings, heading_kind) = headings_of(&log, fd);

    let (mut speeds, mut yaw_rates) = (Vec::new(), Vec::new());
    let (mut speed_source, mut yaw_rate_source) = (RateSource::None, RateSource::None);
    let mut dbc_path: Option<PathBuf> = None;
    if let Some(p) = &fd.candump {
        let name = name_of(p);
        let can = parse_candump(&read_text(p)?, fd.can_interface.as_deref());
        add_skips(&mut skipped, &name, &can.skipped);
        let mut frames = can.frames;
        for f in &mut frames {
            f.stamp_ns = f.stamp_ns.saturating_add(fd.can_offset_ns);
        }
        match fd.dbc.clone().or(cfg.dbc.as_ref().map(PathBuf::from)) {
            Some(dbc) => {
                let (v, w) = decode_can_rates(&frames, &dbc, cfg, &mut skipped)?;
                (speeds, yaw_rates) = (v, w);
                (speed_source, yaw_rate_source) = (RateSource::Can, RateSource::Can);
                dbc_path = Some(dbc);
            }
            None => {
                skipped.insert(
                    format!("{name}: no DBC in the drive folder (set dbc in drive.toml)"),
                    frames.len() as u64,
                );
            }
        }
    }
    if speeds.is_empty() && !log.speeds.is_empty() {
        // Without CAN the receiver's speed over ground stands in (antenna speed).
        speeds = log
            .speeds
            .iter()
            .map(|s| Speed {
                stamp_ns: s.stamp_ns.saturating_add(fd.nmea_offset_ns),
                speed_mps: s.speed_mps,
            })
            .collect();
        speed_source = RateSource::Nmea;
    }
    if speeds.is_empty() {
        speed_source = RateSource::None;
    }
    if yaw_rates.is_empty() {
        yaw_rate_source = RateSource::None;
    }
    speeds.sort_by_key(|s| s.stamp_ns);
    yaw_rates.sort_by_key(|s| s.stamp_ns);

    let profile = vehicles
        .get(&cfg.vehicle)
        .ok_or_else(|| MotionError::NoVehicle {
            path: fd.dir.display().to_string(),
            name: cfg.vehicle.clone(),
            known: vehicles.keys().cloned().collect::<Vec<_>>().join(", "),
        })?;
    Ok(Inputs {
        fixes,
        headings,
        speeds,
        yaw_rates,
        speed_source,
        yaw_rate_source,
        extrinsics: Extrinsics::from_profile(profile),
        extrinsics_source: format!("vehicle profile {}", cfg.vehicle),
        fix_topic: Some(nmea_name.clone()),
        heading_topic: Some(format!("{nmea_name} ({heading_kind})")),
        dbc_path,
        skipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::nmea::sentence;
    use crate::motion::{default_vehicles, MotionConfig};

    /// A drive folder with an empty capture, two NMEA epochs, CAN frames and drive.toml offsets.
    #[test]
    fn offsets_move_each_source_onto_the_lidar_clock() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path();
        // A classic pcap header without frames.
        let mut pcap = 0xa1b2_c3d4u32.to_le_bytes().to_vec();
        pcap.extend(2u16.to_le_bytes());
        pcap.extend(4u16.to_le_bytes());
        pcap.extend([0u8; 8]);
        pcap.extend(65535u32.to_le_bytes());
        pcap.extend(1u32.to_le_bytes());
        std::fs::write(dir.join("lidar.pcap"), pcap).unwrap();
        let nmea = [
            sentence("GPGGA,120000.000,4842.0000000,N,00212.0000000,E,4,12,0.8,100.0,M,0.0,M,,"),
            sentence("GPRMC,120000.000,A,4842.0000000,N,00212.0000000,E,19.438,90.0,020124,,,R"),
            sentence("GPGST,120000.000,,,,,0.030,0.040,"),
            sentence("GPHDT,90.000,T"),
            sentence("GPGGA,120000.100,4842.0000100,N,00212.0000000,E,1,12,0.8,100.0,M,0.0,M,,"),
            sentence("GPHDT,45.000,T"),
        ]
        .join("\n");
        std::fs::write(dir.join("gnss.nmea"), nmea).unwrap();
        let frame = crate::sim::output::yaw_rate_frame(0.1, 10.0);
        let can = crate::motion::candump::format_frame(
            &crate::motion::CanFrame {
                stamp_ns: 1_704_196_800_000_000_000,
                id: crate::sim::output::CAN_ID_YAW_RATE,
                extended: false,
                dlc: 4,
                data: frame,
            },
            "can0",
        );
        std::fs::write(dir.join("can.log"), format!("{can}\n(1.0) can0 123##1AA\n")).unwrap();
        std::fs::write(dir.join("sim.dbc"), crate::sim::output::DBC).unwrap();
        std::fs::write(
            dir.join("drive.toml"),
            "nmea_offset_s = 0.5\ncan_offset_s = -1.25\n",
        )
        .unwrap();
        let fd = crate::recording::file_drive::load(dir).unwrap();
        let rec = crate::recording::open(&fd.pcap).unwrap();
        let cfg = MotionConfig::default();
        let inputs = read_file_inputs(&fd, &rec, &cfg, &default_vehicles()).unwrap();
        // 2024-01-02 12:00:00 UTC + 0.5 s.
        let t0 = 1_704_196_800_000_000_000i64;
        assert_eq!(
            inputs.fixes.len(),
            1,
            "the second epoch has no GST: {:?}",
            inputs.skipped
        );
        let f = inputs.fixes[0];
        assert_eq!(f.stamp_ns, t0 + 500_000_000);
        assert_eq!((f.var_n_m2, f.var_e_m2), (0.03f64.powi(2), 0.04f64.powi(2)));
        assert_eq!(f.status, 2);
        assert_eq!(inputs.headings.len(), 2);
        assert!(inputs.headings[0].yaw_rad.abs() < 1e-12, "HDT 90° is east");
        assert!((inputs.headings[1].yaw_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert_eq!(inputs.speed_source, RateSource::Can);
        assert_eq!(inputs.speeds[0].stamp_ns, t0 - 1_250_000_000);
        assert!((inputs.speeds[0].speed_mps - 10.0).abs() < 0.01);
        assert!((inputs.yaw_rates[0].yaw_rate_rps - 0.1).abs() < 1e-3);
        let keys: Vec<&String> = inputs.skipped.keys().collect();
        assert!(
            keys.iter()
                .any(|k| k.contains("gnss.nmea: fix without GST σ")),
            "{keys:?}"
        );
        assert!(
            keys.iter()
                .any(|k| k.contains("can.log: CAN FD frame") && k.contains("line 2")),
            "{keys:?}"
        );
    }
}
