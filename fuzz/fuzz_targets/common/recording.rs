//! Shared by the `mcap`, `db3` and `pcap` targets: the recording readers memory-map (MCAP,
//! pcap) or open through SQLite (db3) a file, so the input is written to one file per process
//! in tmpfs and opened through the public `labeler::recording::open`.

use std::path::PathBuf;
use std::sync::OnceLock;

use labeler::recording::{self, parse_position, Recording};
use labeler::sensor::velodyne::{Calibration, DecodeConfig, Model, ScanAssembler};

/// Most messages read per pass: enough for any corpus unit, bounds a unit's time.
const MOST: usize = 4096;

/// tmpfs when there is one.
pub fn scratch_dir() -> PathBuf {
    if std::path::Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    }
}

fn scratch(ext: &str) -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| scratch_dir().join(format!("labeler-fuzz-{}.{ext}", std::process::id())))
}

/// Write `data`, open it as a recording, run every reader over it. Panics are findings;
/// errors are fine. `ext` names the scratch file.
pub fn exercise(data: &[u8], ext: &str) {
    let path = scratch(ext);
    std::fs::write(path, data).expect("scratch file");
    let Ok(rec) = recording::open(path) else {
        return;
    };
    let topics = rec.topics();
    let _ = rec.quick_time_span_ns();
    if let Ok(t) = &topics {
        let _ = Recording::time_span_ns(t);
        for ti in t {
            if let (Some(a), Some(b)) = (ti.first_ns, ti.last_ns) {
                assert!(a <= b, "topic {} first {a} > last {b}", ti.name);
            }
        }
    }
    if let Ok(mut m) = rec.messages(None) {
        let mut ok = 0u64;
        for item in m.by_ref().take(MOST) {
            if item.is_ok() {
                ok += 1;
            }
        }
        let s = m.stats();
        assert_eq!(s.messages, ok);
    }
    if let Ok(kept) = rec.messages_kept(&|_, ty| !Recording::is_lidar_type(ty)) {
        for m in kept.messages.iter().flatten() {
            assert!(!Recording::is_lidar_type(&m.msg_type));
        }
    }
    if let Ok(packets) = rec.lidar_packets(None) {
        let model = Model::Vlp16;
        let asm = ScanAssembler::new(
            &DecodeConfig::default(),
            model,
            false,
            &Calibration::builtin(model),
        );
        let mut asm = asm.ok();
        for p in packets.take(MOST).flatten() {
            if let Some(a) = asm.as_mut() {
                let _ = a.push(p.stamp_ns, &p.data);
            }
        }
        if let Some(mut a) = asm {
            let _ = a.finish();
        }
    }
    if let Ok(pos) = rec.position_packets() {
        for p in pos.take(MOST).flatten() {
            assert!(p.nmea.starts_with('$'));
            let _ = labeler::motion::nmea::parse_nmea(&p.nmea, "fuzz", None);
        }
    }
    let _ = std::fs::remove_file(path);
    // The position-packet parser on the raw input too (512-byte window when long enough).
    let _ = parse_position(data);
    if data.len() >= 512 {
        if let Ok((_, text)) = parse_position(&data[data.len() - 512..]) {
            assert!(text.starts_with('$'));
        }
    }
}
