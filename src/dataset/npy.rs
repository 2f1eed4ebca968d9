//! NumPy `.npy` writers (format 1.0, little-endian, C order), via ndarray-npy.

use std::io;
use std::path::Path;

use ndarray::ArrayViewD;
use ndarray_npy::WriteNpyExt;

use super::write_atomic;

fn to_io(e: impl std::fmt::Display) -> io::Error {
    io::Error::other(e.to_string())
}

/// Write `data` (row-major, `shape`) as a float32 array.
pub fn write_f32(path: &Path, shape: &[usize], data: &[f32]) -> io::Result<()> {
    let view = ArrayViewD::from_shape(shape, data).map_err(to_io)?;
    write_atomic(path, |w| view.write_npy(w).map_err(to_io))
}

/// Write `data` (row-major, `shape`) as a uint8 array.
pub fn write_u8(path: &Path, shape: &[usize], data: &[u8]) -> io::Result<()> {
    let view = ArrayViewD::from_shape(shape, data).map_err(to_io)?;
    write_atomic(path, |w| view.write_npy(w).map_err(to_io))
}
