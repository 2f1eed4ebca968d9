//! One decoded return and its return-mode bits, shared by the decoder, the rotation
//! assembler and the range image.

/// `Point::returns` bit: this is the strongest return of its firing.
pub const RETURN_STRONGEST: u8 = 1;
/// `Point::returns` bit: this is the last return of its firing.
pub const RETURN_LAST: u8 = 2;

/// One decoded return. Sensor frame, REP 103 (x forward, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    /// Calibrated distance along the beam, metres.
    pub range_m: f32,
    /// Corrected azimuth, degrees in [0, 360), Velodyne convention (0 = +x, clockwise seen
    /// from above), i.e. firing azimuth minus the laser's rot_correction.
    pub azimuth_deg: f32,
    /// Firing time, ns since the Unix epoch.
    pub stamp_ns: i64,
    /// Calibrated reflectivity byte.
    pub intensity: u8,
    /// Laser id (firing order, calibration index).
    pub laser_id: u8,
    /// Elevation rank = range-image row, 0 = highest laser.
    pub ring: u8,
    /// [`RETURN_STRONGEST`] | [`RETURN_LAST`] bits.
    pub returns: u8,
}
