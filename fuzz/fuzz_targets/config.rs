//! labeler.toml text → `Config::from_toml` (parse + validate); a config that loads must
//! validate again, and when it serializes, the TOML it gives must load again.
#![no_main]

use labeler::config::Config;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(c) = Config::from_toml(text, "fuzz") else {
        return;
    };
    assert!(c.validate("fuzz").is_ok());
    if let Ok(again) = toml::to_string(&c) {
        if let Err(e) = Config::from_toml(&again, "fuzz round trip") {
            panic!("a loaded config does not load again: {e}\n{again}");
        }
    }
});
