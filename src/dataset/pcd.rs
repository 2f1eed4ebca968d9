//! PCD (Point Cloud Library format v0.7): a binary writer for decoded scans and a reader for
//! `ascii`, `binary` and `binary_compressed` (LZF, fields stored one after another) files with
//! any fields, used for reference clouds and `labeler ground`.

use std::io::{self, Write};
use std::path::Path;

use super::write_atomic;

/// One point as written by [`write_scan_pcd`]: the fields of the ROS `velodyne_pointcloud`
/// XYZIRT cloud, so PCL, Open3D, CloudCompare and ROS tools read it as they read driver output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcdPoint {
    /// Sensor frame (REP 103: x forward, y left, z up), metres.
    pub x: f32,
    pub y: f32,
    pub z: f32,
    /// Calibrated reflectivity, 0–255.
    pub intensity: f32,
    /// Row of the range image (0 = highest laser).
    pub ring: u16,
    /// Seconds since the start of the scan.
    pub time: f32,
}

const SCAN_HEADER_FIELDS: &str = "FIELDS x y z intensity ring time\nSIZE 4 4 4 4 2 4\n\
TYPE F F F F U F\nCOUNT 1 1 1 1 1 1\n";

/// Write `points` as an unorganised binary PCD (`HEIGHT 1`), atomically.
pub fn write_scan_pcd(path: &Path, points: &[PcdPoint]) -> io::Result<()> {
    write_atomic(path, |w| {
        write!(
            w,
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n{SCAN_HEADER_FIELDS}\
WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n",
            n = points.len()
        )?;
        let mut buf = Vec::with_capacity(points.len() * 22);
        for p in points {
            buf.extend_from_slice(&p.x.to_le_bytes());
            buf.extend_from_slice(&p.y.to_le_bytes());
            buf.extend_from_slice(&p.z.to_le_bytes());
            buf.extend_from_slice(&p.intensity.to_le_bytes());
            buf.extend_from_slice(&p.ring.to_le_bytes());
            buf.extend_from_slice(&p.time.to_le_bytes());
        }
        w.write_all(&buf)
    })
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PcdError {
    #[error("PCD header line {line}: {message}")]
    Header { line: usize, message: String },
    #[error("PCD data is {found} bytes, the header promises {expected} ({points} points of {stride} bytes)")]
    ShortData {
        found: usize,
        expected: usize,
        points: usize,
        stride: usize,
    },
    #[error("PCD point {point}, field {field}: cannot parse {text:?} as a number")]
    AsciiValue {
        point: usize,
        field: String,
        text: String,
    },
    #[error("PCD binary_compressed data: {0}")]
    Compressed(String),
    #[error("PCD DATA {0} is not supported (use ascii, binary or binary_compressed; pcl_convert_pcd_ascii_binary converts)")]
    UnsupportedData(String),
}

/// A field of a PCD file.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdField {
    pub name: String,
    /// Bytes per element: 1, 2, 4 or 8.
    pub size: usize,
    /// 'F' float, 'U' unsigned, 'I' signed.
    pub kind: char,
    pub count: usize,
}

/// A PCD cloud read into memory: every field's elements as f64, row-major
/// (`values[point * stride + column]`, one column per field element).
#[derive(Debug, Clone)]
pub struct PcdCloud {
    pub fields: Vec<PcdField>,
    pub width: usize,
    pub height: usize,
    pub values: Vec<f64>,
}

impl PcdCloud {
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn columns(&self) -> usize {
        self.fields.iter().map(|f| f.count).sum()
    }

    /// The first element of field `name` for every point, or None when the file lacks it.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let mut offset = 0;
        for f in &self.fields {
            if f.name == name {
                let stride = self.columns();
                return Some(
                    (0..self.len())
                        .map(|i| self.values[i * stride + offset])
                        .collect(),
                );
            }
            offset += f.count;
        }
        None
    }
}

/// Parse a PCD file's bytes.
pub fn read_pcd(bytes: &[u8]) -> Result<PcdCloud, PcdError> {
    let mut fields: Vec<PcdField> = Vec::new();
    let mut names: Vec<String> = Vec::new();
    let mut sizes: Vec<usize> = Vec::new();
    let mut kinds: Vec<char> = Vec::new();
    let mut counts: Vec<usize> = Vec::new();
    let (mut width, mut height, mut points) = (None, None, None);
    let mut pos = 0;
    let mut line_no = 0;
    let data_kind = loop {
        line_no += 1;
        let rest = &bytes[pos..];
        let end = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| PcdError::Header {
                line: line_no,
                message: "header ends before a DATA line".into(),
            })?;
        let line = String::from_utf8_lossy(&rest[..end]).trim().to_string();
        pos += end + 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut words = line.split_whitespace();
        let key = words.next().unwrap_or_default().to_ascii_uppercase();
        let vals: Vec<&str> = words.collect();
        let bad = |m: String| PcdError::Header {
            line: line_no,
            message: m,
        };
        let parse_usize = |v: &str| {
            v.parse::<usize>()
                .map_err(|_| bad(format!("{key}: {v:?} is not a count")))
        };
        match key.as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" => names = vals.iter().map(|s| s.to_string()).collect(),
            "SIZE" => {
                sizes = vals
                    .iter()
                    .map(|v| parse_usize(v))
                    .collect::<Result<_, _>>()?
            }
            "TYPE" => {
                kinds = vals
                    .iter()
                    .map(|v| match *v {
                        "F" | "U" | "I" => Ok(v.chars().next().unwrap_or('F')),
                        other => Err(bad(format!("TYPE {other:?} is not F, U or I"))),
                    })
                    .collect::<Result<_, _>>()?
            }
            "COUNT" => {
                counts = vals
                    .iter()
                    .map(|v| parse_usize(v))
                    .collect::<Result<_, _>>()?
            }
            "WIDTH" => width = Some(parse_usize(vals.first().copied().unwrap_or(""))?),
            "HEIGHT" => height = Some(parse_usize(vals.first().copied().unwrap_or(""))?),
            "POINTS" => points = Some(parse_usize(vals.first().copied().unwrap_or(""))?),
            "DATA" => {
                break vals
                    .first()
                    .map(|s| s.to_ascii_lowercase())
                    .unwrap_or_default()
            }
            other => return Err(bad(format!("unknown header key {other:?}"))),
        }
    };
    if counts.is_empty() {
        counts = vec![1; names.len()];
    }
    if names.is_empty()
        || sizes.len() != names.len()
        || kinds.len() != names.len()
        || counts.len() != names.len()
    {
        return Err(PcdError::Header {
            line: line_no,
            message: format!(
                "FIELDS/SIZE/TYPE/COUNT disagree: {} names, {} sizes, {} types, {} counts",
                names.len(),
                sizes.len(),
                kinds.len(),
                counts.len()
            ),
        });
    }
    for i in 0..names.len() {
        let ok = matches!(
            (kinds[i], sizes[i]),
            ('F', 4 | 8) | ('U' | 'I', 1 | 2 | 4 | 8)
        );
        if !ok {
            return Err(PcdError::Header {
                line: line_no,
                message: format!(
                    "field {}: TYPE {} with SIZE {} is not valid",
                    names[i], kinds[i], sizes[i]
                ),
            });
        }
        fields.push(PcdField {
            name: names[i].clone(),
            size: sizes[i],
            kind: kinds[i],
            count: counts[i],
        });
    }
    let width = width.unwrap_or(0);
    let height = height.unwrap_or(1);
    let too_big = |what: String| PcdError::Header {
        line: line_no,
        message: format!("{what} does not fit in memory"),
    };
    let cells = width
        .checked_mul(height)
        .ok_or_else(|| too_big(format!("WIDTH {width} × HEIGHT {height}")))?;
    let n = points.unwrap_or(cells);
    if n != cells {
        return Err(PcdError::Header {
            line: line_no,
            message: format!("POINTS {n} != WIDTH {width} × HEIGHT {height}"),
        });
    }
    let columns = fields
        .iter()
        .try_fold(0usize, |a, f| a.checked_add(f.count))
        .ok_or_else(|| too_big("COUNT".into()))?;
    let stride = fields
        .iter()
        .try_fold(0usize, |a, f| a.checked_add(f.size.checked_mul(f.count)?))
        .ok_or_else(|| too_big("SIZE × COUNT".into()))?;
    if stride == 0 {
        return Err(PcdError::Header {
            line: line_no,
            message: "every field has COUNT 0: a point has no bytes".into(),
        });
    }
    let expected = n.checked_mul(stride).ok_or_else(|| PcdError::Header {
        line: line_no,
        message: format!("{n} points of {stride} bytes do not fit in memory"),
    })?;
    let data = &bytes[pos..];
    let mut values = Vec::new();
    match data_kind.as_str() {
        "binary" => {
            if data.len() < expected {
                return Err(PcdError::ShortData {
                    found: data.len(),
                    expected,
                    points: n,
                    stride,
                });
            }
            values.reserve_exact(n * columns);
            for chunk in data[..expected].chunks_exact(stride) {
                let mut off = 0;
                for f in &fields {
                    for _ in 0..f.count {
                        values.push(decode_le(&chunk[off..off + f.size], f.kind));
                        off += f.size;
                    }
                }
            }
        }
        "binary_compressed" => {
            let raw = lzf_block(data, n, stride, expected)?;
            values.reserve_exact(n * columns);
            // Field-major: each field's values for every point, then the next field's.
            let mut starts = Vec::with_capacity(fields.len());
            let mut at = 0;
            for f in &fields {
                starts.push(at);
                at += n * f.size * f.count;
            }
            for point in 0..n {
                for (f, start) in fields.iter().zip(&starts) {
                    let first = start + point * f.size * f.count;
                    for c in 0..f.count {
                        let b = first + c * f.size;
                        values.push(decode_le(&raw[b..b + f.size], f.kind));
                    }
                }
            }
        }
        "ascii" => {
            values.reserve(n.saturating_mul(columns).min(data.len()));
            let text = String::from_utf8_lossy(data);
            let mut tokens = text.split_whitespace();
            for point in 0..n {
                for f in &fields {
                    for _ in 0..f.count {
                        let t = tokens.next().unwrap_or("");
                        let v = t.parse::<f64>().map_err(|_| PcdError::AsciiValue {
                            point,
                            field: f.name.clone(),
                            text: t.to_string(),
                        })?;
                        values.push(v);
                    }
                }
            }
        }
        other => return Err(PcdError::UnsupportedData(other.to_string())),
    }
    Ok(PcdCloud {
        fields,
        width,
        height,
        values,
    })
}

/// The data of a `binary_compressed` PCD: u32 compressed size, u32 uncompressed size (both
/// little-endian), then one raw LZF block that must expand to `expected` = `n × stride` bytes.
fn lzf_block(data: &[u8], n: usize, stride: usize, expected: usize) -> Result<Vec<u8>, PcdError> {
    let bad = |m: String| PcdError::Compressed(m);
    let (Some(c), Some(u)) = (data.get(0..4), data.get(4..8)) else {
        return Err(bad(format!(
            "{} bytes, shorter than its 8-byte size header",
            data.len()
        )));
    };
    let compressed = u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as usize;
    let uncompressed = u32::from_le_bytes([u[0], u[1], u[2], u[3]]) as usize;
    if uncompressed != expected {
        return Err(bad(format!(
            "uncompressed size {uncompressed} bytes, the header promises {expected} \
             ({n} points of {stride} bytes)"
        )));
    }
    let Some(block) = data.get(8..8 + compressed) else {
        return Err(bad(format!(
            "compressed size {compressed} bytes, but {} follow the size header",
            data.len() - 8
        )));
    };
    if expected == 0 {
        return Ok(Vec::new());
    }
    // An LZF token of 3 bytes expands to at most 264: a larger claim is corrupt, and is
    // refused before its buffer is allocated.
    if expected / 88 > compressed {
        return Err(bad(format!(
            "{compressed} compressed bytes cannot expand to {expected}"
        )));
    }
    let mut raw = vec![0u8; expected];
    match lzf_rust::decompress(block, &mut raw) {
        Ok(m) if m == expected => Ok(raw),
        Ok(m) => Err(bad(format!(
            "the LZF block expands to {m} bytes, not {expected}"
        ))),
        Err(e) => Err(bad(format!("corrupt LZF block: {e}"))),
    }
}

fn decode_le(b: &[u8], kind: char) -> f64 {
    match (kind, b.len()) {
        ('F', 4) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        ('F', 8) => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        ('U', 1) => b[0] as f64,
        ('I', 1) => b[0] as i8 as f64,
        ('U', 2) => u16::from_le_bytes([b[0], b[1]]) as f64,
        ('I', 2) => i16::from_le_bytes([b[0], b[1]]) as f64,
        ('U', 4) => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        ('I', 4) => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        ('U', 8) => u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f64,
        _ => i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_scan_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("000000.pcd");
        let pts = vec![
            PcdPoint {
                x: 1.5,
                y: -2.25,
                z: 0.125,
                intensity: 77.0,
                ring: 31,
                time: 0.0995,
            },
            PcdPoint {
                x: -3.0,
                y: 4.0,
                z: -1.0,
                intensity: 0.0,
                ring: 0,
                time: 0.0,
            },
        ];
        write_scan_pcd(&path, &pts).unwrap();
        let cloud = read_pcd(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(cloud.len(), 2);
        assert_eq!(cloud.column("x").unwrap(), vec![1.5, -3.0]);
        assert_eq!(cloud.column("ring").unwrap(), vec![31.0, 0.0]);
        assert!((cloud.column("time").unwrap()[0] - 0.0995).abs() < 1e-7);
    }

    #[test]
    fn ascii_and_errors() {
        let text = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n";
        let cloud = read_pcd(text).unwrap();
        assert_eq!(cloud.column("z").unwrap(), vec![3.0, 6.0]);

        let short = b"FIELDS x\nSIZE 4\nTYPE F\nWIDTH 3\nHEIGHT 1\nDATA binary\n\0\0\0\0";
        let err = read_pcd(short).unwrap_err();
        assert!(err.to_string().contains("4 bytes"), "{err}");

        let bad = b"FIELDS x\nSIZE 4\nTYPE F\nWIDTH 1\nDATA ascii\nabc\n";
        assert!(read_pcd(bad).unwrap_err().to_string().contains("abc"));

        let other = b"FIELDS x\nSIZE 4\nTYPE F\nWIDTH 1\nDATA zstd\n";
        assert!(matches!(read_pcd(other), Err(PcdError::UnsupportedData(_))));
    }

    /// An LZF block of literal runs only (control byte n − 1, then n ≤ 32 bytes): valid LZF
    /// that needs no compressor.
    fn lzf_literals(raw: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        for run in raw.chunks(32) {
            out.push(run.len() as u8 - 1);
            out.extend_from_slice(run);
        }
        out
    }

    fn compressed_pcd(header: &str, data: &[u8]) -> Vec<u8> {
        let mut bytes = header.as_bytes().to_vec();
        bytes.extend_from_slice(data);
        bytes
    }

    fn sized(block: &[u8], uncompressed: usize) -> Vec<u8> {
        let mut d = (block.len() as u32).to_le_bytes().to_vec();
        d.extend((uncompressed as u32).to_le_bytes());
        d.extend_from_slice(block);
        d
    }

    #[test]
    fn binary_compressed_fields_are_stored_one_after_another() {
        // Two points; fields a (U1), n (F4 × 3), b (I2), laid out as PCL writes them: every
        // point's a, then every point's three n, then every point's b.
        let header = "VERSION 0.7\nFIELDS a n b\nSIZE 1 4 2\nTYPE U F I\nCOUNT 1 3 1\n\
                      WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary_compressed\n";
        let mut raw = vec![7u8, 9];
        for v in [1.5f32, -2.0, 3.25, 4.0, 5.5, -6.75] {
            raw.extend(v.to_le_bytes());
        }
        for v in [-300i16, 12] {
            raw.extend(v.to_le_bytes());
        }
        let cloud = read_pcd(&compressed_pcd(header, &sized(&lzf_literals(&raw), 30))).unwrap();
        assert_eq!(
            cloud.values,
            [7.0, 1.5, -2.0, 3.25, -300.0, 9.0, 4.0, 5.5, -6.75, 12.0]
        );
        // A back reference (length 3 + 2 = 5, distance 1) repeats the last byte.
        let header1 = "FIELDS a\nSIZE 1\nTYPE U\nWIDTH 7\nHEIGHT 1\nDATA binary_compressed\n";
        let block = [1u8, 4, 5, (3 << 5), 0];
        let cloud = read_pcd(&compressed_pcd(header1, &sized(&block, 7))).unwrap();
        assert_eq!(cloud.values, [4.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]);

        // Errors name what is wrong, and none panics.
        let err = |data: &[u8]| {
            read_pcd(&compressed_pcd(header, data))
                .unwrap_err()
                .to_string()
        };
        let good = lzf_literals(&raw);
        assert!(err(&[1, 2, 3]).contains("shorter than its 8-byte size header"));
        assert!(
            err(&sized(&good, 31)).contains("uncompressed size 31 bytes"),
            "{}",
            err(&sized(&good, 31))
        );
        let mut cut = sized(&good, 30);
        cut.truncate(cut.len() - 1);
        assert!(err(&cut).contains("but 30 follow"), "{}", err(&cut));
        // A reference before the start of the output.
        let far = [0u8, 7, (1 << 5) | 0x1f, 0xff];
        let e = err(&sized(&far, 30));
        assert!(
            e.contains("corrupt LZF block") || e.contains("expands to"),
            "{e}"
        );
        // Too little data to hold what the header promises: refused before allocating.
        let huge = "FIELDS a\nSIZE 4\nTYPE F\nWIDTH 100000000\nHEIGHT 1\nDATA binary_compressed\n";
        let e = read_pcd(&compressed_pcd(huge, &sized(&[0, 0], 400_000_000))).unwrap_err();
        assert!(e.to_string().contains("cannot expand"), "{e}");
        // POINTS × stride that overflows is a header error.
        let over = format!(
            "FIELDS a\nSIZE 8\nTYPE F\nWIDTH {}\nHEIGHT 1\nDATA binary\n",
            usize::MAX / 2
        );
        assert!(read_pcd(over.as_bytes())
            .unwrap_err()
            .to_string()
            .contains("do not fit"));
    }

    #[test]
    fn real_reference_cloud_parses() {
        // The real-data folder: $LABELER_REAL_DATA, else the workspace's beside the crate.
        let dir = std::env::var_os("LABELER_REAL_DATA").map_or_else(
            || Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/real"),
            std::path::PathBuf::from,
        );
        let path = dir.join("velodyne/nebula_vlp16_dual_reference.pcd");
        let Ok(bytes) = std::fs::read(&path) else {
            eprintln!("skipped: {} is absent", path.display());
            return;
        };
        let cloud = read_pcd(&bytes).unwrap();
        assert_eq!(cloud.len(), 14831);
        let d = cloud.column("distance").unwrap();
        let (x, y, z) = (
            cloud.column("x").unwrap(),
            cloud.column("y").unwrap(),
            cloud.column("z").unwrap(),
        );
        // The stored distance must equal the norm of the stored xyz: checks field offsets.
        for i in (0..cloud.len()).step_by(97) {
            let r = (x[i] * x[i] + y[i] * y[i] + z[i] * z[i]).sqrt();
            assert!(
                (r - d[i]).abs() < 1e-3,
                "point {i}: |xyz| {r} vs distance {}",
                d[i]
            );
        }
    }
}
