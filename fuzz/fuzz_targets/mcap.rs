//! MCAP bytes (the magic is put in front when missing) → `recording::open`, topics, time
//! spans, the message stream, the parallel chunk-index pass (`messages_kept`), Velodyne
//! packets into the scan assembler. Errors are fine; panics and broken invariants are not.
#![no_main]

#[path = "common/recording.rs"]
mod common;

use libfuzzer_sys::fuzz_target;

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

fuzz_target!(|data: &[u8]| {
    if data.starts_with(MAGIC) {
        common::exercise(data, "mcap");
    } else {
        common::exercise(&[MAGIC, data].concat(), "mcap");
    }
});
