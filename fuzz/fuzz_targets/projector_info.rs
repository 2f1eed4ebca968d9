//! Autoware `map_projector_info.yaml` text → `autoware::parse`; a frame that parses converts
//! a few local points (with and without an `mgrs_code`) to lat/lon, which must be on the globe.
#![no_main]

use labeler::map::autoware::{parse, LocalFrame, LocalPoint};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(Some(info)) = parse(&text) else {
        return;
    };
    let frame = LocalFrame::new(info);
    for (x, y, code) in [
        (0.0, 0.0, None),
        (1234.5, -678.9, None),
        (50_000.0, 50_000.0, Some("54SUE")),
    ] {
        let p = LocalPoint {
            x_m: x,
            y_m: y,
            ele_m: 0.0,
            mgrs_code: code.map(str::to_string),
        };
        if let Ok((lat, lon)) = frame.to_latlon(&p) {
            if lat.is_finite() && lon.is_finite() {
                assert!((-90.0..=90.0).contains(&lat), "lat {lat}");
            }
        }
    }
});
