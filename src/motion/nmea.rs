//! NMEA 0183 logs (gpsd logs, receiver captures, Velodyne position packets) → fixes with σ,
//! headings and ground speeds. Plain text in, values out; no I/O.
//!
//! Sentences are grouped into epochs by their UTC time of day (a receiver sends one burst per
//! epoch: GGA, RMC, GST, HDT, VTG, … with the same time). Per epoch: the position from `GGA`
//! (else `RMC`), σ latitude / σ longitude from `GST`, the heading from `HDT`, speed and course
//! over ground from `RMC` / `VTG`. The date comes from `RMC` (ddmmyy) or `ZDA`, carried to the
//! epochs before and after it across midnight; a log without either needs a configured date.
//! Every line is checked against its `*hh` checksum; lines that fail are counted skips with
//! the first line number, never the end of the log.

use std::collections::BTreeMap;

/// Why an NMEA log as a whole cannot give stamped samples.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NmeaError {
    #[error(
        "{path}: no date: the log has no RMC or ZDA sentence with a date (line 1 to {lines}); \
         set nmea_date in drive.toml"
    )]
    NoDate { path: String, lines: usize },
    #[error("{path}: nmea_date {value:?} is not a date YYYY-MM-DD")]
    BadDate { path: String, value: String },
}

/// One epoch's position with its reported σ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmeaFix {
    /// UTC, ns since the Unix epoch (before any clock offset).
    pub stamp_ns: i64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Ellipsoidal height (GGA altitude + geoid separation), m; NaN from RMC alone.
    pub alt_m: f64,
    /// GST σ latitude and σ longitude, m; None when the epoch has no GST.
    pub sigma_lat_m: Option<f64>,
    pub sigma_lon_m: Option<f64>,
    /// GGA fix quality (1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, …); 1 for RMC alone.
    pub quality: u8,
    /// 1-based line of the epoch's position sentence.
    pub line: usize,
}

/// True heading (HDT), or course over ground (RMC / VTG) when `from_course`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmeaHeading {
    pub stamp_ns: i64,
    /// Clockwise from true north, degrees.
    pub heading_deg: f64,
    pub from_course: bool,
}

/// Speed over ground (RMC knots, or VTG km/h).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmeaSpeed {
    pub stamp_ns: i64,
    pub speed_mps: f64,
}

/// What a log held.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NmeaLog {
    pub fixes: Vec<NmeaFix>,
    /// HDT headings, and course over ground from RMC / VTG (`from_course`), by stamp.
    pub headings: Vec<NmeaHeading>,
    pub speeds: Vec<NmeaSpeed>,
    /// Sentences with a valid checksum, by type without the talker ("GGA" → 29).
    pub sentences: BTreeMap<String, u64>,
    /// Lines not used, by reason → (count, first line).
    pub skipped: BTreeMap<String, (u64, usize)>,
}

/// One parsed line: its time of day and what it said.
#[derive(Debug, Clone, Copy)]
enum Said {
    Gga {
        lat_deg: f64,
        lon_deg: f64,
        alt_m: f64,
        quality: u8,
    },
    Rmc {
        lat_deg: f64,
        lon_deg: f64,
        speed_mps: Option<f64>,
        course_deg: Option<f64>,
    },
    Gst {
        sigma_lat_m: f64,
        sigma_lon_m: f64,
    },
    Hdt {
        heading_deg: f64,
    },
    Vtg {
        speed_mps: Option<f64>,
        course_deg: Option<f64>,
    },
}

#[derive(Debug, Clone, Copy)]
struct Line {
    line: usize,
    /// ms since UTC midnight.
    tod_ms: i64,
    said: Option<Said>,
    /// Days since the Unix epoch, when the sentence carries a date (RMC, ZDA).
    day: Option<i64>,
}

const DAY_MS: i64 = 86_400_000;
const KNOT_MPS: f64 = 1852.0 / 3600.0;

/// Days since 1970-01-01 of a proleptic Gregorian date (Howard Hinnant's `days_from_civil`).
pub fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let m = i64::from(m);
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// (year, month, day) of a day since the Unix epoch (Hinnant's `civil_from_days`).
pub fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

/// `YYYY-MM-DD` → days since the Unix epoch.
pub fn parse_iso_date(s: &str) -> Option<i64> {
    crate::recording::file_drive::ymd(s).map(|(y, m, d)| days_from_civil(y, m, d))
}

/// The payload between `$` and `*` when the checksum matches; Err(reason) otherwise.
pub fn checked_payload(line: &str) -> Result<&str, &'static str> {
    let body = line
        .strip_prefix('$')
        .or_else(|| line.strip_prefix('!'))
        .ok_or("not an NMEA sentence (no leading $)")?;
    let (payload, sum) = body.rsplit_once('*').ok_or("no checksum (*hh)")?;
    let sum = sum.trim_end();
    let want = u8::from_str_radix(sum, 16).map_err(|_| "checksum is not two hex digits")?;
    if sum.len() != 2 {
        return Err("checksum is not two hex digits");
    }
    let got = payload.bytes().fold(0u8, |a, b| a ^ b);
    if got != want {
        return Err("bad checksum");
    }
    Ok(payload)
}

/// The checksum of a sentence payload (between `$` and `*`), for writers.
pub fn checksum(payload: &str) -> u8 {
    payload.bytes().fold(0u8, |a, b| a ^ b)
}

/// hhmmss(.sss) → ms since midnight.
fn time_of_day_ms(f: &str) -> Option<i64> {
    // ASCII digits first: a multi-byte character would put a slice inside it.
    if f.len() < 6 || !f.as_bytes()[..6].is_ascii() {
        return None;
    }
    let h: i64 = f[0..2].parse().ok()?;
    let m: i64 = f[2..4].parse().ok()?;
    let s: f64 = f[4..].parse().ok()?;
    if h > 23 || m > 59 || !(0.0..61.0).contains(&s) {
        return None;
    }
    Some(h * 3_600_000 + m * 60_000 + (s * 1000.0).round() as i64)
}

/// (d)ddmm.mmmm + hemisphere → signed degrees.
fn coord(v: &str, hemi: &str, deg_digits: usize, max_deg: f64) -> Option<f64> {
    let dot = v.find('.').unwrap_or(v.len());
    if dot != deg_digits + 2 || !v.is_ascii() {
        return None;
    }
    let d: f64 = v[..deg_digits].parse().ok()?;
    let m: f64 = v[deg_digits..].parse().ok()?;
    if !(0.0..60.0).contains(&m) {
        return None;
    }
    let x = d + m / 60.0;
    if x > max_deg {
        return None;
    }
    match hemi {
        "N" | "E" => Some(x),
        "S" | "W" => Some(-x),
        _ => None,
    }
}

fn num(f: Option<&&str>) -> Option<f64> {
    f.filter(|s| !s.is_empty())
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|v| v.is_finite())
}

/// One checked payload → (type, line) or Err(reason); unknown types give `said: None`.
fn parse_payload(payload: &str, line_no: usize) -> Result<(String, Option<Line>), String> {
    let f: Vec<&str> = payload.split(',').collect();
    let tag = f[0];
    if !tag.is_ascii() {
        return Err("sentence type is not ASCII".into());
    }
    // Talker (GP, GN, GL, …) then the type; proprietary sentences ($P…) are kept whole.
    let ty = if tag.starts_with('P') || tag.len() < 5 {
        tag.to_string()
    } else {
        tag[tag.len() - 3..].to_string()
    };
    let tod = |i: usize| {
        f.get(i)
            .and_then(|s| time_of_day_ms(s))
            .ok_or_else(|| format!("{ty}: bad time of day"))
    };
    let latlon = |i: usize| -> Result<(f64, f64), String> {
        let g = |k: usize| f.get(k).copied().unwrap_or("");
        match (
            coord(g(i), g(i + 1), 2, 90.0),
            coord(g(i + 2), g(i + 3), 3, 180.0),
        ) {
            (Some(a), Some(b)) => Ok((a, b)),
            _ => Err(format!("{ty}: bad latitude / longitude")),
        }
    };
    let mk = |tod_ms, said, day| {
        Some(Line {
            line: line_no,
            tod_ms,
            said,
            day,
        })
    };
    let out = match ty.as_str() {
        "GGA" => {
            let t = tod(1)?;
            let quality: u8 = f
                .get(6)
                .and_then(|s| s.parse().ok())
                .ok_or("GGA: bad fix quality")?;
            if quality == 0 {
                return Err("GGA: quality 0 (no fix)".into());
            }
            let (lat_deg, lon_deg) = latlon(2)?;
            let alt = num(f.get(9)).ok_or("GGA: no altitude")?;
            let sep = num(f.get(11)).unwrap_or(0.0);
            mk(
                t,
                Some(Said::Gga {
                    lat_deg,
                    lon_deg,
                    alt_m: alt + sep,
                    quality,
                }),
                None,
            )
        }
        "RMC" => {
            let t = tod(1)?;
            let day = f.get(9).and_then(|d| {
                let dd: u32 = d.get(0..2)?.parse().ok()?;
                let mm: u32 = d.get(2..4)?.parse().ok()?;
                let yy: i64 = d.get(4..6)?.parse().ok()?;
                // Two-digit years: 1980–2079 (GPS time starts in 1980).
                let y = if yy >= 80 { 1900 + yy } else { 2000 + yy };
                ((1..=12).contains(&mm) && (1..=31).contains(&dd) && d.len() == 6)
                    .then(|| days_from_civil(y, mm, dd))
            });
            if f.get(2) != Some(&"A") {
                // A void RMC still dates the log.
                return Ok((ty, mk(t, None, day)));
            }
            let (lat_deg, lon_deg) = latlon(3)?;
            mk(
                t,
                Some(Said::Rmc {
                    lat_deg,
                    lon_deg,
                    speed_mps: num(f.get(7)).map(|k| k * KNOT_MPS),
                    course_deg: num(f.get(8)),
                }),
                day,
            )
        }
        "GST" => {
            let t = tod(1)?;
            match (num(f.get(6)), num(f.get(7))) {
                (Some(a), Some(b)) if a >= 0.0 && b >= 0.0 => mk(
                    t,
                    Some(Said::Gst {
                        sigma_lat_m: a,
                        sigma_lon_m: b,
                    }),
                    None,
                ),
                _ => return Err("GST: no σ latitude / longitude".into()),
            }
        }
        "ZDA" => {
            let t = tod(1)?;
            let d: Option<u32> = f.get(2).and_then(|s| s.parse().ok());
            let m: Option<u32> = f.get(3).and_then(|s| s.parse().ok());
            let y: Option<i64> = f.get(4).and_then(|s| s.parse().ok());
            match (y, m, d) {
                // Four-digit years, as NMEA writes them (a longer one would overflow the day count).
                (Some(y), Some(m), Some(d))
                    if (1000..=9999).contains(&y)
                        && (1..=12).contains(&m)
                        && (1..=31).contains(&d) =>
                {
                    mk(t, None, Some(days_from_civil(y, m, d)))
                }
                _ => return Err("ZDA: bad date".into()),
            }
        }
        // HDT and VTG carry no time: they belong to the epoch of the sentence before them.
        "HDT" => match num(f.get(1)) {
            Some(h) if (0.0..=360.0).contains(&h) => {
                mk(-1, Some(Said::Hdt { heading_deg: h }), None)
            }
            _ => return Err("HDT: no heading".into()),
        },
        "VTG" => mk(
            -1,
            Some(Said::Vtg {
                course_deg: num(f.get(1)),
                speed_mps: num(f.get(7)).map(|k| k / 3.6),
            }),
            None,
        ),
        _ => None,
    };
    Ok((ty, out))
}

/// Parse a whole log. `path` names it in errors and skip reasons; `date_days` is the date
/// (days since the epoch) for logs without RMC / ZDA dates.
pub fn parse_nmea(text: &str, path: &str, date_days: Option<i64>) -> Result<NmeaLog, NmeaError> {
    let mut log = NmeaLog::default();
    let mut lines: Vec<Line> = Vec::new();
    let skip = |log: &mut NmeaLog, reason: String, line: usize| {
        let e = log.skipped.entry(reason).or_insert((0, line));
        e.0 += 1;
    };
    let mut last_tod: Option<i64> = None;
    let mut n_lines = 0;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        n_lines = line_no;
        let l = raw.trim();
        // gpsd test logs start with # comments; blank lines carry nothing.
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let payload = match checked_payload(l) {
            Ok(p) => p,
            Err(reason) => {
                skip(&mut log, reason.to_string(), line_no);
                continue;
            }
        };
        match parse_payload(payload, line_no) {
            Ok((ty, parsed)) => {
                *log.sentences.entry(ty).or_default() += 1;
                if let Some(mut p) = parsed {
                    if p.tod_ms < 0 {
                        match last_tod {
                            Some(t) => p.tod_ms = t,
                            None => {
                                skip(
                                    &mut log,
                                    "HDT / VTG before any timed sentence".into(),
                                    line_no,
                                );
                                continue;
                            }
                        }
                    }
                    last_tod = Some(p.tod_ms);
                    lines.push(p);
                }
            }
            Err(reason) => skip(&mut log, reason, line_no),
        }
    }

    // Days: from the first dated sentence forwards and backwards, a jump back in the time of
    // day by more than 12 h being midnight.
    let first_dated = lines.iter().position(|l| l.day.is_some());
    let (k, day0) = match (first_dated, date_days) {
        (Some(k), _) => (k, lines[k].day.unwrap_or(0)),
        (None, Some(d)) => (0, d),
        (None, None) if lines.is_empty() => return Ok(log),
        (None, None) => {
            return Err(NmeaError::NoDate {
                path: path.to_string(),
                lines: n_lines,
            })
        }
    };
    let mut days = vec![day0; lines.len()];
    let mut day = day0;
    for i in k + 1..lines.len() {
        if let Some(d) = lines[i].day {
            day = d;
        } else if lines[i].tod_ms + DAY_MS / 2 < lines[i - 1].tod_ms {
            day = day.saturating_add(1);
        } else if lines[i].tod_ms > lines[i - 1].tod_ms + DAY_MS / 2 {
            day = day.saturating_sub(1);
        }
        days[i] = day;
    }
    day = day0;
    for i in (0..k).rev() {
        if lines[i].tod_ms > lines[i + 1].tod_ms + DAY_MS / 2 {
            day = day.saturating_sub(1);
        } else if lines[i].tod_ms + DAY_MS / 2 < lines[i + 1].tod_ms {
            day = day.saturating_add(1);
        }
        days[i] = day;
    }

    // ns since 1970 of line `i`; None past i64 (before 1678 or after 2262).
    let stamp_of = |i: usize| {
        days[i]
            .checked_mul(DAY_MS)?
            .checked_add(lines[i].tod_ms)?
            .checked_mul(1_000_000)
    };
    // Epochs: consecutive lines with the same stamp.
    let mut i = 0;
    while i < lines.len() {
        let Some(stamp_ns) = stamp_of(i) else {
            skip(
                &mut log,
                "date outside 1678–2262 (ns since 1970 overflow)".into(),
                lines[i].line,
            );
            i += 1;
            continue;
        };
        let mut j = i;
        let (mut gga, mut rmc, mut gst, mut hdt, mut vtg) = (None, None, None, None, None);
        while j < lines.len() && stamp_of(j) == Some(stamp_ns) {
            match lines[j].said {
                Some(s @ Said::Gga { .. }) => gga = Some((s, lines[j].line)),
                Some(s @ Said::Rmc { .. }) => rmc = Some((s, lines[j].line)),
                Some(s @ Said::Gst { .. }) => gst = Some(s),
                Some(s @ Said::Hdt { .. }) => hdt = Some(s),
                Some(s @ Said::Vtg { .. }) => vtg = Some(s),
                None => {}
            }
            j += 1;
        }
        let (sigma_lat_m, sigma_lon_m) = match gst {
            Some(Said::Gst {
                sigma_lat_m,
                sigma_lon_m,
            }) => (Some(sigma_lat_m), Some(sigma_lon_m)),
            _ => (None, None),
        };
        let pos = match (gga, rmc) {
            (
                Some((
                    Said::Gga {
                        lat_deg,
                        lon_deg,
                        alt_m,
                        quality,
                    },
                    line,
                )),
                _,
            ) => Some((lat_deg, lon_deg, alt_m, quality, line)),
            (
                _,
                Some((
                    Said::Rmc {
                        lat_deg, lon_deg, ..
                    },
                    line,
                )),
            ) => Some((lat_deg, lon_deg, f64::NAN, 1, line)),
            _ => None,
        };
        if let Some((lat_deg, lon_deg, alt_m, quality, line)) = pos {
            log.fixes.push(NmeaFix {
                stamp_ns,
                lat_deg,
                lon_deg,
                alt_m,
                sigma_lat_m,
                sigma_lon_m,
                quality,
                line,
            });
        }
        if let Some(Said::Hdt { heading_deg }) = hdt {
            log.headings.push(NmeaHeading {
                stamp_ns,
                heading_deg,
                from_course: false,
            });
        }
        let (speed, course) = match (rmc, vtg) {
            (
                Some((
                    Said::Rmc {
                        speed_mps,
                        course_deg,
                        ..
                    },
                    _,
                )),
                _,
            ) if speed_mps.is_some() => (speed_mps, course_deg),
            (
                _,
                Some(Said::Vtg {
                    speed_mps,
                    course_deg,
                }),
            ) => (speed_mps, course_deg),
            _ => (None, None),
        };
        if let Some(v) = speed {
            log.speeds.push(NmeaSpeed {
                stamp_ns,
                speed_mps: v,
            });
        }
        if let Some(c) = course {
            log.headings.push(NmeaHeading {
                stamp_ns,
                heading_deg: c,
                from_course: true,
            });
        }
        i = j;
    }
    // Logs are in time order; a receiver restart or a concatenated log may not be.
    log.fixes.sort_by_key(|f| f.stamp_ns);
    log.headings.sort_by_key(|h| h.stamp_ns);
    log.speeds.sort_by_key(|s| s.stamp_ns);
    Ok(log)
}

/// `ddmm.mmmmmmm,N` / `dddmm.mmmmmmm,E` fields for writers (7 decimals of minutes: 0.2 mm).
pub fn format_lat_lon(lat_deg: f64, lon_deg: f64) -> String {
    let f = |v: f64, deg_digits: usize, pos: char, neg: char| {
        let a = v.abs();
        let mut d = a.floor();
        let mut m = (a - d) * 60.0;
        // Round first so that 59.99999999 does not print as 60.0000000.
        m = (m * 1e7).round() / 1e7;
        if m >= 60.0 {
            m -= 60.0;
            d += 1.0;
        }
        format!(
            "{:0dw$}{:010.7},{}",
            d as u32,
            m,
            if v < 0.0 { neg } else { pos },
            dw = deg_digits
        )
    };
    format!("{},{}", f(lat_deg, 2, 'N', 'S'), f(lon_deg, 3, 'E', 'W'))
}

/// `$<payload>*hh` for writers.
pub fn sentence(payload: &str) -> String {
    format!("${payload}*{:02X}", checksum(payload))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gpsd_epoch_with_gst_and_date() {
        let text = "# a gpsd log\n\
$GPGGA,213121.000,4404.1295864,N,12118.8685453,W,2,07,1.2,1102.537,M,-20.300,M,,0000*5F\n\
$GPRMC,213121.000,A,4404.1295864,N,12118.8685453,W,000.0,122.7,070416,,,D*72\n\
$GPGST,213121.000,16.1,22.2,10.2,2.0,0.4,0.6,1.4*57\n\
$GPGGA,213122.000,4404.1296266,N,12118.8685655,W,2,08,1.2,1102.396,M,-20.300,M,,0000*51\n\
$GPGGA,213122.000,4404.1296266,N,12118.8685655,W,2,08,1.2,1102.396,M,-20.300,M,,0000*52\n";
        let log = parse_nmea(text, "t.log", None).unwrap();
        assert_eq!(log.fixes.len(), 2);
        let f = log.fixes[0];
        assert!((f.lat_deg - (44.0 + 4.1295864 / 60.0)).abs() < 1e-12);
        assert!((f.lon_deg + (121.0 + 18.8685453 / 60.0)).abs() < 1e-12);
        assert!((f.alt_m - (1102.537 - 20.3)).abs() < 1e-9);
        assert_eq!((f.sigma_lat_m, f.sigma_lon_m), (Some(0.4), Some(0.6)));
        assert_eq!(f.quality, 2);
        // 2016-04-07 21:31:21 UTC.
        assert_eq!(f.stamp_ns, 1_460_064_681_000_000_000);
        assert_eq!(log.fixes[1].sigma_lat_m, None);
        assert_eq!(log.skipped.get("bad checksum"), Some(&(1, 6)));
        assert_eq!(log.sentences.get("GGA"), Some(&2));
    }

    #[test]
    fn midnight_rolls_the_date_and_headings_join_their_epoch() {
        let s = |p: &str| sentence(p);
        let text = [
            s("GPGGA,235959.900,4842.0000000,N,00212.0000000,E,4,12,0.8,100.0,M,0.0,M,,"),
            s("GPHDT,359.500,T"),
            s("GPGGA,000000.000,4842.0000000,N,00212.0000000,E,4,12,0.8,100.0,M,0.0,M,,"),
            s("GPRMC,000000.000,A,4842.0000000,N,00212.0000000,E,10.0,90.0,020124,,,A"),
        ]
        .join("\n");
        let log = parse_nmea(&text, "t", None).unwrap();
        let day = days_from_civil(2024, 1, 2);
        assert_eq!(log.fixes[1].stamp_ns, day * DAY_MS * 1_000_000);
        assert_eq!(log.fixes[0].stamp_ns, (day * DAY_MS - 100) * 1_000_000);
        assert_eq!(log.headings[0].heading_deg, 359.5);
        assert_eq!(log.headings[0].stamp_ns, log.fixes[0].stamp_ns);
        assert!(log.headings[1].from_course);
        assert!((log.speeds[0].speed_mps - 10.0 * KNOT_MPS).abs() < 1e-12);
    }

    #[test]
    fn no_date_is_an_error_naming_the_file_unless_configured() {
        let text = sentence("GPGGA,120000.00,4842.0,N,00212.0,E,1,8,1.0,100.0,M,0.0,M,,");
        let e = parse_nmea(&text, "gnss.nmea", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("gnss.nmea") && e.contains("nmea_date"), "{e}");
        let log = parse_nmea(&text, "gnss.nmea", parse_iso_date("2024-01-01")).unwrap();
        assert_eq!(
            log.fixes[0].stamp_ns,
            (1_704_067_200 + 12 * 3600) * 1_000_000_000
        );
    }

    #[test]
    fn civil_dates_round_trip() {
        for d in [-719_468, -1, 0, 19_723, 19_724, 60_000] {
            let (y, m, dd) = civil_from_days(d);
            assert_eq!(days_from_civil(y, m, dd), d);
        }
        assert_eq!(civil_from_days(19_723), (2024, 1, 1));
    }

    #[test]
    fn writer_round_trips_at_its_precision() {
        for (lat, lon) in [(48.7, 2.2), (-45.877591, 170.500124), (0.00001, -0.9999999)] {
            let p = format!(
                "GPGGA,101010.100,{},1,8,1.0,100.0,M,0.0,M,,",
                format_lat_lon(lat, lon)
            );
            let log = parse_nmea(&sentence(&p), "t", Some(0)).unwrap();
            let f = log.fixes[0];
            assert!((f.lat_deg - lat).abs() < 1e-9, "{p}");
            assert!((f.lon_deg - lon).abs() < 1e-9, "{p}");
        }
    }

    #[test]
    fn garbage_is_counted_never_a_panic() {
        for t in [
            "$",
            "$*",
            "$GPGGA*00",
            "$GPGGA,1*3A",
            "\u{e9}\u{e9}*zz",
            "$GPHDT,abc*00",
        ] {
            let _ = parse_nmea(t, "t", Some(0)).unwrap();
        }
        let bad = sentence("GPGGA,12345,4842.0,N,00212.0,E,1,8,1.0,100.0,M,0.0,M,,");
        let log = parse_nmea(&bad, "t", Some(0)).unwrap();
        assert_eq!(log.skipped.get("GGA: bad time of day"), Some(&(1, 1)));
    }

    proptest::proptest! {
        #[test]
        fn any_text_parses_without_panic(s in "\\PC{0,300}") {
            let _ = parse_nmea(&s, "p", Some(0));
        }

        /// Checksummed sentences of the known types with arbitrary fields: never a panic,
        /// and every fix has finite coordinates in range.
        #[test]
        fn checksummed_garbage_gives_sane_fixes(
            lines in proptest::collection::vec(
                ("(GP|GN)(GGA|RMC|GST|HDT|VTG|ZDA)", "[0-9.,NSEWAVT-]{0,70}"), 0..12)
        ) {
            let text: Vec<String> =
                lines.iter().map(|(t, f)| sentence(&format!("{t},{f}"))).collect();
            if let Ok(log) = parse_nmea(&text.join("\n"), "p", Some(0)) {
                for f in log.fixes {
                    proptest::prop_assert!(f.lat_deg.abs() <= 90.0 && f.lon_deg.abs() <= 180.0);
                }
            }
        }
    }
}
