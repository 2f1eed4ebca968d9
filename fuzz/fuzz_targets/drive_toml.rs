//! drive.toml text → `file_drive::load` of a tmpfs drive folder holding one file of each
//! kind the keys may name (capture, NMEA log, candump log, DBC) plus the input as drive.toml;
//! `is_file_drive` too. A drive that loads must name existing files and keep its offsets
//! within ±1 day.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use labeler::recording::file_drive::{is_file_drive, load, NmeaSource};
use libfuzzer_sys::fuzz_target;

fn folder() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let base = if std::path::Path::new("/dev/shm").is_dir() {
            PathBuf::from("/dev/shm")
        } else {
            std::env::temp_dir()
        };
        let dir = base.join(format!("labeler-fuzz-drive-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("drive folder");
        std::fs::write(dir.join("lidar.pcap"), [0xd4, 0xc3, 0xb2, 0xa1]).unwrap();
        std::fs::write(
            dir.join("gnss.nmea"),
            "$GPGGA,000000.00,0000.0000,N,00000.0000,E,1,8,1.0,0.0,M,0.0,M,,*4F\n",
        )
        .unwrap();
        std::fs::write(dir.join("can.log"), "(1.000000) can0 123#00\n").unwrap();
        std::fs::write(dir.join("car.dbc"), "VERSION \"\"\n").unwrap();
        dir
    })
}

fuzz_target!(|data: &[u8]| {
    let dir = folder();
    std::fs::write(dir.join("drive.toml"), data).expect("drive.toml");
    assert!(is_file_drive(dir));
    let Ok(d) = load(dir) else {
        return;
    };
    assert!(d.pcap.is_file());
    if let NmeaSource::Log(p) = &d.nmea {
        assert!(p.is_file());
    }
    for p in d.candump.iter().chain(d.dbc.iter()) {
        assert!(p.is_file());
    }
    assert!(d.nmea_offset_ns.abs() <= 86_400_000_000_000);
    assert!(d.can_offset_ns.abs() <= 86_400_000_000_000);
    if let Some(s) = d.gnss_sigma_m {
        assert!(s.is_finite() && s > 0.0);
    }
});
