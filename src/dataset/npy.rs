//! NumPy `.npy` writers (format 1.0, little-endian, C order), via ndarray-npy.

use std::io;
use std::path::Path;

use ndarray::ArrayViewD;
use ndarray_npy::WriteNpyExt;

use super::{write_atomic_with, Durability};

fn to_io(e: impl std::fmt::Display) -> io::Error {
    io::Error::other(e.to_string())
}

/// A write error as the I/O error it wraps (its kind kept: a full disk stays `StorageFull`,
/// printed once), else as text.
fn write_err(e: ndarray_npy::WriteNpyError) -> io::Error {
    match e {
        ndarray_npy::WriteNpyError::Io(e) => e,
        other => to_io(other),
    }
}

/// Write `data` (row-major, `shape`) as a float32 array.
pub fn write_f32(path: &Path, shape: &[usize], data: &[f32]) -> io::Result<()> {
    write_f32_with(path, shape, data, Durability::Fsync)
}

/// [`write_f32`] with the given durability.
pub fn write_f32_with(
    path: &Path,
    shape: &[usize],
    data: &[f32],
    durability: Durability,
) -> io::Result<()> {
    let view = ArrayViewD::from_shape(shape, data).map_err(to_io)?;
    write_atomic_with(path, durability, |w| view.write_npy(w).map_err(write_err))
}

/// Write `data` (row-major, `shape`) as a uint8 array.
pub fn write_u8(path: &Path, shape: &[usize], data: &[u8]) -> io::Result<()> {
    write_u8_with(path, shape, data, Durability::Fsync)
}

/// [`write_u8`] with the given durability.
pub fn write_u8_with(
    path: &Path,
    shape: &[usize],
    data: &[u8],
    durability: Durability,
) -> io::Result<()> {
    let view = ArrayViewD::from_shape(shape, data).map_err(to_io)?;
    write_atomic_with(path, durability, |w| view.write_npy(w).map_err(write_err))
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NpyError {
    #[error("cannot read {path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a {dtype} .npy array: {message}")]
    Format {
        path: String,
        dtype: &'static str,
        message: String,
    },
}

/// Read a float32 `.npy` (any rank, C or Fortran order) as (shape, values in row-major order),
/// e.g. a labelled range image H × W × C written by [`write_f32`], to rebuild the Parquet.
pub fn read_npy_f32(path: &Path) -> Result<(Vec<usize>, Vec<f32>), NpyError> {
    read_npy(path, "float32")
}

/// Read a uint8 `.npy` (any rank) as (shape, values in row-major order), e.g. a ground-truth
/// grid written by [`write_u8`].
pub fn read_npy_u8(path: &Path) -> Result<(Vec<usize>, Vec<u8>), NpyError> {
    read_npy(path, "uint8")
}

fn read_npy<T>(path: &Path, dtype: &'static str) -> Result<(Vec<usize>, Vec<T>), NpyError>
where
    T: ndarray_npy::ReadableElement + Copy,
{
    use ndarray_npy::ReadNpyExt;
    let shown = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| NpyError::Io {
        path: shown.clone(),
        source,
    })?;
    let array =
        ndarray::ArrayD::<T>::read_npy(io::BufReader::new(file)).map_err(|e| NpyError::Format {
            path: shown,
            dtype,
            message: e.to_string(),
        })?;
    let shape = array.shape().to_vec();
    let values = if array.is_standard_layout() {
        array.into_raw_vec_and_offset().0
    } else {
        array.iter().copied().collect()
    };
    Ok((shape, values))
}
