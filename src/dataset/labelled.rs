//! The writers' input: one labelled scan as the pipeline produces it (range image + flat points).

use crate::sensor::velodyne::CHANNELS;

/// Channels of a labelled range image: the decoder's 9 ([`CHANNELS`]) then the labels.
pub const LABELLED_CHANNELS: [&str; 12] = [
    CHANNELS[0],
    CHANNELS[1],
    CHANNELS[2],
    CHANNELS[3],
    CHANNELS[4],
    CHANNELS[5],
    CHANNELS[6],
    CHANNELS[7],
    CHANNELS[8],
    "p_road",
    "ground",
    "ignore",
];

/// Channel indices into [`LABELLED_CHANNELS`] that the readers of a dataset use.
pub const VALID: usize = 7;
pub const P_ROAD: usize = 9;
pub const IGNORE: usize = 11;

/// One labelled range image as `labeler run` stores it (`scans/NAME.npy`): rows × cols ×
/// `channels` (at least [`LABELLED_CHANNELS`]), channels innermost.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledImage {
    pub rows: usize,
    pub cols: usize,
    pub channels: usize,
    pub values: Vec<f32>,
}

impl LabelledImage {
    #[inline]
    pub fn at(&self, pixel: usize, ch: usize) -> f32 {
        self.values[pixel * self.channels + ch]
    }

    /// A pixel whose label counts: valid and not ignored.
    #[inline]
    pub fn scored(&self, pixel: usize) -> bool {
        self.at(pixel, VALID) > 0.5 && self.at(pixel, IGNORE) < 0.5
    }
}

/// A scan file that cannot be read as a labelled range image.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct ScanFileError {
    pub path: String,
    pub message: String,
}

/// `DATASET/scans/NAME.npy`, checked to be a labelled range image.
pub fn read_labelled_image(
    dataset: &std::path::Path,
    name: &str,
) -> Result<LabelledImage, ScanFileError> {
    let p = dataset.join("scans").join(format!("{name}.npy"));
    let err = |message: String| ScanFileError {
        path: p.display().to_string(),
        message,
    };
    let (shape, values) = super::npy::read_npy_f32(&p).map_err(|e| err(e.to_string()))?;
    if shape.len() != 3 || shape[2] < LABELLED_CHANNELS.len() {
        return Err(err(format!(
            "shape {shape:?}, expected rows × cols × {} (a labelled range image)",
            LABELLED_CHANNELS.len()
        )));
    }
    Ok(LabelledImage {
        rows: shape[0],
        cols: shape[1],
        channels: shape[2],
        values,
    })
}

/// One labelled scan, range image + flat points, as the pipeline produces it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LabelledScan {
    /// File stem, e.g. "roundabout_s7_000123".
    pub name: String,
    /// Recording file name.
    pub recording: String,
    pub scan_index: u64,
    /// Scan start, ns since the Unix epoch.
    pub stamp_ns: i64,
    /// Lidar pose in the map CRS at scan start.
    pub east_m: f64,
    pub north_m: f64,
    pub up_m: f64,
    pub yaw_rad: f64,
    /// PROJ definition of the map CRS (EPSG code or PROJ string).
    pub crs: String,
    pub sigma_n_m: f64,
    pub sigma_e_m: f64,
    pub sigma_b_m: f64,
    /// "train" | "val".
    pub split: String,
    pub rows: usize,
    pub cols: usize,
    /// Names of the image channels, usually [`LABELLED_CHANNELS`].
    pub channels: Vec<String>,
    /// rows × cols × channels, row-major (`image[(row * cols + col) * C + ch]`).
    pub image: Vec<f32>,
    pub points: Vec<LabelledPoint>,
}

/// One decoded point with its labels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelledPoint {
    /// Sensor frame (REP 103), uncompensated.
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    pub intensity: u8,
    /// Range-image row (0 = topmost laser).
    pub ring: u8,
    /// Firing time minus the scan's `stamp_ns`, seconds.
    pub time_offset_s: f32,
    pub p_road: f32,
    pub ground: bool,
    pub ignore: bool,
    /// Motion-compensated point in the map CRS (east, north, up), metres.
    pub p_map: [f64; 3],
}

impl LabelledScan {
    /// Index of channel `name` in [`LabelledScan::channels`].
    pub fn channel(&self, name: &str) -> Option<usize> {
        self.channels.iter().position(|c| c == name)
    }

    /// `None` when `image` holds rows × cols × channels values, else a message saying what is
    /// expected and what was found.
    pub fn shape_error(&self) -> Option<String> {
        let want = self
            .rows
            .checked_mul(self.cols)
            .and_then(|n| n.checked_mul(self.channels.len()));
        match want {
            Some(n) if n == self.image.len() => None,
            _ => Some(format!(
                "scan {} ({}): image has {} values, expected rows {} × cols {} × channels {}",
                self.scan_index,
                self.name,
                self.image.len(),
                self.rows,
                self.cols,
                self.channels.len()
            )),
        }
    }
}

/// Deterministic labelled scans for writer tests and benches: a sensor 1.8 m above a flat
/// ground ring (road within 6 m of the sensor's y = 0 line), walls beyond 30 m, ~8 % empty cells.
pub mod testing {
    use super::{LabelledPoint, LabelledScan, LABELLED_CHANNELS};

    /// Scan `index` of `rows` × `cols`, one point per valid cell, posed 10 m × index east of
    /// (651000, 6861000) in EPSG:2154.
    pub fn example_scan(rows: usize, cols: usize, index: u64) -> LabelledScan {
        let nc = LABELLED_CHANNELS.len();
        let mut image = vec![0f32; rows * cols * nc];
        let mut points = Vec::new();
        let (east_m, north_m, up_m, yaw_rad) = (
            651_000.0 + 10.0 * index as f64,
            6_861_000.0f64,
            35.0f64,
            0.3f64,
        );
        let mut state = 0x9E37_79B9_7F4A_7C15u64 ^ index;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for r in 0..rows {
            let elev_deg = 15.0 - 40.0 * r as f64 / rows.max(1) as f64;
            for c in 0..cols {
                if next() < 0.08 {
                    continue;
                }
                let az_deg = 360.0 * (c as f64 + 0.5) / cols as f64;
                let (el, az) = (elev_deg.to_radians(), az_deg.to_radians());
                let range_m = if el < -0.02 {
                    (1.8 / -el.tan()).min(30.0)
                } else {
                    30.0 + 20.0 * next()
                };
                let (x, y, z) = (
                    range_m * el.cos() * az.cos(),
                    -range_m * el.cos() * az.sin(),
                    range_m * el.sin(),
                );
                let ground = z < -1.7;
                let ignore = next() < 0.01;
                let p_road = if ground {
                    (0.5 + (6.0 - y.abs()) / 4.0).clamp(0.0, 1.0) as f32
                } else {
                    0.0
                };
                let intensity = (40.0 + 100.0 * next()) as u8;
                let time_offset_s = (c as f64 / cols as f64 * 0.1) as f32;
                let (sy, cy) = yaw_rad.sin_cos();
                let p_map = [
                    east_m + cy * x - sy * y,
                    north_m + sy * x + cy * y,
                    up_m + z,
                ];
                let v = [
                    x as f32,
                    y as f32,
                    z as f32,
                    intensity as f32,
                    range_m as f32,
                    az_deg as f32,
                    elev_deg as f32,
                    1.0,
                    time_offset_s * 1e6,
                    p_road,
                    ground as u8 as f32,
                    ignore as u8 as f32,
                ];
                image[(r * cols + c) * nc..][..nc].copy_from_slice(&v);
                points.push(LabelledPoint {
                    x_m: x as f32,
                    y_m: y as f32,
                    z_m: z as f32,
                    intensity,
                    ring: r as u8,
                    time_offset_s,
                    p_road,
                    ground,
                    ignore,
                    p_map,
                });
            }
        }
        LabelledScan {
            name: format!("example_s{index}_{index:06}"),
            recording: "example.mcap".into(),
            scan_index: index,
            stamp_ns: 1_704_067_200_000_000_000 + index as i64 * 100_000_000,
            east_m,
            north_m,
            up_m,
            yaw_rad,
            crs: "EPSG:2154".into(),
            sigma_n_m: 0.1 + 0.01 * index as f64,
            sigma_e_m: 0.2,
            sigma_b_m: 0.3 + 0.01 * index as f64,
            split: if index % 5 == 4 { "val" } else { "train" }.into(),
            rows,
            cols,
            channels: LABELLED_CHANNELS.iter().map(|s| s.to_string()).collect(),
            image,
            points,
        }
    }
}
