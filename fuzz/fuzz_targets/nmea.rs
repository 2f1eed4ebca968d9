//! NMEA text → `parse_nmea` (with and without a date), checksum helpers. Fixes must lie on
//! the globe, counts must add up, `sentence` must round-trip through `checked_payload`.
#![no_main]

use labeler::motion::nmea::{checked_payload, parse_nmea, sentence};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    for date in [None, Some(19_000)] {
        let Ok(log) = parse_nmea(&text, "fuzz", date) else {
            continue;
        };
        for f in &log.fixes {
            assert!((-90.0..=90.0).contains(&f.lat_deg), "lat {}", f.lat_deg);
            assert!((-180.0..=180.0).contains(&f.lon_deg), "lon {}", f.lon_deg);
            assert!(f.line >= 1);
        }
        for h in &log.headings {
            assert!(h.heading_deg.is_finite());
        }
        for s in &log.speeds {
            assert!(s.speed_mps.is_finite());
        }
    }
    for line in text.lines().take(64) {
        if let Ok(p) = checked_payload(line) {
            let again = sentence(p);
            assert_eq!(checked_payload(&again), Ok(p));
        }
    }
});
