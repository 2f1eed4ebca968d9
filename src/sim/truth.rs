//! Reader of the simulator truth files (schemas/truth.md) and a matcher from decoded points to
//! their truth echoes.

use std::fs::File;
use std::ops::Range;
use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::types::{
    Float32Type, Float64Type, Int16Type, Int32Type, Int64Type, Int8Type, UInt16Type, UInt32Type,
    UInt64Type, UInt8Type,
};
use arrow_array::{Array, ArrowPrimitiveType, PrimitiveArray, RecordBatch};
use arrow_schema::DataType;
use parquet::arrow::arrow_reader::{ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder};

use super::output::SCAN_FLOAT_COLUMNS;
use crate::sensor::velodyne::{Point, RETURN_LAST, RETURN_STRONGEST};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TruthError {
    #[error("{path}")]
    Open {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a readable Parquet file: {message}")]
    Parquet { path: String, message: String },
    #[error("{path}: record batch {batch}: column {column:?} missing or not {expected}")]
    Column {
        path: String,
        batch: usize,
        column: &'static str,
        expected: &'static str,
    },
    #[error("{path}: row {row}: scan {found} after scan {previous} (rows must be in scan order)")]
    Order {
        path: String,
        row: usize,
        previous: u32,
        found: u32,
    },
}

/// One truth echo (a row of `*.truth_points.parquet`; map frame, see schemas/truth.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthPoint {
    pub scan: u32,
    pub laser: u8,
    /// 0 single-return mode; dual mode: 1 last, 2 strongest.
    pub return_kind: u8,
    pub stamp_ns: i64,
    pub range_true_m: f32,
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    /// 0 road surface, 1 other ground, 2 obstacle.
    pub class: u8,
    pub material: u8,
    pub on_map_road: bool,
}

/// Truth class: road surface.
pub const CLASS_ROAD: u8 = 0;
/// Truth class: other ground (curb, sidewalk, verge, island).
pub const CLASS_OTHER_GROUND: u8 = 1;
/// Truth class: obstacle.
pub const CLASS_OBSTACLE: u8 = 2;

/// All truth echoes of a file, in file order, indexable by scan.
#[derive(Debug, Clone, Default)]
pub struct TruthPoints {
    pub points: Vec<TruthPoint>,
    /// (scan, rows of that scan in `points`), ascending scan.
    scans: Vec<(u32, Range<usize>)>,
}

impl TruthPoints {
    /// Rows of rotation `scan` (empty when the file has none).
    pub fn scan(&self, scan: u32) -> &[TruthPoint] {
        match self.scans.binary_search_by_key(&scan, |(s, _)| *s) {
            Ok(k) => &self.points[self.scans[k].1.clone()],
            Err(_) => &[],
        }
    }

    /// Scan indices present, ascending.
    pub fn scan_ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.scans.iter().map(|(s, _)| *s)
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// One row of `*.truth_scans.parquet`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanTruthRow {
    pub scan: u32,
    pub start_ns: i64,
    pub end_ns: i64,
    pub packets: u32,
    pub points: u32,
    pub base_xyz_m: [f64; 3],
    pub base_yaw_rad: f64,
    pub base_pitch_rad: f64,
    pub speed_mps: f64,
    pub lidar_xyz_m: [f64; 3],
    pub lidar_quat_xyzw: [f64; 4],
}

fn open(path: &Path) -> Result<ParquetRecordBatchReader, TruthError> {
    let shown = path.display().to_string();
    let file = File::open(path).map_err(|source| TruthError::Open {
        path: shown.clone(),
        source,
    })?;
    ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.with_batch_size(65536).build())
        .map_err(|e| TruthError::Parquet {
            path: shown,
            message: e.to_string(),
        })
}

/// Column `name` of `b` as `T`'s type: the writer's types, or any numeric type whose values
/// convert into `T` without overflow (e.g. a file re-written by pandas with wider ints).
fn col<T>(
    b: &RecordBatch,
    name: &'static str,
    err: &dyn Fn(&'static str, &'static str) -> TruthError,
    expected: &'static str,
) -> Result<PrimitiveArray<T>, TruthError>
where
    T: ArrowPrimitiveType,
    T::Native: num_traits::NumCast,
{
    let c = b.column_by_name(name).ok_or_else(|| err(name, expected))?;
    if c.null_count() > 0 {
        return Err(err(name, expected));
    }
    column_as::<T>(c.as_ref()).ok_or_else(|| err(name, expected))
}

/// A numeric Arrow array converted value by value into `T` (None: not numeric, or a value
/// that does not fit). Nulls read as 0; callers that care check `null_count` first.
pub fn column_as<T>(c: &dyn Array) -> Option<PrimitiveArray<T>>
where
    T: ArrowPrimitiveType,
    T::Native: num_traits::NumCast,
{
    fn conv<S, T>(c: &dyn Array) -> Option<PrimitiveArray<T>>
    where
        S: ArrowPrimitiveType,
        S::Native: num_traits::NumCast,
        T: ArrowPrimitiveType,
        T::Native: num_traits::NumCast,
    {
        let v: Option<Vec<T::Native>> = c
            .as_primitive::<S>()
            .values()
            .iter()
            .map(|&x| num_traits::cast::<S::Native, T::Native>(x))
            .collect();
        v.map(PrimitiveArray::<T>::from_iter_values)
    }
    match c.data_type() {
        DataType::Int8 => conv::<Int8Type, T>(c),
        DataType::Int16 => conv::<Int16Type, T>(c),
        DataType::Int32 => conv::<Int32Type, T>(c),
        DataType::Int64 => conv::<Int64Type, T>(c),
        DataType::UInt8 => conv::<UInt8Type, T>(c),
        DataType::UInt16 => conv::<UInt16Type, T>(c),
        DataType::UInt32 => conv::<UInt32Type, T>(c),
        DataType::UInt64 => conv::<UInt64Type, T>(c),
        DataType::Float32 => conv::<Float32Type, T>(c),
        DataType::Float64 => conv::<Float64Type, T>(c),
        _ => None,
    }
}

/// Streaming reader of `*.truth_points.parquet`: yields the rows of one rotation at a time
/// (rows are written in packet order, so each scan's rows are contiguous).
pub struct PointsByScan {
    reader: ParquetRecordBatchReader,
    path: String,
    batch: usize,
    row: usize,
    pending: Vec<TruthPoint>,
    buffered: std::vec::IntoIter<TruthPoint>,
    done: bool,
}

impl PointsByScan {
    pub fn open(path: &Path) -> Result<PointsByScan, TruthError> {
        Ok(PointsByScan {
            reader: open(path)?,
            path: path.display().to_string(),
            batch: 0,
            row: 0,
            pending: Vec::new(),
            buffered: Vec::new().into_iter(),
            done: false,
        })
    }

    fn next_batch(&mut self) -> Result<bool, TruthError> {
        let Some(batch) = self.reader.next() else {
            return Ok(false);
        };
        let b = batch.map_err(|e| TruthError::Parquet {
            path: self.path.clone(),
            message: format!("record batch {}: {e}", self.batch),
        })?;
        let (path, bi) = (self.path.clone(), self.batch);
        let err = move |column: &'static str, expected: &'static str| TruthError::Column {
            path: path.clone(),
            batch: bi,
            column,
            expected,
        };
        let scan = col::<UInt32Type>(&b, "scan", &err, "u32")?;
        let laser = col::<UInt8Type>(&b, "laser", &err, "u8")?;
        let kind = col::<UInt8Type>(&b, "return_kind", &err, "u8")?;
        let stamp = col::<Int64Type>(&b, "stamp_ns", &err, "i64")?;
        let range = col::<Float32Type>(&b, "range_true_m", &err, "f32")?;
        let x = col::<Float32Type>(&b, "x_m", &err, "f32")?;
        let y = col::<Float32Type>(&b, "y_m", &err, "f32")?;
        let z = col::<Float32Type>(&b, "z_m", &err, "f32")?;
        let class = col::<UInt8Type>(&b, "class", &err, "u8")?;
        let material = col::<UInt8Type>(&b, "material", &err, "u8")?;
        let road = b
            .column_by_name("on_map_road")
            .filter(|c| c.data_type() == &DataType::Boolean && c.null_count() == 0)
            .ok_or_else(|| err("on_map_road", "bool"))?
            .as_boolean()
            .clone();
        let rows: Vec<TruthPoint> = (0..b.num_rows())
            .map(|i| TruthPoint {
                scan: scan.value(i),
                laser: laser.value(i),
                return_kind: kind.value(i),
                stamp_ns: stamp.value(i),
                range_true_m: range.value(i),
                x_m: x.value(i),
                y_m: y.value(i),
                z_m: z.value(i),
                class: class.value(i),
                material: material.value(i),
                on_map_road: road.value(i),
            })
            .collect();
        self.batch += 1;
        self.buffered = rows.into_iter();
        Ok(true)
    }

    /// The next rotation's rows, or None at the end of the file.
    pub fn next_scan(&mut self) -> Result<Option<Vec<TruthPoint>>, TruthError> {
        if self.done {
            return Ok(None);
        }
        loop {
            for p in self.buffered.by_ref() {
                let row = self.row;
                self.row += 1;
                match self.pending.last() {
                    Some(last) if last.scan == p.scan => self.pending.push(p),
                    Some(last) if p.scan < last.scan => {
                        return Err(TruthError::Order {
                            path: self.path.clone(),
                            row,
                            previous: last.scan,
                            found: p.scan,
                        });
                    }
                    Some(_) => {
                        let out = std::mem::replace(&mut self.pending, vec![p]);
                        return Ok(Some(out));
                    }
                    None => self.pending.push(p),
                }
            }
            if !self.next_batch()? {
                self.done = true;
                if self.pending.is_empty() {
                    return Ok(None);
                }
                return Ok(Some(std::mem::take(&mut self.pending)));
            }
        }
    }
}

/// Every row of a `*.truth_points.parquet` file, indexable by scan.
pub fn read_points(path: &Path) -> Result<TruthPoints, TruthError> {
    let mut stream = PointsByScan::open(path)?;
    let mut out = TruthPoints::default();
    while let Some(rows) = stream.next_scan()? {
        let start = out.points.len();
        let scan = rows.first().map_or(0, |p| p.scan);
        out.points.extend(rows);
        out.scans.push((scan, start..out.points.len()));
    }
    Ok(out)
}

/// Every row of a `*.truth_scans.parquet` file.
pub fn read_scans(path: &Path) -> Result<Vec<ScanTruthRow>, TruthError> {
    let shown = path.display().to_string();
    let mut out = Vec::new();
    for (bi, batch) in open(path)?.enumerate() {
        let b = batch.map_err(|e| TruthError::Parquet {
            path: shown.clone(),
            message: format!("record batch {bi}: {e}"),
        })?;
        let p = shown.clone();
        let err = move |column: &'static str, expected: &'static str| TruthError::Column {
            path: p.clone(),
            batch: bi,
            column,
            expected,
        };
        let scan = col::<UInt32Type>(&b, "scan", &err, "u32")?;
        let start = col::<Int64Type>(&b, "start_ns", &err, "i64")?;
        let end = col::<Int64Type>(&b, "end_ns", &err, "i64")?;
        let packets = col::<UInt32Type>(&b, "packets", &err, "u32")?;
        let points = col::<UInt32Type>(&b, "points", &err, "u32")?;
        let mut f = Vec::with_capacity(SCAN_FLOAT_COLUMNS.len());
        for name in SCAN_FLOAT_COLUMNS {
            f.push(col::<Float64Type>(&b, name, &err, "f64")?);
        }
        for i in 0..b.num_rows() {
            let v = |k: usize| f[k].value(i);
            out.push(ScanTruthRow {
                scan: scan.value(i),
                start_ns: start.value(i),
                end_ns: end.value(i),
                packets: packets.value(i),
                points: points.value(i),
                base_xyz_m: [v(0), v(1), v(2)],
                base_yaw_rad: v(3),
                base_pitch_rad: v(4),
                speed_mps: v(5),
                lidar_xyz_m: [v(6), v(7), v(8)],
                lidar_quat_xyzw: [v(9), v(10), v(11), v(12)],
            });
        }
    }
    Ok(out)
}

/// Largest stamp difference between a decoded point and its truth echo: the packet carries
/// whole µs past the hour, so stamps agree to within 1 µs (2 µs leaves margin).
pub const MATCH_TOLERANCE_NS: i64 = 2_000;

/// For each decoded point, the index (into `truth`) of its echo: same laser, nearest stamp
/// (within 2 µs), same return kind in dual mode; None when unmatched.
pub fn match_points(points: &[Point], truth: &[TruthPoint]) -> Vec<Option<u32>> {
    // Truth indices per laser, by stamp.
    let mut by_laser: Vec<Vec<u32>> = vec![Vec::new(); 256];
    for (i, t) in truth.iter().enumerate() {
        by_laser[t.laser as usize].push(i as u32);
    }
    for v in &mut by_laser {
        v.sort_by_key(|&i| truth[i as usize].stamp_ns);
    }
    let kind_ok = |p: &Point, t: &TruthPoint| match t.return_kind {
        1 => p.returns & RETURN_LAST != 0,
        2 => p.returns & RETURN_STRONGEST != 0,
        _ => true,
    };
    points
        .iter()
        .map(|p| {
            let v = &by_laser[p.laser_id as usize];
            let k = v.partition_point(|&i| truth[i as usize].stamp_ns < p.stamp_ns);
            let mut best: Option<(i64, u32)> = None;
            let lo = v[..k]
                .iter()
                .rev()
                .take_while(|&&i| p.stamp_ns - truth[i as usize].stamp_ns <= MATCH_TOLERANCE_NS);
            let hi = v[k..]
                .iter()
                .take_while(|&&i| truth[i as usize].stamp_ns - p.stamp_ns <= MATCH_TOLERANCE_NS);
            for &i in lo.chain(hi) {
                let t = &truth[i as usize];
                if !kind_ok(p, t) {
                    continue;
                }
                let dt = (t.stamp_ns - p.stamp_ns).abs();
                if best.is_none_or(|(b, _)| dt < b) {
                    best = Some((dt, i));
                }
            }
            best.map(|(_, i)| i)
        })
        .collect()
}
