//! A drive recorded without ROS: a folder holding a Velodyne pcap, an NMEA log (or only the
//! NMEA of the pcap's position packets), a `candump -l` log and its DBC, optionally with a
//! `drive.toml` naming the files and the clock offsets between them.
//!
//! Without `drive.toml` each file is found by what it is: the only `.pcap` / `.pcapng`, the
//! only `.dbc`, and among `.nmea`, `.log` and `.txt` files the one whose first sentence starts
//! with `$` (NMEA) and the one whose first line starts with `(` (candump). Clock model: the
//! LiDAR's packet stamps are the drive's time base; NMEA UTC and candump stamps are moved onto
//! it by adding `nmea_offset_s` and `can_offset_s`.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The name of a drive folder's description.
pub const DRIVE_TOML: &str = "drive.toml";

/// `drive.toml`: every key optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriveToml {
    /// The Velodyne capture, relative to the folder. Default: the only .pcap / .pcapng.
    pub pcap: Option<String>,
    /// The NMEA log, or "pcap" for the NMEA of the capture's position packets. Default: the
    /// only NMEA log, else "pcap".
    pub nmea: Option<String>,
    /// The `candump -l` log, or "none". Default: the only candump log (none: no CAN).
    pub candump: Option<String>,
    /// The DBC decoding the candump log. Default: the only .dbc, else `[motion] dbc`.
    pub dbc: Option<String>,
    /// Added to NMEA UTC stamps to reach the LiDAR clock, s. Default 0.
    pub nmea_offset_s: f64,
    /// Added to candump stamps to reach the LiDAR clock, s. Default 0.
    pub can_offset_s: f64,
    /// UTC date (YYYY-MM-DD) of an NMEA log without RMC / ZDA dates. Default: none.
    pub nmea_date: Option<String>,
    /// candump interface whose frames are decoded. Default: none (every interface).
    pub can_interface: Option<String>,
    /// Horizontal σ (m) for fixes whose epoch has no GST (e.g. position-packet GPRMC).
    /// Default: none (such fixes are skipped: without σ no label can be made).
    pub gnss_sigma_m: Option<f64>,
}

/// Where the NMEA sentences come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NmeaSource {
    Log(PathBuf),
    /// The GPRMC of the pcap's position packets.
    PositionPackets,
}

/// A drive folder resolved to its files.
#[derive(Debug, Clone, PartialEq)]
pub struct FileDrive {
    pub dir: PathBuf,
    pub pcap: PathBuf,
    pub nmea: NmeaSource,
    pub candump: Option<PathBuf>,
    pub dbc: Option<PathBuf>,
    pub nmea_offset_ns: i64,
    pub can_offset_ns: i64,
    /// (year, month, day) of `nmea_date`.
    pub nmea_date: Option<(i64, u32, u32)>,
    pub can_interface: Option<String>,
    pub gnss_sigma_m: Option<f64>,
}

/// Why a drive folder cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FileDriveError {
    #[error("cannot read {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Toml {
        path: PathBuf,
        #[source]
        source: toml::de::Error,
    },
    #[error("{path}: {key} = {value:?}: {problem}")]
    Key {
        path: PathBuf,
        key: &'static str,
        value: String,
        problem: String,
    },
    #[error("{dir}: {what}: found {found}; name one in {DRIVE_TOML} ({key} = \"FILE\")")]
    Ambiguous {
        dir: PathBuf,
        what: &'static str,
        found: String,
        key: &'static str,
    },
    #[error("{dir}: no {what} (expected {expected})")]
    Missing {
        dir: PathBuf,
        what: &'static str,
        expected: &'static str,
    },
}

/// What a text file in a drive folder is, from its first meaningful line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TextKind {
    Nmea,
    Candump,
    Other,
}

fn sniff_text(path: &Path) -> TextKind {
    let Ok(f) = std::fs::File::open(path) else {
        return TextKind::Other;
    };
    for line in BufReader::new(f)
        .split(b'\n')
        .take(200)
        .map_while(Result::ok)
    {
        let l = String::from_utf8_lossy(&line);
        let l = l.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        return if l.starts_with('$') || l.starts_with('!') {
            TextKind::Nmea
        } else if l.starts_with('(') && l.contains('#') {
            TextKind::Candump
        } else {
            TextKind::Other
        };
    }
    TextKind::Other
}

#[derive(Default)]
struct Listing {
    pcaps: Vec<PathBuf>,
    nmea: Vec<PathBuf>,
    candump: Vec<PathBuf>,
    dbc: Vec<PathBuf>,
}

fn list(dir: &Path) -> Result<Listing, FileDriveError> {
    let io = |source| FileDriveError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .filter(|p| {
            !p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    paths.sort();
    let mut l = Listing::default();
    for p in paths {
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("pcap" | "pcapng") => l.pcaps.push(p),
            Some("dbc") => l.dbc.push(p),
            Some("nmea" | "log" | "txt" | "candump") => match sniff_text(&p) {
                TextKind::Nmea => l.nmea.push(p),
                TextKind::Candump => l.candump.push(p),
                TextKind::Other => {}
            },
            _ => {}
        }
    }
    Ok(l)
}

/// Whether `dir` is a drive folder: it holds `drive.toml`, or a pcap with an NMEA or a
/// candump log (a rosbag2 folder, with `metadata.yaml`, never is).
pub fn is_file_drive(dir: &Path) -> bool {
    if !dir.is_dir() || dir.join("metadata.yaml").exists() {
        return false;
    }
    if dir.join(DRIVE_TOML).is_file() {
        return true;
    }
    list(dir).is_ok_and(|l| {
        let logs = !l.nmea.is_empty() || !l.candump.is_empty();
        !l.pcaps.is_empty() && logs
    })
}

fn one(
    dir: &Path,
    found: Vec<PathBuf>,
    what: &'static str,
    key: &'static str,
) -> Result<Option<PathBuf>, FileDriveError> {
    match found.len() {
        0 | 1 => Ok(found.into_iter().next()),
        _ => Err(FileDriveError::Ambiguous {
            dir: dir.to_path_buf(),
            what,
            found: found
                .iter()
                .filter_map(|p| p.file_name())
                .map(|n| n.to_string_lossy().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            key,
        }),
    }
}

fn seconds_to_ns(path: &Path, key: &'static str, v: f64) -> Result<i64, FileDriveError> {
    if !(v.is_finite() && v.abs() <= 86_400.0) {
        return Err(FileDriveError::Key {
            path: path.to_path_buf(),
            key,
            value: v.to_string(),
            problem: "expected a number of seconds within ±86400".into(),
        });
    }
    Ok((v * 1e9).round() as i64)
}

/// `YYYY-MM-DD` → (year, month, day).
pub fn ymd(s: &str) -> Option<(i64, u32, u32)> {
    let mut it = s.trim().split('-');
    let y: i64 = it.next()?.parse().ok()?;
    let m: u32 = it.next()?.parse().ok()?;
    let d: u32 = it.next()?.parse().ok()?;
    // A four-digit year: a longer one would overflow the day and nanosecond counts.
    (it.next().is_none()
        && (1000..=9999).contains(&y)
        && (1..=12).contains(&m)
        && (1..=31).contains(&d))
    .then_some((y, m, d))
}

/// Resolve a drive folder: `drive.toml` keys first, the folder's files for the rest.
pub fn load(dir: &Path) -> Result<FileDrive, FileDriveError> {
    let toml_path = dir.join(DRIVE_TOML);
    let t: DriveToml = if toml_path.is_file() {
        let text = std::fs::read_to_string(&toml_path).map_err(|source| FileDriveError::Io {
            path: toml_path.clone(),
            source,
        })?;
        toml::from_str(&text).map_err(|source| FileDriveError::Toml {
            path: toml_path.clone(),
            source,
        })?
    } else {
        DriveToml::default()
    };
    let l = list(dir)?;
    let named = |key: &'static str, v: &str| -> Result<PathBuf, FileDriveError> {
        let p = dir.join(v);
        if p.is_file() {
            Ok(p)
        } else {
            Err(FileDriveError::Key {
                path: toml_path.clone(),
                key,
                value: v.to_string(),
                problem: format!("no such file in {}", dir.display()),
            })
        }
    };
    let pcap = match &t.pcap {
        Some(v) => named("pcap", v)?,
        None => one(dir, l.pcaps, "several pcap captures", "pcap")?.ok_or_else(|| {
            FileDriveError::Missing {
                dir: dir.to_path_buf(),
                what: "Velodyne capture",
                expected: "a .pcap or .pcapng file, or pcap = \"FILE\" in drive.toml",
            }
        })?,
    };
    let nmea = match t.nmea.as_deref() {
        Some("pcap") => NmeaSource::PositionPackets,
        Some(v) => NmeaSource::Log(named("nmea", v)?),
        None => match one(dir, l.nmea, "several NMEA logs", "nmea")? {
            Some(p) => NmeaSource::Log(p),
            None => NmeaSource::PositionPackets,
        },
    };
    let candump = match t.candump.as_deref() {
        Some("none") => None,
        Some(v) => Some(named("candump", v)?),
        None => one(dir, l.candump, "several candump logs", "candump")?,
    };
    let dbc = match &t.dbc {
        Some(v) => Some(named("dbc", v)?),
        None => one(dir, l.dbc, "several DBC files", "dbc")?,
    };
    let nmea_date = match &t.nmea_date {
        Some(v) => Some(ymd(v).ok_or_else(|| FileDriveError::Key {
            path: toml_path.clone(),
            key: "nmea_date",
            value: v.clone(),
            problem: "expected a date YYYY-MM-DD".into(),
        })?),
        None => None,
    };
    if let Some(s) = t.gnss_sigma_m {
        if !(s.is_finite() && s > 0.0) {
            return Err(FileDriveError::Key {
                path: toml_path,
                key: "gnss_sigma_m",
                value: s.to_string(),
                problem: "expected a positive number of metres".into(),
            });
        }
    }
    Ok(FileDrive {
        dir: dir.to_path_buf(),
        pcap,
        nmea,
        candump,
        dbc,
        nmea_offset_ns: seconds_to_ns(&toml_path, "nmea_offset_s", t.nmea_offset_s)?,
        can_offset_ns: seconds_to_ns(&toml_path, "can_offset_s", t.can_offset_s)?,
        nmea_date,
        can_interface: t.can_interface,
        gnss_sigma_m: t.gnss_sigma_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_found_by_content_and_named_by_drive_toml() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path();
        std::fs::write(dir.join("lidar.pcap"), [0xd4, 0xc3, 0xb2, 0xa1]).unwrap();
        std::fs::write(dir.join("gnss.log"), "# gpsd\n$GPGGA,...*00\n").unwrap();
        std::fs::write(dir.join("can.log"), "(1.0) can0 123#00\n").unwrap();
        std::fs::write(dir.join("car.dbc"), "VERSION \"\"\n").unwrap();
        assert!(is_file_drive(dir));
        let fd = load(dir).unwrap();
        assert_eq!(fd.pcap, dir.join("lidar.pcap"));
        assert_eq!(fd.nmea, NmeaSource::Log(dir.join("gnss.log")));
        assert_eq!(fd.candump, Some(dir.join("can.log")));
        assert_eq!(fd.dbc, Some(dir.join("car.dbc")));
        assert_eq!((fd.nmea_offset_ns, fd.can_offset_ns), (0, 0));

        std::fs::write(
            dir.join(DRIVE_TOML),
            "nmea = \"pcap\"\ncandump = \"none\"\ncan_offset_s = -0.25\nnmea_date = \"2024-01-02\"\n",
        )
        .unwrap();
        let fd = load(dir).unwrap();
        assert_eq!(fd.nmea, NmeaSource::PositionPackets);
        assert_eq!(fd.candump, None);
        assert_eq!(fd.can_offset_ns, -250_000_000);
        assert_eq!(fd.nmea_date, Some((2024, 1, 2)));

        std::fs::write(dir.join(DRIVE_TOML), "nmea = \"absent.nmea\"\n").unwrap();
        let e = load(dir).unwrap_err().to_string();
        assert!(e.contains("drive.toml") && e.contains("absent.nmea"), "{e}");
        std::fs::write(dir.join(DRIVE_TOML), "nmea_ofset_s = 1\n").unwrap();
        let e = load(dir).unwrap_err().to_string();
        assert!(e.contains("nmea_ofset_s"), "{e}");
    }

    #[test]
    fn a_lone_pcap_or_a_bag_folder_is_no_drive() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("lidar.pcap"), [0u8; 4]).unwrap();
        assert!(!is_file_drive(d.path()));
        std::fs::write(d.path().join("gnss.nmea"), "$GPGGA*00\n").unwrap();
        assert!(is_file_drive(d.path()));
        std::fs::write(d.path().join("metadata.yaml"), "x").unwrap();
        assert!(!is_file_drive(d.path()));
    }
}
