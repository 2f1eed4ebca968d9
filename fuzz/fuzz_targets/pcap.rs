//! pcap / pcapng bytes → `recording::open` (format from the magic), UDP topics, frame stream,
//! Velodyne data packets into the scan assembler, position packets (`parse_position`) and
//! their NMEA; `parse_position` on the raw bytes too. Panics and broken invariants are findings.
#![no_main]

#[path = "common/recording.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    common::exercise(data, "pcap");
});
