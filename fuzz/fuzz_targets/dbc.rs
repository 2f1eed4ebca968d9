//! DBC text → `motion::decode_can_rates` (the only public way into the DBC reader: it reads a
//! path, so the input goes to a tmpfs file): parse with the messages-only fallback, signal
//! lookup and unit checks, then decoding of frames for the first two messages the text
//! declares (`BO_ id NAME:` and its first `SG_`), with and without unit overrides. Values
//! must be finite.
#![no_main]

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::OnceLock;

use labeler::motion::{decode_can_rates, CanFrame, MotionConfig};
use libfuzzer_sys::fuzz_target;

fn scratch() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let dir = if std::path::Path::new("/dev/shm").is_dir() {
            PathBuf::from("/dev/shm")
        } else {
            std::env::temp_dir()
        };
        dir.join(format!("labeler-fuzz-{}.dbc", std::process::id()))
    })
}

/// (id, message name, first signal name) of the first `BO_` statements.
fn declared(text: &str) -> Vec<(u32, String, String)> {
    let mut out: Vec<(u32, String, String)> = Vec::new();
    for l in text.lines() {
        let t = l.trim();
        if let Some(rest) = t.strip_prefix("BO_ ") {
            let mut it = rest.split_whitespace();
            let id = it.next().and_then(|s| s.parse::<u32>().ok());
            let name = it.next().map(|s| s.trim_end_matches(':').to_string());
            if let (Some(id), Some(name)) = (id, name) {
                out.push((id, name, String::new()));
            }
        } else if let Some(rest) = t.strip_prefix("SG_ ") {
            if let Some(last) = out.last_mut() {
                if last.2.is_empty() {
                    last.2 = rest.split_whitespace().next().unwrap_or("").to_string();
                }
            }
        }
        if out.len() > 2 {
            break;
        }
    }
    out
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let path = scratch();
    std::fs::write(path, data).expect("scratch file");
    let found = declared(&text);
    let (a, b) = match found.as_slice() {
        [] => (
            (0, "SPEED".into(), "SPEED".into()),
            (0, "KINEMATICS".into(), "YAW_RATE".into()),
        ),
        [a] => (a.clone(), a.clone()),
        [a, b, ..] => (a.clone(), b.clone()),
    };
    let mut frames = Vec::new();
    for (k, chunk) in data.chunks(8).take(8).enumerate() {
        let mut d = [0u8; 8];
        d[..chunk.len()].copy_from_slice(chunk);
        for &(raw, ..) in [&a, &b] {
            // A DBC marks extended ids with bit 31.
            frames.push(CanFrame {
                stamp_ns: k as i64 * 10_000_000,
                id: raw & 0x1FFF_FFFF,
                extended: raw & 0x8000_0000 != 0,
                dlc: (chunk.len() as u8).min(8),
                data: d,
            });
        }
    }
    for units in [None, Some(("km/h", "deg/s"))] {
        let cfg = MotionConfig {
            can_speed_message: a.1.clone(),
            can_speed_signal: a.2.clone(),
            can_yaw_rate_message: b.1.clone(),
            can_yaw_rate_signal: b.2.clone(),
            can_speed_unit: units.map(|u| u.0.to_string()),
            can_yaw_rate_unit: units.map(|u| u.1.to_string()),
            ..MotionConfig::default()
        };
        let mut skipped = BTreeMap::new();
        if let Ok((speeds, rates)) = decode_can_rates(&frames, path, &cfg, &mut skipped) {
            assert!(speeds.iter().all(|s| s.speed_mps.is_finite()));
            assert!(rates.iter().all(|r| r.yaw_rate_rps.is_finite()));
            assert!(speeds.len() + rates.len() <= 2 * frames.len());
        }
    }
    let _ = std::fs::remove_file(path);
});
