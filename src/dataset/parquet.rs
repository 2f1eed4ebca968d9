//! `dataset.parquet`: one row per labelled scan, metadata columns then one
//! `FixedSizeList<Float32, rows·cols>` column per image channel (schemas/dataset.md).
//! Streaming: a row group holds `row_group_scans` scans, so memory stays bounded whatever the
//! dataset size; each row group's columns are encoded and compressed in parallel (rayon), since
//! zstd over the 12 image planes is the dataset's one sequential cost.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use ::parquet::arrow::arrow_writer::{
    compute_leaves, ArrowColumnChunk, ArrowRowGroupWriterFactory,
};
use ::parquet::arrow::{add_encoded_arrow_schema_to_metadata, ArrowSchemaConverter};
use ::parquet::basic::{Compression, Encoding, Type as PhysicalType, ZstdLevel};
use ::parquet::column::writer::{ColumnCloseResult, ColumnWriterImpl};
use ::parquet::data_type::FloatType;
use ::parquet::file::metadata::KeyValue;
use ::parquet::file::properties::WriterPropertiesPtr;
use ::parquet::file::properties::{EnabledStatistics, WriterProperties};
use ::parquet::file::writer::{SerializedFileWriter, SerializedPageWriter, TrackedWrite};
use ::parquet::schema::types::ColumnDescPtr;
use arrow_array::RecordBatch;
use arrow_array::{
    Array, ArrayRef, FixedSizeListArray, Float32Array, Float64Array, Int64Array, StringArray,
    UInt64Array,
};
use arrow_schema::{DataType, Field, Schema};
use bytes::Bytes;
use rayon::prelude::*;

use super::labelled::LabelledScan;
use super::temp_path;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ParquetWriteError {
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: parquet: {message}")]
    Parquet { path: String, message: String },
    #[error("{path}: scan {index} ({name}): {message}")]
    Shape {
        path: String,
        index: u64,
        name: String,
        message: String,
    },
    #[error("{path}: rows {rows} × cols {cols} = {cells} cells, expected 1 to {max}")]
    BadGeometry {
        path: String,
        rows: usize,
        cols: usize,
        cells: usize,
        max: usize,
    },
}

/// Knobs of the Parquet writer (from `[writers]`).
#[derive(Debug, Clone, Copy)]
pub struct ParquetOptions {
    /// Scans per row group.
    pub row_group_scans: usize,
    /// zstd level, 1–22.
    pub zstd_level: i32,
    /// How the file is made durable.
    pub durability: super::Durability,
}

impl Default for ParquetOptions {
    fn default() -> Self {
        ParquetOptions {
            row_group_scans: 8,
            zstd_level: 1,
            durability: super::Durability::Fsync,
        }
    }
}

/// Metadata columns, in file order, before the image channels.
pub const META_COLUMNS: [(&str, &str); 13] = [
    ("name", "utf8"),
    ("recording", "utf8"),
    ("scan_index", "uint64"),
    ("stamp_ns", "int64"),
    ("east_m", "float64"),
    ("north_m", "float64"),
    ("up_m", "float64"),
    ("yaw_rad", "float64"),
    ("crs", "utf8"),
    ("sigma_n_m", "float64"),
    ("sigma_e_m", "float64"),
    ("sigma_b_m", "float64"),
    ("split", "utf8"),
];

/// Channels stored BYTE_STREAM_SPLIT: the measured (noisy) quantities, where byte planes let
/// zstd do 10–15 % better (x, y, intensity of the example scans). Regular or mostly-constant
/// channels (azimuth, elevation, time offset, flags, P(road)) compress 25–50 % better plain.
pub const BYTE_STREAM_SPLIT_CHANNELS: [&str; 5] = ["x_m", "y_m", "z_m", "intensity", "range_m"];

/// Largest rows × cols accepted (FixedSizeList length is an i32).
const MAX_CELLS: usize = i32::MAX as usize / 4;

/// Streaming writer of `dataset.parquet`, atomic: rows go to a hidden temporary file that
/// [`DatasetWriter::finish`] renames over `path`; dropping the writer unfinished removes it.
pub struct DatasetWriter {
    path: PathBuf,
    tmp: PathBuf,
    w: Option<SerializedFileWriter<BufWriter<File>>>,
    factory: ArrowRowGroupWriterFactory,
    pending: Vec<RecordBatch>,
    row_group_scans: usize,
    row_groups: usize,
    schema: Arc<Schema>,
    rows: usize,
    cols: usize,
    channels: Vec<String>,
    scans: u64,
    durability: super::Durability,
    /// Definition and repetition levels of one image plane (all present; a new list at the
    /// first value), shared by every image column: see [`encode_plane_column`].
    plane_levels: Arc<PlaneLevels>,
}

/// Levels of one `rows·cols` image list: every value present (`def`), the first value starts
/// the row's list and the others continue it (`rep`).
struct PlaneLevels {
    def: Vec<i16>,
    rep: Vec<i16>,
}

/// One column chunk of a row group, encoded in parallel and appended in schema order.
enum EncodedColumn {
    Arrow(ArrowColumnChunk),
    Plane(Bytes, ColumnCloseResult),
}

fn schema_for(cells: usize, channels: &[String]) -> Schema {
    let mut fields: Vec<Field> = META_COLUMNS
        .iter()
        .map(|(n, t)| {
            let dt = match *t {
                "utf8" => DataType::Utf8,
                "uint64" => DataType::UInt64,
                "int64" => DataType::Int64,
                _ => DataType::Float64,
            };
            Field::new(*n, dt, false)
        })
        .collect();
    let item = Arc::new(Field::new("item", DataType::Float32, false));
    for c in channels {
        fields.push(Field::new(
            c,
            DataType::FixedSizeList(item.clone(), cells as i32),
            false,
        ));
    }
    Schema::new(fields)
}

impl DatasetWriter {
    /// Start `path` for scans of `rows` × `cols` × `channels` images, default options.
    pub fn create(
        path: &Path,
        rows: usize,
        cols: usize,
        channels: &[String],
    ) -> Result<DatasetWriter, ParquetWriteError> {
        Self::with_options(path, rows, cols, channels, ParquetOptions::default())
    }

    pub fn with_options(
        path: &Path,
        rows: usize,
        cols: usize,
        channels: &[String],
        options: ParquetOptions,
    ) -> Result<DatasetWriter, ParquetWriteError> {
        let shown = path.display().to_string();
        let cells = rows.saturating_mul(cols);
        if cells == 0 || cells > MAX_CELLS {
            return Err(ParquetWriteError::BadGeometry {
                path: shown,
                rows,
                cols,
                cells,
                max: MAX_CELLS,
            });
        }
        let pe = |e: ::parquet::errors::ParquetError| ParquetWriteError::Parquet {
            path: shown.clone(),
            message: e.to_string(),
        };
        let schema = Arc::new(schema_for(cells, channels));
        let level = ZstdLevel::try_new(options.zstd_level).map_err(pe)?;
        let mut props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(level))
            .set_max_row_group_row_count(Some(options.row_group_scans.max(1)))
            .set_key_value_metadata(Some(vec![
                KeyValue::new("labeler.rows".into(), rows.to_string()),
                KeyValue::new("labeler.cols".into(), cols.to_string()),
                KeyValue::new("labeler.layout".into(), "row-major rows x cols".to_string()),
                KeyValue::new(
                    "labeler.version".into(),
                    env!("CARGO_PKG_VERSION").to_string(),
                ),
            ]));
        // Dictionaries do not pay on float planes; byte-stream split pays only on noisy
        // measurements (see BYTE_STREAM_SPLIT_CHANNELS).
        let descr = ArrowSchemaConverter::new().convert(&schema).map_err(pe)?;
        for col in descr.columns() {
            if matches!(
                col.physical_type(),
                PhysicalType::FLOAT | PhysicalType::DOUBLE
            ) {
                props = props.set_column_dictionary_enabled(col.path().clone(), false);
                if col.max_rep_level() > 0 {
                    // Min/max of an image plane filter nothing and cost a pass per page.
                    props = props
                        .set_column_statistics_enabled(col.path().clone(), EnabledStatistics::None);
                }
                let top = col.path().parts().first().map(String::as_str);
                if top.is_some_and(|t| BYTE_STREAM_SPLIT_CHANNELS.contains(&t)) {
                    props =
                        props.set_column_encoding(col.path().clone(), Encoding::BYTE_STREAM_SPLIT);
                }
            }
        }
        let tmp = temp_path(path);
        let file = File::create(&tmp).map_err(|source| ParquetWriteError::Io {
            path: tmp.display().to_string(),
            source,
        })?;
        // The Arrow schema in the footer keeps the FixedSizeList type for pyarrow / polars.
        let mut props = props.build();
        add_encoded_arrow_schema_to_metadata(&schema, &mut props);
        let w = SerializedFileWriter::new(
            BufWriter::with_capacity(1 << 20, file),
            descr.root_schema_ptr(),
            Arc::new(props),
        )
        .map_err(pe)?;
        let factory = ArrowRowGroupWriterFactory::try_new(&w, schema.clone()).map_err(pe)?;
        let plane_levels = Arc::new(PlaneLevels {
            def: vec![1; cells],
            rep: (0..cells).map(|k| i16::from(k > 0)).collect(),
        });
        Ok(DatasetWriter {
            path: path.to_path_buf(),
            tmp,
            w: Some(w),
            factory,
            pending: Vec::new(),
            row_group_scans: options.row_group_scans.max(1),
            row_groups: 0,
            schema,
            rows,
            cols,
            channels: channels.to_vec(),
            scans: 0,
            plane_levels,
            durability: options.durability,
        })
    }

    /// Append one scan as one row; its geometry and channel names must match `create`'s.
    pub fn write(&mut self, scan: &LabelledScan) -> Result<(), ParquetWriteError> {
        let batch = self.batch_maker().batch(scan)?;
        self.write_batch(batch)
    }

    /// What turns scans into rows, detached from the writer so that many scans can be
    /// de-interleaved in parallel while the writer encodes the previous row group.
    pub fn batch_maker(&self) -> BatchMaker {
        BatchMaker {
            path: self.path.display().to_string(),
            schema: self.schema.clone(),
            rows: self.rows,
            cols: self.cols,
            channels: self.channels.clone(),
        }
    }

    /// Append one row made by this writer's [`BatchMaker`].
    pub fn write_batch(&mut self, batch: RowBatch) -> Result<(), ParquetWriteError> {
        if self.w.is_none() {
            return Err(ParquetWriteError::Parquet {
                path: self.path.display().to_string(),
                message: "writer closed".into(),
            });
        }
        self.pending.push(batch.0);
        self.scans += 1;
        if self.pending.len() >= self.row_group_scans {
            self.flush_row_group()?;
        }
        Ok(())
    }

    /// Encode the pending scans as one row group, one rayon task per column.
    fn flush_row_group(&mut self) -> Result<(), ParquetWriteError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let pe = |e: ::parquet::errors::ParquetError| ParquetWriteError::Parquet {
            path: self.path.display().to_string(),
            message: e.to_string(),
        };
        let Some(w) = self.w.as_mut() else {
            return Ok(());
        };
        let writers = self
            .factory
            .create_column_writers(self.row_groups)
            .map_err(pe)?;
        let (schema, pending, levels) = (&self.schema, &self.pending, &*self.plane_levels);
        let (descr, props) = (w.schema_descr(), w.properties());
        // Every field is one leaf (a primitive, or a FixedSizeList of f32), so writer j is
        // field j's. Metadata columns go through Arrow; image planes through the plain column
        // writer (same pages), which skips Arrow's per-value level computation and gather.
        let chunks: Vec<EncodedColumn> = writers
            .into_par_iter()
            .enumerate()
            .map(|(j, mut w)| -> Result<EncodedColumn, ParquetWriteError> {
                let field = schema.field(j);
                if matches!(field.data_type(), DataType::FixedSizeList(..)) {
                    drop(w);
                    return encode_plane_column(pending, j, descr.column(j), props, levels)
                        .map_err(|message| ParquetWriteError::Parquet {
                            path: self.path.display().to_string(),
                            message: format!("column {}: {message}", field.name()),
                        });
                }
                for b in pending {
                    for leaf in compute_leaves(field, b.column(j)).map_err(pe)? {
                        w.write(&leaf).map_err(pe)?;
                    }
                }
                w.close().map(EncodedColumn::Arrow).map_err(pe)
            })
            .collect::<Result<_, _>>()?;
        let mut rg = w.next_row_group().map_err(pe)?;
        for c in chunks {
            match c {
                EncodedColumn::Arrow(c) => c.append_to_row_group(&mut rg).map_err(pe)?,
                EncodedColumn::Plane(bytes, close) => {
                    rg.append_column(&bytes, close).map_err(pe)?
                }
            }
        }
        rg.close().map_err(pe)?;
        super::start_writeback(w.inner().get_ref(), self.durability);
        self.row_groups += 1;
        self.pending.clear();
        Ok(())
    }

    /// Scans written so far.
    pub fn scans(&self) -> u64 {
        self.scans
    }

    /// Close the file, fsync it and rename it over `path`; returns the scans written.
    pub fn finish(mut self) -> Result<u64, ParquetWriteError> {
        let shown = self.path.display().to_string();
        let result = self.flush_row_group().and_then(|()| match self.w.take() {
            Some(w) => self.close(w, &shown),
            None => Ok(()),
        });
        if result.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        result.map(|_| self.scans)
    }

    fn close(
        &self,
        w: SerializedFileWriter<BufWriter<File>>,
        shown: &str,
    ) -> Result<(), ParquetWriteError> {
        let io = |source: std::io::Error| ParquetWriteError::Io {
            path: shown.to_string(),
            source,
        };
        let mut buf = w.into_inner().map_err(|e| ParquetWriteError::Parquet {
            path: shown.to_string(),
            message: e.to_string(),
        })?;
        buf.flush().map_err(io)?;
        let file = buf.into_inner().map_err(|e| io(e.into_error()))?;
        super::sync_file(&file, self.durability).map_err(io)?;
        std::fs::rename(&self.tmp, &self.path).map_err(io)
    }
}

/// Encode image column `j` of `pending` (one FixedSizeList<f32> per row) as a column chunk in
/// memory, with the plain column writer and precomputed levels.
fn encode_plane_column(
    pending: &[RecordBatch],
    j: usize,
    descr: ColumnDescPtr,
    props: &WriterPropertiesPtr,
    levels: &PlaneLevels,
) -> Result<EncodedColumn, String> {
    if descr.max_rep_level() != 1 || descr.max_def_level() != 1 {
        return Err(format!(
            "image leaf has levels rep {} def {}, expected 1 and 1",
            descr.max_rep_level(),
            descr.max_def_level()
        ));
    }
    let mut sink = TrackedWrite::new(Vec::new());
    let close = {
        let pages = Box::new(SerializedPageWriter::new(&mut sink));
        let mut cw = ColumnWriterImpl::<FloatType>::new(descr, props.clone(), pages);
        for b in pending {
            let list = b
                .column(j)
                .as_any()
                .downcast_ref::<FixedSizeListArray>()
                .ok_or("not a FixedSizeList column")?;
            let values = list
                .values()
                .as_any()
                .downcast_ref::<Float32Array>()
                .ok_or("not a list of f32")?;
            // Arrow 60 slices a FixedSizeList's child with the list: values start at row 0.
            let v = values
                .values()
                .get(..list.len() * levels.def.len())
                .ok_or("list values shorter than its rows")?;
            for row in v.chunks_exact(levels.def.len()) {
                cw.write_batch(row, Some(&levels.def), Some(&levels.rep))
                    .map_err(|e| e.to_string())?;
            }
        }
        cw.close().map_err(|e| e.to_string())?
    };
    let bytes = sink.into_inner().map_err(|e| e.to_string())?;
    Ok(EncodedColumn::Plane(Bytes::from(bytes), close))
}

/// Builds rows for one [`DatasetWriter`] (see [`DatasetWriter::batch_maker`]).
#[derive(Debug, Clone)]
pub struct BatchMaker {
    path: String,
    schema: Arc<Schema>,
    rows: usize,
    cols: usize,
    channels: Vec<String>,
}

/// One scan's row, checked against the writer's geometry.
#[derive(Debug)]
pub struct RowBatch(RecordBatch);

impl BatchMaker {
    /// One scan as one row; its geometry and channel names must match the writer's.
    pub fn batch(&self, scan: &LabelledScan) -> Result<RowBatch, ParquetWriteError> {
        let shown = self.path.clone();
        let shape = |message: String| ParquetWriteError::Shape {
            path: shown.clone(),
            index: scan.scan_index,
            name: scan.name.clone(),
            message,
        };
        if scan.rows != self.rows || scan.cols != self.cols {
            return Err(shape(format!(
                "image is {} × {}, expected {} × {}",
                scan.rows, scan.cols, self.rows, self.cols
            )));
        }
        if scan.channels != self.channels {
            return Err(shape(format!(
                "channels {:?}, expected {:?}",
                scan.channels, self.channels
            )));
        }
        if let Some(m) = scan.shape_error() {
            return Err(shape(m));
        }
        let s = |v: &str| Arc::new(StringArray::from(vec![v])) as ArrayRef;
        let f = |v: f64| Arc::new(Float64Array::from(vec![v])) as ArrayRef;
        let mut cols: Vec<ArrayRef> = vec![
            s(&scan.name),
            s(&scan.recording),
            Arc::new(UInt64Array::from(vec![scan.scan_index])),
            Arc::new(Int64Array::from(vec![scan.stamp_ns])),
            f(scan.east_m),
            f(scan.north_m),
            f(scan.up_m),
            f(scan.yaw_rad),
            s(&scan.crs),
            f(scan.sigma_n_m),
            f(scan.sigma_e_m),
            f(scan.sigma_b_m),
            s(&scan.split),
        ];
        let nc = self.channels.len();
        let cells = self.rows * self.cols;
        let item = Arc::new(Field::new("item", DataType::Float32, false));
        // De-interleave H×W×C into one plane per channel: a gather per channel writes each
        // plane once, without zeroing it first.
        for c in 0..nc {
            let plane: Vec<f32> = scan
                .image
                .chunks_exact(nc)
                .take(cells)
                .map(|px| px[c])
                .collect();
            let values = Arc::new(Float32Array::from(plane));
            let list = FixedSizeListArray::try_new(item.clone(), cells as i32, values, None)
                .map_err(|e| shape(e.to_string()))?;
            cols.push(Arc::new(list));
        }
        let batch =
            RecordBatch::try_new(self.schema.clone(), cols).map_err(|e| shape(e.to_string()))?;
        Ok(RowBatch(batch))
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        // Unfinished: the previous dataset.parquet (if any) stays; the partial file goes.
        if self.w.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Write `out` from the row groups of `inputs` (dataset Parquet files of one layout), in
/// order, copying every column chunk as it is stored (no decoding, no recompression) except
/// `split`, which is rewritten with `split_of(name)` for each row. Atomic, like the writer.
/// Returns the rows written.
pub fn append_row_groups(
    inputs: &[PathBuf],
    out: &Path,
    split_of: &dyn Fn(&str) -> Option<&'static str>,
    durability: super::Durability,
) -> Result<u64, ParquetWriteError> {
    use ::parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    use ::parquet::arrow::ProjectionMask;
    use ::parquet::data_type::{ByteArray, ByteArrayType};
    use ::parquet::file::reader::{FileReader, SerializedFileReader};

    let shown = |p: &Path| p.display().to_string();
    let pe = |p: &Path| {
        let path = shown(p);
        move |e: ::parquet::errors::ParquetError| ParquetWriteError::Parquet {
            path: path.clone(),
            message: e.to_string(),
        }
    };
    let open = |p: &Path| {
        File::open(p).map_err(|source| ParquetWriteError::Io {
            path: shown(p),
            source,
        })
    };
    let Some(first) = inputs.first() else {
        return Ok(0);
    };
    let first_reader = SerializedFileReader::new(open(first)?).map_err(pe(first))?;
    let meta = first_reader.metadata().file_metadata();
    let descr = meta.schema_descr_ptr();
    let split_col = (0..descr.num_columns())
        .find(|&c| descr.column(c).path().string() == "split")
        .ok_or_else(|| ParquetWriteError::Parquet {
            path: shown(first),
            message: "no split column".into(),
        })?;
    let name_col = (0..descr.num_columns())
        .find(|&c| descr.column(c).path().string() == "name")
        .ok_or_else(|| ParquetWriteError::Parquet {
            path: shown(first),
            message: "no name column".into(),
        })?;
    // The footer's key-value metadata (the Arrow schema, labeler.rows / cols) carries over.
    let props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::default()))
        .set_key_value_metadata(meta.key_value_metadata().cloned())
        .build();
    let tmp = temp_path(out);
    let result = (|| -> Result<u64, ParquetWriteError> {
        let file = File::create(&tmp).map_err(|source| ParquetWriteError::Io {
            path: shown(&tmp),
            source,
        })?;
        let mut w = SerializedFileWriter::new(
            BufWriter::with_capacity(1 << 20, file),
            descr.root_schema_ptr(),
            Arc::new(props),
        )
        .map_err(pe(out))?;
        let mut rows = 0u64;
        for input in inputs {
            let f = open(input)?;
            let reader = SerializedFileReader::new(f.try_clone().map_err(|source| {
                ParquetWriteError::Io {
                    path: shown(input),
                    source,
                }
            })?)
            .map_err(pe(input))?;
            if reader
                .metadata()
                .file_metadata()
                .schema_descr()
                .root_schema()
                != descr.root_schema()
            {
                return Err(ParquetWriteError::Parquet {
                    path: shown(input),
                    message: format!("schema differs from {}'s", shown(first)),
                });
            }
            // The new split of every row, from the name column read once per file.
            let builder =
                ParquetRecordBatchReaderBuilder::try_new(f.try_clone().map_err(|source| {
                    ParquetWriteError::Io {
                        path: shown(input),
                        source,
                    }
                })?)
                .map_err(pe(input))?;
            let mask = ProjectionMask::leaves(builder.parquet_schema(), [name_col]);
            let mut sides: Vec<ByteArray> = Vec::new();
            for b in builder.with_projection(mask).build().map_err(pe(input))? {
                let b = b.map_err(|e| ParquetWriteError::Parquet {
                    path: shown(input),
                    message: e.to_string(),
                })?;
                let names = b
                    .column(0)
                    .as_any()
                    .downcast_ref::<StringArray>()
                    .ok_or_else(|| ParquetWriteError::Parquet {
                        path: shown(input),
                        message: "name column is not utf8".into(),
                    })?;
                for n in names.iter() {
                    let n = n.unwrap_or_default();
                    let side = split_of(n).ok_or_else(|| ParquetWriteError::Parquet {
                        path: shown(input),
                        message: format!("row {n:?} is no scan of the merged dataset"),
                    })?;
                    sides.push(ByteArray::from(side));
                }
            }
            let mut at = 0usize;
            for rg in reader.metadata().row_groups() {
                let n = rg.num_rows() as usize;
                let splits = sides
                    .get(at..at + n)
                    .ok_or_else(|| ParquetWriteError::Parquet {
                        path: shown(input),
                        message: format!("{} name values for the row groups' rows", sides.len()),
                    })?;
                at += n;
                let mut out_rg = w.next_row_group().map_err(pe(out))?;
                for (c, col) in rg.columns().iter().enumerate() {
                    if c == split_col {
                        let mut cw = out_rg.next_column().map_err(pe(out))?.ok_or_else(|| {
                            ParquetWriteError::Parquet {
                                path: shown(out),
                                message: "split column missing from the schema".into(),
                            }
                        })?;
                        cw.typed::<ByteArrayType>()
                            .write_batch(splits, None, None)
                            .map_err(pe(out))?;
                        cw.close().map_err(pe(out))?;
                    } else {
                        let close = ColumnCloseResult {
                            bytes_written: col.compressed_size() as u64,
                            rows_written: rg.num_rows() as u64,
                            metadata: col.clone(),
                            bloom_filter: None,
                            column_index: None,
                            offset_index: None,
                        };
                        out_rg.append_column(&f, close).map_err(pe(input))?;
                    }
                }
                out_rg.close().map_err(pe(out))?;
                rows += rg.num_rows() as u64;
            }
        }
        let mut buf = w.into_inner().map_err(pe(out))?;
        let io = |source: std::io::Error| ParquetWriteError::Io {
            path: shown(out),
            source,
        };
        buf.flush().map_err(io)?;
        let file = buf.into_inner().map_err(|e| io(e.into_error()))?;
        super::sync_file(&file, durability).map_err(io)?;
        std::fs::rename(&tmp, out).map_err(io)?;
        Ok(rows)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
