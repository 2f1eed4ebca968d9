//! The simulated drive as a drive recorded without ROS (`simulate --layout files`): the bag's
//! messages rewritten as the files a test vehicle's loggers make, in one folder:
//!
//! - `STEM.pcap`: classic pcap (µs stamps, Ethernet), every Velodyne data packet as a UDP
//!   datagram 192.168.1.201:2368 → 255.255.255.255:2368 captured at its bag stamp, and one
//!   512-byte position packet ($GPRMC, port 8308) per fix, as the sensor forwards its GNSS;
//! - `STEM.nmea`: per fix GGA, RMC (with speed and course over ground), GST (σ latitude /
//!   longitude) and HDT (the heading), at the GNSS rate, with the precision receivers print
//!   (time 1 ms, position 1e-7 minute ≈ 0.2 mm, σ 1 mm, heading and course 0.001°);
//! - `STEM.candump.log`: every CAN frame in `candump -l` format (µs stamps), and `STEM.dbc`;
//! - `drive.toml` naming them, with zero clock offsets (the simulator has one clock).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::motion::candump::{format_frame, CanFrame};
use crate::motion::nmea::{civil_from_days, format_lat_lon, sentence};
use crate::motion::Iso3;
use crate::recording::{self, CdrError, CdrReader, POSITION_PACKET_LEN};

use super::SimError;

/// The files written.
#[derive(Debug, Clone)]
pub struct DriveFiles {
    pub dir: PathBuf,
    pub pcap: PathBuf,
    pub nmea: PathBuf,
    pub candump: PathBuf,
    pub dbc: PathBuf,
    pub drive_toml: PathBuf,
    pub data_packets: u64,
    pub position_packets: u64,
    pub fixes: u64,
    pub can_frames: u64,
}

struct FixMsg {
    status: i8,
    lat_deg: f64,
    lon_deg: f64,
    alt_m: f64,
    var_e_m2: f64,
    var_n_m2: f64,
}

fn cdr_err(e: CdrError) -> SimError {
    SimError::Io(format!("reading the simulated bag: {e}"))
}

fn decode_fix(data: &[u8]) -> Result<(i64, FixMsg), CdrError> {
    let mut r = CdrReader::new(data)?;
    let t = r.ros_time_ns()?;
    r.string()?;
    let status = r.i8()?;
    r.u16()?;
    let (lat_deg, lon_deg, alt_m) = (r.f64()?, r.f64()?, r.f64()?);
    let cov: [f64; 9] = r.f64_array()?;
    Ok((
        t,
        FixMsg {
            status,
            lat_deg,
            lon_deg,
            alt_m,
            var_e_m2: cov[0],
            var_n_m2: cov[4],
        },
    ))
}

/// (stamp, heading clockwise from north in degrees).
fn decode_heading(data: &[u8]) -> Result<(i64, f64), CdrError> {
    let mut r = CdrReader::new(data)?;
    let t = r.ros_time_ns()?;
    r.string()?;
    let q: [f64; 4] = r.f64_array()?;
    let yaw = Iso3::from_quat(q, [0.0; 3]).rpy()[2];
    Ok((t, (90.0 - yaw.to_degrees()).rem_euclid(360.0)))
}

/// (stamp, forward speed m/s) of a TwistStamped.
fn decode_twist(data: &[u8]) -> Result<(i64, f64), CdrError> {
    let mut r = CdrReader::new(data)?;
    let t = r.ros_time_ns()?;
    r.string()?;
    let lin: [f64; 3] = r.f64_array()?;
    Ok((t, lin[0]))
}

const KNOT_MPS: f64 = 1852.0 / 3600.0;

fn decode_can(data: &[u8]) -> Result<CanFrame, CdrError> {
    let mut r = CdrReader::new(data)?;
    let stamp_ns = r.ros_time_ns()?;
    r.string()?;
    let id = r.u32()?;
    let _rtr = r.bool()?;
    let extended = r.bool()?;
    let _err = r.bool()?;
    let dlc = r.u8()?.min(8);
    let data = *r.byte_array::<8>()?;
    Ok(CanFrame {
        stamp_ns,
        id,
        extended,
        dlc,
        data,
    })
}

/// `hhmmss.sss` and `ddmmyy` of a stamp.
fn utc_fields(stamp_ns: i64) -> (String, String) {
    let ms = stamp_ns.div_euclid(1_000_000);
    let day = ms.div_euclid(86_400_000);
    let tod = ms.rem_euclid(86_400_000);
    let (y, m, d) = civil_from_days(day);
    (
        format!(
            "{:02}{:02}{:02}.{:03}",
            tod / 3_600_000,
            tod / 60_000 % 60,
            tod / 1000 % 60,
            tod % 1000
        ),
        format!("{d:02}{m:02}{:02}", y.rem_euclid(100)),
    )
}

/// GGA quality of a NavSatStatus status.
fn quality(status: i8) -> u8 {
    match status {
        s if s < 0 => 0,
        0 => 1,
        1 => 2,
        _ => 4,
    }
}

/// Ethernet / IPv4 / UDP frame from the sensor's address.
fn udp_frame(port: u16, payload: &[u8]) -> Result<Vec<u8>, SimError> {
    let mut out = Vec::with_capacity(payload.len() + 42);
    etherparse::PacketBuilder::ethernet2([0x60, 0x76, 0x88, 0x00, 0x00, 0x01], [0xff; 6])
        .ipv4([192, 168, 1, 201], [255, 255, 255, 255], 64)
        .udp(port, port)
        .write(&mut out, payload)
        .map_err(|e| SimError::Io(format!("building a UDP frame: {e}")))?;
    Ok(out)
}

fn pcap_record<W: Write>(w: &mut W, stamp_ns: i64, frame: &[u8]) -> std::io::Result<()> {
    let us = stamp_ns.div_euclid(1000);
    w.write_all(&(us.div_euclid(1_000_000) as u32).to_le_bytes())?;
    w.write_all(&(us.rem_euclid(1_000_000) as u32).to_le_bytes())?;
    w.write_all(&(frame.len() as u32).to_le_bytes())?;
    w.write_all(&(frame.len() as u32).to_le_bytes())?;
    w.write_all(frame)
}

/// A 512-byte position packet: µs past the hour at byte 198, PPS status locked, NMEA at 206.
fn position_payload(stamp_ns: i64, nmea: &str) -> Vec<u8> {
    let mut p = vec![0u8; POSITION_PACKET_LEN];
    let toh_us = (stamp_ns.rem_euclid(3_600_000_000_000) / 1000) as u32;
    p[198..202].copy_from_slice(&toh_us.to_le_bytes());
    p[202] = 2; // PPS locked
    let b = nmea.as_bytes();
    let n = b.len().min(POSITION_PACKET_LEN - 206 - 2);
    p[206..206 + n].copy_from_slice(&b[..n]);
    p[206 + n] = b'\r';
    p[207 + n] = b'\n';
    p
}

fn write_file(
    path: &Path,
    f: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> Result<(), SimError> {
    crate::dataset::write_atomic(path, f)
        .map_err(|e| SimError::Io(format!("{}: {e}", path.display())))
}

/// Rewrite the simulated bag at `bag` as a drive folder `dir` whose files are named `stem.*`.
pub fn write_drive_files(bag: &Path, dir: &Path, stem: &str) -> Result<DriveFiles, SimError> {
    let rec = recording::open(bag).map_err(|e| SimError::Io(e.to_string()))?;
    std::fs::create_dir_all(dir).map_err(|e| SimError::Io(format!("{}: {e}", dir.display())))?;
    // Small topics first (they are a few hundred kB for minutes of drive).
    let mut fixes: BTreeMap<i64, FixMsg> = BTreeMap::new();
    let mut headings: BTreeMap<i64, f64> = BTreeMap::new();
    let mut frames: Vec<CanFrame> = Vec::new();
    let mut speeds: BTreeMap<i64, f64> = BTreeMap::new();
    for m in rec
        .messages(None)
        .map_err(|e| SimError::Io(e.to_string()))?
    {
        let m = m.map_err(|e| SimError::Io(e.to_string()))?;
        match (&*m.topic, &*m.msg_type) {
            (_, "sensor_msgs/msg/NavSatFix") => {
                let (t, f) = decode_fix(&m.data).map_err(cdr_err)?;
                fixes.insert(t, f);
            }
            (_, "sensor_msgs/msg/Imu") => {
                let (t, h) = decode_heading(&m.data).map_err(cdr_err)?;
                headings.insert(t, h);
            }
            (_, "can_msgs/msg/Frame") => frames.push(decode_can(&m.data).map_err(cdr_err)?),
            (_, "geometry_msgs/msg/TwistStamped") => {
                let (t, v) = decode_twist(&m.data).map_err(cdr_err)?;
                speeds.insert(t, v);
            }
            _ => {}
        }
    }

    let files = DriveFiles {
        dir: dir.to_path_buf(),
        pcap: dir.join(format!("{stem}.pcap")),
        nmea: dir.join(format!("{stem}.nmea")),
        candump: dir.join(format!("{stem}.candump.log")),
        dbc: dir.join(format!("{stem}.dbc")),
        drive_toml: dir.join(crate::recording::file_drive::DRIVE_TOML),
        data_packets: 0,
        position_packets: 0,
        fixes: fixes.len() as u64,
        can_frames: frames.len() as u64,
    };

    // NMEA: one epoch per fix, the heading of the same stamp after it.
    let mut rmc_of: BTreeMap<i64, String> = BTreeMap::new();
    write_file(&files.nmea, |w| {
        for (&t, f) in &fixes {
            let (tod, date) = utc_fields(t);
            let ll = format_lat_lon(f.lat_deg, f.lon_deg);
            let q = quality(f.status);
            writeln!(
                w,
                "{}",
                sentence(&format!(
                    "GPGGA,{tod},{ll},{q},12,0.8,{:.3},M,0.000,M,,",
                    f.alt_m
                ))
            )?;
            // Speed and course over ground of the antenna above base_link: the vehicle's
            // speed along its heading (the simulated car does not slip).
            let (sog, cog) = match (speeds.range(..=t).next_back(), headings.get(&t)) {
                (Some((_, v)), Some(h)) => (format!("{:.3}", v / KNOT_MPS), format!("{h:.3}")),
                _ => (String::new(), String::new()),
            };
            let rmc = sentence(&format!(
                "GPRMC,{tod},{},{ll},{sog},{cog},{date},,,{}",
                if q > 0 { "A" } else { "V" },
                if q >= 4 { "R" } else { "A" }
            ));
            writeln!(w, "{rmc}")?;
            rmc_of.insert(t, rmc);
            writeln!(
                w,
                "{}",
                sentence(&format!(
                    "GPGST,{tod},,,,,{:.3},{:.3},",
                    f.var_n_m2.max(0.0).sqrt(),
                    f.var_e_m2.max(0.0).sqrt()
                ))
            )?;
            if let Some(h) = headings.get(&t) {
                writeln!(w, "{}", sentence(&format!("GPHDT,{h:.3},T")))?;
            }
        }
        Ok(())
    })?;

    write_file(&files.candump, |w| {
        for f in &frames {
            writeln!(w, "{}", format_frame(f, "can0"))?;
        }
        Ok(())
    })?;
    write_file(&files.dbc, |w| w.write_all(super::output::DBC.as_bytes()))?;
    write_file(&files.drive_toml, |w| {
        write!(
            w,
            "# A drive recorded without ROS (labeler simulate --layout files).\n\
             pcap = \"{stem}.pcap\"\n\
             nmea = \"{stem}.nmea\"\n\
             candump = \"{stem}.candump.log\"\n\
             dbc = \"{stem}.dbc\"\n\
             # Seconds added to NMEA UTC and candump stamps to reach the LiDAR clock.\n\
             nmea_offset_s = 0.0\n\
             can_offset_s = 0.0\n"
        )
    })?;

    // pcap: data packets at their bag stamps, position packets at the fix stamps.
    let (mut data_packets, mut position_packets) = (0u64, 0u64);
    write_file(&files.pcap, |w| {
        // Classic pcap, little endian, µs, Ethernet.
        w.write_all(&0xa1b2_c3d4u32.to_le_bytes())?;
        w.write_all(&2u16.to_le_bytes())?;
        w.write_all(&4u16.to_le_bytes())?;
        w.write_all(&[0u8; 8])?;
        w.write_all(&65535u32.to_le_bytes())?;
        w.write_all(&1u32.to_le_bytes())?;
        let mut pending = rmc_of.iter().peekable();
        for p in rec.lidar_packets(None).map_err(std::io::Error::other)? {
            let p = p.map_err(std::io::Error::other)?;
            while let Some((&t, rmc)) = pending.next_if(|(&t, _)| t <= p.stamp_ns) {
                let frame =
                    udp_frame(8308, &position_payload(t, rmc)).map_err(std::io::Error::other)?;
                pcap_record(w, t, &frame)?;
                position_packets += 1;
            }
            let frame = udp_frame(2368, &p.data).map_err(std::io::Error::other)?;
            pcap_record(w, p.stamp_ns, &frame)?;
            data_packets += 1;
        }
        for (&t, rmc) in pending {
            let frame =
                udp_frame(8308, &position_payload(t, rmc)).map_err(std::io::Error::other)?;
            pcap_record(w, t, &frame)?;
            position_packets += 1;
        }
        Ok(())
    })?;
    Ok(DriveFiles {
        data_packets,
        position_packets,
        ..files
    })
}
