//! CAN signals from a DBC file (can-dbc parses; extraction here honours start bit, size, byte
//! order, sign, factor, offset and the unit string).

use std::path::Path;

use super::MotionError;

/// One signal ready to decode from a frame payload.
#[derive(Debug, Clone, PartialEq)]
pub struct CanSignal {
    pub message: String,
    pub signal: String,
    /// 11-bit standard id, or 29-bit extended id.
    pub id: u32,
    pub extended: bool,
    pub start_bit: u32,
    pub size: u32,
    pub little_endian: bool,
    pub signed: bool,
    pub factor: f64,
    pub offset: f64,
    /// Factor from the DBC unit to SI (m/s for speeds, rad/s for rates).
    pub to_si: f64,
}

/// Which physical quantity a signal carries (selects the accepted units).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Quantity {
    Speed,
    YawRate,
}

pub(crate) fn parse_dbc(path: &Path) -> Result<can_dbc::Dbc, MotionError> {
    let shown = path.display().to_string();
    let raw = std::fs::read(path).map_err(|source| MotionError::DbcRead {
        path: shown.clone(),
        source,
    })?;
    // DBC files are often cp1252; a lossy decode keeps the ASCII grammar intact.
    let text = String::from_utf8_lossy(&raw);
    match can_dbc::Dbc::try_from(text.as_ref()) {
        Ok(db) => Ok(db),
        Err(full) => {
            // Generated DBCs (opendbc's are concatenated parts) often hold a statement the
            // grammar refuses (a `CM` without `_`, a second VERSION). Decoding needs only the
            // messages and their signals: read those alone and say what was dropped.
            let first = full.to_string();
            let at = first
                .lines()
                .find_map(|l| l.trim().strip_prefix("--> "))
                .unwrap_or("?")
                .to_string();
            let reduced = messages_only(&text);
            match can_dbc::Dbc::try_from(reduced.as_str()) {
                Ok(db) => {
                    log::warn!(
                        "DBC {shown}: not valid DBC at {at} (line:column); read its BO_ / SG_ \
                         statements only (comments, attributes and value tables dropped)"
                    );
                    Ok(db)
                }
                Err(_) => Err(MotionError::DbcParse {
                    path: shown,
                    message: first,
                }),
            }
        }
    }
}

/// The `BO_` and `SG_` lines of a DBC under a minimal header.
fn messages_only(text: &str) -> String {
    let mut out = String::from("VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_:\n\n");
    for l in text.lines() {
        let t = l.trim();
        if t.starts_with("BO_ ") {
            out.push('\n');
            out.push_str(t);
            out.push('\n');
        } else if t.starts_with("SG_ ") {
            out.push(' ');
            out.push_str(t);
            out.push('\n');
        }
    }
    out
}

/// Look a configured signal up; `keys` name the config keys of message and signal for errors.
pub(crate) fn find_signal(
    dbc: &can_dbc::Dbc,
    path: &Path,
    message: &str,
    signal: &str,
    keys: (&'static str, &'static str),
    quantity: Quantity,
    unit_override: Option<&str>,
) -> Result<CanSignal, MotionError> {
    let shown = path.display().to_string();
    let Some(msg) = dbc.messages.iter().find(|m| m.name == message) else {
        return Err(MotionError::DbcNoMessage {
            path: shown,
            message: message.to_string(),
            key: keys.0,
            available: list(dbc.messages.iter().map(|m| m.name.as_str())),
        });
    };
    let Some(sig) = msg.signals.iter().find(|s| s.name == signal) else {
        return Err(MotionError::DbcNoSignal {
            path: shown,
            message: message.to_string(),
            signal: signal.to_string(),
            key: keys.1,
            available: list(msg.signals.iter().map(|s| s.name.as_str())),
        });
    };
    let bad = |problem: String| MotionError::DbcSignal {
        path: shown.clone(),
        message: message.to_string(),
        signal: signal.to_string(),
        problem,
    };
    if sig.size == 0 || sig.size > 64 || sig.start_bit >= 64 {
        return Err(bad(format!(
            "start bit {} size {}: only signals inside 8 bytes are supported",
            sig.start_bit, sig.size
        )));
    }
    // Many DBCs leave units empty ("" for Toyota's KINEMATICS.YAW_RATE): the config names it.
    let unit = unit_override
        .unwrap_or(&sig.unit)
        .trim()
        .to_ascii_lowercase();
    let to_si = match (quantity, unit.as_str()) {
        (Quantity::Speed, "km/h" | "kph" | "kmh" | "km/hr") => 1.0 / 3.6,
        (Quantity::Speed, "m/s" | "mps") => 1.0,
        (Quantity::Speed, "mph") => 0.44704,
        (Quantity::YawRate, "deg/s" | "deg/sec" | "°/s" | "degree/s" | "dps") => 1f64.to_radians(),
        (Quantity::YawRate, "rad/s" | "rps") => 1.0,
        _ => {
            return Err(bad(format!(
                "unit {:?} is not a {} unit (expected {}; [motion] {} sets it)",
                unit_override.unwrap_or(&sig.unit),
                if quantity == Quantity::Speed {
                    "speed"
                } else {
                    "yaw-rate"
                },
                if quantity == Quantity::Speed {
                    "km/h, m/s or mph"
                } else {
                    "deg/s or rad/s"
                },
                if quantity == Quantity::Speed {
                    "can_speed_unit"
                } else {
                    "can_yaw_rate_unit"
                }
            )))
        }
    };
    let (id, extended) = match msg.id {
        can_dbc::MessageId::Standard(id) => (u32::from(id), false),
        can_dbc::MessageId::Extended(id) => (id, true),
    };
    Ok(CanSignal {
        message: message.to_string(),
        signal: signal.to_string(),
        id,
        extended,
        start_bit: sig.start_bit as u32,
        size: sig.size as u32,
        little_endian: matches!(sig.byte_order, can_dbc::ByteOrder::LittleEndian),
        signed: matches!(sig.value_type, can_dbc::ValueType::Signed),
        factor: sig.factor,
        offset: sig.offset,
        to_si,
    })
}

fn list<'a>(names: impl Iterator<Item = &'a str>) -> String {
    let v: Vec<&str> = names.collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

impl CanSignal {
    /// Does a frame with this id carry the signal?
    pub fn matches(&self, id: u32, extended: bool) -> bool {
        self.id == id && self.extended == extended
    }

    /// Physical value in SI units; None when the payload (of `dlc` bytes) is too short.
    pub fn decode(&self, data: &[u8; 8], dlc: u8) -> Option<f64> {
        let (lo_bit, hi_bit, raw) = if self.little_endian {
            // Intel: start bit is the LSB, bits numbered LSB-first through the bytes.
            let v = u64::from_le_bytes(*data);
            let shifted = v >> self.start_bit;
            (self.start_bit, self.start_bit + self.size - 1, shifted)
        } else {
            // Motorola: start bit is the MSB in the DBC's sawtooth numbering; in the
            // big-endian u64 that bit sits at index `msb` from the left.
            let msb = 8 * (self.start_bit / 8) + (7 - self.start_bit % 8);
            let end = msb + self.size; // exclusive, from the left
            if end > 64 {
                return None;
            }
            let v = u64::from_be_bytes(*data);
            (msb, end - 1, v >> (64 - end))
        };
        // Both orders: the highest byte touched must be inside the frame.
        let last_byte = hi_bit / 8;
        if lo_bit >= 64 || hi_bit >= 64 || last_byte >= u32::from(dlc.min(8)) {
            return None;
        }
        let mask = if self.size == 64 {
            u64::MAX
        } else {
            (1u64 << self.size) - 1
        };
        let raw = raw & mask;
        let value = if self.signed && self.size < 64 && raw >> (self.size - 1) & 1 == 1 {
            (raw | !mask) as i64 as f64
        } else if self.signed {
            raw as i64 as f64
        } else {
            raw as f64
        };
        Some((value * self.factor + self.offset) * self.to_si)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sig(start: u32, size: u32, le: bool, signed: bool) -> CanSignal {
        CanSignal {
            message: "M".into(),
            signal: "S".into(),
            id: 1,
            extended: false,
            start_bit: start,
            size,
            little_endian: le,
            signed,
            factor: 1.0,
            offset: 0.0,
            to_si: 1.0,
        }
    }

    #[test]
    fn intel_and_motorola_extraction_by_hand() {
        // Intel 16 bits at bit 16: bytes 2..4 little endian.
        let d = [0, 0, 0x34, 0x12, 0, 0, 0, 0];
        assert_eq!(sig(16, 16, true, false).decode(&d, 8), Some(4660.0));
        // Motorola 16 bits with MSB at bit 7 (byte 0's top bit): bytes 0..2 big endian.
        let d = [0x12, 0x34, 0, 0, 0, 0, 0, 0];
        assert_eq!(sig(7, 16, false, false).decode(&d, 8), Some(4660.0));
        // Motorola 4 bits with MSB at bit 5: bits 5..2 of byte 0.
        let d = [0b0011_1100, 0, 0, 0, 0, 0, 0, 0];
        assert_eq!(sig(5, 4, false, false).decode(&d, 8), Some(15.0));
        // Signed Intel −2 in 12 bits at bit 4.
        let raw: u64 = (0xFFE) << 4;
        let d = raw.to_le_bytes();
        assert_eq!(sig(4, 12, true, true).decode(&d, 8), Some(-2.0));
        // Frame too short for the signal.
        assert_eq!(sig(16, 16, true, false).decode(&[0; 8], 3), None);
    }

    #[test]
    fn simulator_dbc_decodes_simulator_frames() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.dbc");
        std::fs::write(&p, crate::sim::output::DBC).unwrap();
        let dbc = parse_dbc(&p).unwrap();
        let keys = ("a", "b");
        let v = find_signal(
            &dbc,
            &p,
            "YAW_RATE",
            "VEHICLE_SPEED",
            keys,
            Quantity::Speed,
            None,
        )
        .unwrap();
        let w = find_signal(
            &dbc,
            &p,
            "YAW_RATE",
            "YAW_RATE",
            keys,
            Quantity::YawRate,
            None,
        )
        .unwrap();
        let frame = crate::sim::output::yaw_rate_frame(-0.3, 12.5);
        assert!((v.decode(&frame, 4).unwrap() - 12.5).abs() < 0.01 / 3.6);
        assert!((w.decode(&frame, 4).unwrap() + 0.3).abs() < 0.01f64.to_radians());
        let e = find_signal(&dbc, &p, "YAW_RATE", "NOPE", keys, Quantity::Speed, None).unwrap_err();
        let s = e.to_string();
        assert!(
            s.contains("s.dbc") && s.contains("NOPE") && s.contains("VEHICLE_SPEED"),
            "{s}"
        );
        let e = find_signal(
            &dbc,
            &p,
            "YAW_RATE",
            "YAW_RATE",
            keys,
            Quantity::Speed,
            None,
        )
        .unwrap_err();
        assert!(e.to_string().contains("deg/s"), "{e}");
    }
}
