//! `candump -l` text → `parse_candump` (every interface, and only can0); frames sorted by
//! stamp, counts per interface add up, each frame round-trips through `format_frame`.
#![no_main]

use labeler::motion::candump::format_frame;
use labeler::motion::parse_candump;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let all = parse_candump(&text, None);
    assert_eq!(
        all.interfaces.values().sum::<u64>(),
        all.frames.len() as u64
    );
    assert!(all
        .frames
        .windows(2)
        .all(|w| w[0].stamp_ns <= w[1].stamp_ns));
    for f in all.frames.iter().take(64) {
        assert!(f.dlc <= 8);
        assert!(f.data[usize::from(f.dlc)..].iter().all(|&b| b == 0));
        let line = format_frame(f, "can0");
        let again = parse_candump(&line, Some("can0"));
        assert_eq!(again.frames.len(), 1, "{line:?} does not parse back");
        let g = again.frames[0];
        assert_eq!(
            (g.id, g.extended, g.dlc, g.data),
            (f.id, f.extended, f.dlc, f.data),
            "{line}"
        );
        assert_eq!(g.stamp_ns, f.stamp_ns.div_euclid(1000) * 1000, "{line}");
    }
    let can0 = parse_candump(&text, Some("can0"));
    assert!(can0.frames.len() <= all.frames.len());
});
