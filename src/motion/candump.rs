//! `candump -l` logs (SocketCAN's can-utils): one frame per line,
//! `(1533240000.123456) can0 123#DEADBEEF`. Plain text in, frames out; no I/O.
//!
//! Classic frames with 3-digit (11-bit) or 8-digit (29-bit) ids are kept. Remote frames
//! (`123#R`), error frames (id with CAN_ERR_FLAG 0x20000000), CAN FD frames (`123##1…`: the
//! DBC signals here are classic 8-byte frames) and malformed lines are counted skips with the
//! first line number.

use std::collections::BTreeMap;

/// One classic CAN data frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    /// ns since the Unix epoch (the logger's clock, before any offset).
    pub stamp_ns: i64,
    pub id: u32,
    pub extended: bool,
    pub dlc: u8,
    pub data: [u8; 8],
}

/// What a log held.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CandumpLog {
    pub frames: Vec<CanFrame>,
    /// Frames kept per interface ("can0" → n).
    pub interfaces: BTreeMap<String, u64>,
    /// Lines not used, by reason → (count, first line).
    pub skipped: BTreeMap<String, (u64, usize)>,
}

const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// `(sec.frac)` → ns since the epoch.
fn stamp_ns(s: &str) -> Option<i64> {
    let inner = s.strip_prefix('(')?.strip_suffix(')')?;
    let (sec, frac) = inner.split_once('.').unwrap_or((inner, ""));
    if sec.is_empty() || frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let sec: i64 = sec.parse().ok()?;
    let frac_ns: i64 = if frac.is_empty() {
        0
    } else {
        frac.parse::<i64>().ok()? * 10i64.pow(9 - frac.len() as u32)
    };
    sec.checked_mul(1_000_000_000)?.checked_add(frac_ns)
}

fn hex_bytes(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) || !s.is_ascii() {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).ok())
        .collect()
}

/// One line → a frame, Ok(None) for a blank or comment line, Err(reason) for a skip.
fn parse_line(l: &str) -> Result<Option<(String, CanFrame)>, &'static str> {
    let l = l.trim();
    if l.is_empty() || l.starts_with('#') {
        return Ok(None);
    }
    let mut it = l.split_ascii_whitespace();
    let (Some(ts), Some(iface), Some(frame)) = (it.next(), it.next(), it.next()) else {
        return Err("not a candump -l line (expected \"(time) iface id#data\")");
    };
    // Newer can-utils may append the direction (R / T) after the frame.
    if it.next().is_some_and(|x| !matches!(x, "R" | "T")) {
        return Err("not a candump -l line (extra fields)");
    }
    let stamp_ns = stamp_ns(ts).ok_or("bad timestamp (expected (seconds.fraction))")?;
    let (id_hex, rest) = frame.split_once('#').ok_or("no # between id and data")?;
    if rest.starts_with('#') {
        return Err("CAN FD frame (##): not decoded");
    }
    let extended = match id_hex.len() {
        3 => false,
        8 => true,
        _ => return Err("id is neither 3 (standard) nor 8 (extended) hex digits"),
    };
    let id = u32::from_str_radix(id_hex, 16).map_err(|_| "id is not hex")?;
    if extended && id & CAN_ERR_FLAG != 0 {
        return Err("error frame");
    }
    if rest.starts_with('R') || rest.starts_with('r') {
        return Err("remote frame");
    }
    let id = if extended { id & 0x1FFF_FFFF } else { id };
    if !extended && id > 0x7FF {
        return Err("standard id above 0x7FF");
    }
    // `_` is can-utils' separator for a DLC beyond the payload (DLC 9–15 of 8 bytes).
    let payload = rest.split('_').next().unwrap_or("");
    let bytes = hex_bytes(payload).ok_or("data is not hex bytes")?;
    if bytes.len() > 8 {
        return Err("more than 8 data bytes in a classic frame");
    }
    let mut data = [0u8; 8];
    data[..bytes.len()].copy_from_slice(&bytes);
    Ok(Some((
        iface.to_string(),
        CanFrame {
            stamp_ns,
            id,
            extended,
            dlc: bytes.len() as u8,
            data,
        },
    )))
}

/// Parse a whole log; `interface` keeps only that interface's frames (others are counted).
pub fn parse_candump(text: &str, interface: Option<&str>) -> CandumpLog {
    let mut log = CandumpLog::default();
    for (i, l) in text.lines().enumerate() {
        let line = i + 1;
        let reason = match parse_line(l) {
            Ok(None) => continue,
            Ok(Some((iface, f))) => {
                if interface.is_some_and(|w| w != iface) {
                    "other interface".to_string()
                } else {
                    *log.interfaces.entry(iface).or_default() += 1;
                    log.frames.push(f);
                    continue;
                }
            }
            Err(r) => r.to_string(),
        };
        log.skipped.entry(reason).or_insert((0, line)).0 += 1;
    }
    // candump writes in receive order; merged logs of two interfaces may interleave.
    log.frames.sort_by_key(|f| f.stamp_ns);
    log
}

/// One frame as a `candump -l` line, for writers.
pub fn format_frame(f: &CanFrame, interface: &str) -> String {
    let s = f.stamp_ns.div_euclid(1_000_000_000);
    let us = f.stamp_ns.rem_euclid(1_000_000_000) / 1000;
    let id = if f.extended {
        format!("{:08X}", f.id)
    } else {
        format!("{:03X}", f.id)
    };
    let data: String = f.data[..usize::from(f.dlc.min(8))]
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect();
    format!("({s}.{us:06}) {interface} {id}#{data}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_of_each_kind() {
        let text = "(1533226488.230547) can0 260#08FFFB0000001884\n\
                    (1533226488.230560) can1 18FEF100#0102\n\
                    (1533226488.3) can0 123#R\n\
                    (1533226488.4) can0 123##1DEADBEEF\n\
                    (1533226488.5) can0 20000080#0000000000000000\n\
                    garbage\n\
                    (1533226488.6) can0 123#ABC\n\
                    (1533226488.7) can0 7FF# R\n";
        let log = parse_candump(text, None);
        assert_eq!(log.frames.len(), 3, "{log:?}");
        let f = log.frames[0];
        assert_eq!(f.stamp_ns, 1_533_226_488_230_547_000);
        assert_eq!((f.id, f.extended, f.dlc), (0x260, false, 8));
        assert_eq!(f.data, [0x08, 0xFF, 0xFB, 0, 0, 0, 0x18, 0x84]);
        let x = log.frames[1];
        assert_eq!((x.id, x.extended, x.dlc), (0x18FE_F100, true, 2));
        assert_eq!(log.frames[2].dlc, 0);
        assert_eq!(log.skipped["remote frame"], (1, 3));
        assert_eq!(log.skipped["CAN FD frame (##): not decoded"], (1, 4));
        assert_eq!(log.skipped["error frame"], (1, 5));
        assert_eq!(log.skipped["data is not hex bytes"], (1, 7));
        assert_eq!(log.interfaces["can1"], 1);
        let only0 = parse_candump(text, Some("can0"));
        assert_eq!(only0.frames.len(), 2);
        assert_eq!(only0.skipped["other interface"], (1, 2));
    }

    #[test]
    fn writer_round_trips() {
        let f = CanFrame {
            stamp_ns: 1_704_067_200_020_000_000,
            id: 0x1B0,
            extended: false,
            dlc: 4,
            data: [1, 2, 3, 4, 0, 0, 0, 0],
        };
        let l = format_frame(&f, "can0");
        assert_eq!(l, "(1704067200.020000) can0 1B0#01020304");
        assert_eq!(parse_candump(&l, None).frames, vec![f]);
    }

    #[test]
    fn garbage_never_panics() {
        for t in [
            "(",
            "()",
            "(1.2.3) a b",
            "(1) c 1#",
            "(9999999999999999999) c 123#00",
            "(1.é) c 123#00",
        ] {
            let _ = parse_candump(t, None);
        }
    }

    proptest::proptest! {
        #[test]
        fn any_text_parses_without_panic(s in "\\PC{0,300}") {
            let _ = parse_candump(&s, None);
        }

        #[test]
        fn frames_round_trip(stamp_us in 0i64..4_000_000_000_000_000, id in 0u32..0x800,
                             ext in proptest::bool::ANY, data in proptest::collection::vec(0u8..=255, 0..=8)) {
            let mut d = [0u8; 8];
            d[..data.len()].copy_from_slice(&data);
            let f = CanFrame {
                stamp_ns: stamp_us * 1000,
                id: if ext { id << 10 | 0x155 } else { id },
                extended: ext,
                dlc: data.len() as u8,
                data: d,
            };
            let back = parse_candump(&format_frame(&f, "vcan0"), None);
            proptest::prop_assert_eq!(back.frames, vec![f]);
        }
    }
}
