//! Foxglove export (`--export foxglove`): one MCAP per recording, `foxglove/RECORDING.mcap`,
//! with Foxglove's published protobuf schemas (through the `foxglove` SDK's MCAP writer), per
//! labelled scan:
//!
//! - `/labels` `foxglove.PointCloud` in frame `lidar`: float32 x, y, z, intensity, p_road,
//!   ground, ignore per point (uncompensated, as in the dataset);
//! - `/ground_truth_grid` `foxglove.Grid` in frame `lidar`: uint8 `class` (1 road, 0 not road,
//!   255 do-not-care), 0.2 m cells, x forward;
//! - `/gnss` `foxglove.LocationFix` in frame `base_link`: the vehicle's position at the scan
//!   start as latitude / longitude / height with its σe², σn² as a diagonal ENU covariance;
//! - `/tf` `foxglove.FrameTransform` `map` → `lidar` at the scan start;
//! - `/map/road_edges` `foxglove.SceneUpdate`: the road area's boundary rings as line loops in
//!   frame `map`, once.
//!
//! The `map` frame is the map CRS shifted by an origin (the south-west corner of the map's
//! extent, whole metres; in the channel metadata `origin_east_m`, `origin_north_m`, `crs`) so
//! that coordinates stay small enough for float32 rendering.

use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Once};

use foxglove::messages::{
    line_primitive, location_fix, packed_element_field::NumericType, Color, CubePrimitive,
    FrameTransform, Grid, LinePrimitive, LocationFix, PackedElementField, Point3, PointCloud, Pose,
    Quaternion, SceneEntity, SceneUpdate, Timestamp, Vector2, Vector3,
};
use foxglove::{Channel, Context, McapWriter, McapWriterHandle};

use super::labelled::LabelledScan;
use crate::grid::GridSpec;
use crate::map::RoadMap;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FoxgloveError {
    #[error("cannot write {}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {}: {message}", .path.display())]
    Mcap { path: PathBuf, message: String },
}

/// The MCAP of one recording, open while its scans are labelled (scans may arrive from several
/// threads, in any order).
pub struct FoxgloveExport {
    path: PathBuf,
    tmp: PathBuf,
    handle: McapWriterHandle<BufWriter<std::fs::File>>,
    _ctx: Arc<Context>,
    origin: [f64; 2],
    edges: Vec<Vec<[f64; 2]>>,
    edges_once: Once,
    cloud: Channel<PointCloud>,
    grid: Channel<Grid>,
    fix: Channel<LocationFix>,
    tf: Channel<FrameTransform>,
    scene: Channel<SceneUpdate>,
}

/// Scan start as a protobuf timestamp.
fn stamp(ns: i64) -> Timestamp {
    let ns = ns.max(0) as u64;
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn field(name: &str, offset: u32, t: NumericType) -> PackedElementField {
    PackedElementField {
        name: name.into(),
        offset,
        r#type: t as i32,
    }
}

impl FoxgloveExport {
    /// Open `path` (written under a temporary name; [`FoxgloveExport::finish`] renames it).
    pub fn create(path: &Path, road: &RoadMap, crs: &str) -> Result<Self, FoxgloveError> {
        let (tmp, handle, ctx) = open(path)?;
        let ext = road.extent_m();
        let origin = [ext[0].floor(), ext[1].floor()];
        let meta = |b: foxglove::ChannelBuilder| {
            b.add_metadata("origin_east_m", &origin[0].to_string())
                .add_metadata("origin_north_m", &origin[1].to_string())
                .add_metadata("crs", crs)
        };
        Ok(FoxgloveExport {
            path: path.to_path_buf(),
            tmp,
            origin,
            edges: rings(road),
            edges_once: Once::new(),
            cloud: meta(ctx.channel_builder("/labels")).build(),
            grid: meta(ctx.channel_builder("/ground_truth_grid")).build(),
            fix: meta(ctx.channel_builder("/gnss")).build(),
            tf: meta(ctx.channel_builder("/tf")).build(),
            scene: meta(ctx.channel_builder("/map/road_edges")).build(),
            handle,
            _ctx: ctx,
        })
    }

    /// Log one labelled scan: its cloud, ground-truth grid (`cells`, `grid::ground_truth_map`
    /// layout), the vehicle's fix (`fix_deg_m`: latitude, longitude, height) and the LiDAR
    /// transform.
    pub fn scan(
        &self,
        scan: &LabelledScan,
        spec: &GridSpec,
        cells: Option<&[u8]>,
        fix_deg_m: Option<[f64; 3]>,
    ) {
        let t = stamp(scan.stamp_ns);
        let ns = scan.stamp_ns.max(0) as u64;
        self.edges_once.call_once(|| self.log_edges(t, ns));
        // Points: 7 float32 fields.
        let mut data = Vec::with_capacity(scan.points.len() * 28);
        for p in &scan.points {
            for v in [
                p.x_m,
                p.y_m,
                p.z_m,
                p.intensity as f32,
                p.p_road,
                p.ground as u8 as f32,
                p.ignore as u8 as f32,
            ] {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        let names = ["x", "y", "z", "intensity", "p_road", "ground", "ignore"];
        let cloud = PointCloud {
            timestamp: Some(t),
            frame_id: "lidar".into(),
            pose: Some(identity()),
            point_stride: 28,
            fields: names
                .iter()
                .enumerate()
                .map(|(k, n)| field(n, 4 * k as u32, NumericType::Float32))
                .collect(),
            data: data.into(),
        };
        self.cloud.log_with_time(&cloud, ns);
        if let Some(cells) = cells.filter(|c| c.len() == spec.rows * spec.cols) {
            let grid = foxglove_grid(
                spec,
                t,
                relayout(spec, cells),
                vec![field("class", 0, NumericType::Uint8)],
                1,
            );
            self.grid.log_with_time(&grid, ns);
        }
        if let Some([lat, lon, alt]) = fix_deg_m {
            let (ve, vn) = (scan.sigma_e_m.powi(2), scan.sigma_n_m.powi(2));
            let fix = LocationFix {
                timestamp: Some(t),
                frame_id: "base_link".into(),
                latitude: lat,
                longitude: lon,
                altitude: alt,
                position_covariance: vec![ve, 0.0, 0.0, 0.0, vn, 0.0, 0.0, 0.0, 0.0],
                position_covariance_type: location_fix::PositionCovarianceType::DiagonalKnown
                    as i32,
                ..Default::default()
            };
            self.fix.log_with_time(&fix, ns);
        }
        let (s, c) = (0.5 * scan.yaw_rad).sin_cos();
        let tf = FrameTransform {
            timestamp: Some(t),
            parent_frame_id: "map".into(),
            child_frame_id: "lidar".into(),
            translation: Some(Vector3 {
                x: scan.east_m - self.origin[0],
                y: scan.north_m - self.origin[1],
                z: scan.up_m,
            }),
            rotation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: s,
                w: c,
            }),
        };
        self.tf.log_with_time(&tf, ns);
    }

    fn log_edges(&self, t: Timestamp, ns: u64) {
        let lines = self
            .edges
            .iter()
            .map(|ring| LinePrimitive {
                r#type: line_primitive::Type::LineLoop as i32,
                pose: Some(identity()),
                thickness: 0.15,
                scale_invariant: false,
                points: ring
                    .iter()
                    .map(|p| Point3 {
                        x: p[0] - self.origin[0],
                        y: p[1] - self.origin[1],
                        z: 0.0,
                    })
                    .collect(),
                color: Some(Color {
                    r: 1.0,
                    g: 0.85,
                    b: 0.2,
                    a: 1.0,
                }),
                ..Default::default()
            })
            .collect();
        let update = SceneUpdate {
            deletions: vec![],
            entities: vec![SceneEntity {
                timestamp: Some(t),
                frame_id: "map".into(),
                id: "road_edges".into(),
                frame_locked: true,
                lines,
                ..Default::default()
            }],
        };
        self.scene.log_with_time(&update, ns);
    }

    /// Close the file and move it to its final name; returns that path.
    pub fn finish(self) -> Result<PathBuf, FoxgloveError> {
        close(self.handle, &self.tmp, &self.path)
    }
}

/// Cells of a grid in this project's layout (row 0 forward, column 0 left) in Foxglove's
/// (columns along +x, rows along +y from the origin corner).
fn relayout<T: Copy + Default>(spec: &GridSpec, cells: &[T]) -> Vec<T> {
    let (nx, ny) = (spec.rows, spec.cols);
    let mut g = vec![T::default(); nx * ny];
    for (r, row) in cells.chunks_exact(spec.cols).enumerate() {
        for (c, &v) in row.iter().enumerate() {
            g[(ny - 1 - c) * nx + (nx - 1 - r)] = v;
        }
    }
    g
}

/// A grid centred on the LiDAR, in its frame.
fn foxglove_grid(
    spec: &GridSpec,
    t: Timestamp,
    data: Vec<u8>,
    fields: Vec<PackedElementField>,
    cell_stride: u32,
) -> Grid {
    let (nx, ny, res) = (spec.rows, spec.cols, spec.resolution_m);
    Grid {
        timestamp: Some(t),
        frame_id: "lidar".into(),
        pose: Some(Pose {
            position: Some(Vector3 {
                x: -0.5 * nx as f64 * res,
                y: -0.5 * ny as f64 * res,
                z: 0.0,
            }),
            orientation: Some(unit_quaternion()),
        }),
        column_count: nx as u32,
        cell_size: Some(Vector2 { x: res, y: res }),
        row_stride: nx as u32 * cell_stride,
        cell_stride,
        fields,
        data: data.into(),
    }
}

/// `labeler roadmap --foxglove FILE`: per rotation the evidential road grid (`/road_grid`,
/// `foxglove.Grid` with float32 m_road, m_not_road, m_omega) and the road objects
/// (`/objects`, `foxglove.SceneUpdate` cubes) in frame `lidar`, and the CAN odometry (`/tf`,
/// `odom` → `lidar`).
pub struct RoadmapFoxglove {
    path: PathBuf,
    tmp: PathBuf,
    handle: McapWriterHandle<BufWriter<std::fs::File>>,
    _ctx: Arc<Context>,
    grid: Channel<Grid>,
    objects: Channel<SceneUpdate>,
    tf: Channel<FrameTransform>,
}

impl RoadmapFoxglove {
    pub fn create(path: &Path) -> Result<Self, FoxgloveError> {
        let (tmp, handle, ctx) = open(path)?;
        Ok(RoadmapFoxglove {
            path: path.to_path_buf(),
            tmp,
            grid: ctx.channel_builder("/road_grid").build(),
            objects: ctx.channel_builder("/objects").build(),
            tf: ctx.channel_builder("/tf").build(),
            handle,
            _ctx: ctx,
        })
    }

    /// One mapped rotation: `odom` = [x_m, y_m, yaw_rad] of the LiDAR in the odometry frame.
    pub fn rotation(
        &self,
        stamp_ns: i64,
        grid: &crate::evidential::mapper::RoadGrid,
        objects: &[crate::evidential::mapper::GridObject],
        odom: [f64; 3],
    ) {
        let (t, ns) = (stamp(stamp_ns), stamp_ns.max(0) as u64);
        let spec = &grid.spec;
        let n = spec.rows * spec.cols;
        if grid.road.len() == n && grid.not_road.len() == n && grid.omega.len() == n {
            let cells: Vec<[f32; 3]> = (0..n)
                .map(|i| [grid.road[i], grid.not_road[i], grid.omega[i]])
                .collect();
            let data: Vec<u8> = relayout(spec, &cells)
                .iter()
                .flat_map(|c| c.iter().flat_map(|v| v.to_le_bytes()))
                .collect();
            let fields = vec![
                field("m_road", 0, NumericType::Float32),
                field("m_not_road", 4, NumericType::Float32),
                field("m_omega", 8, NumericType::Float32),
            ];
            self.grid
                .log_with_time(&foxglove_grid(spec, t, data, fields, 12), ns);
        }
        let cubes = objects
            .iter()
            .map(|o| CubePrimitive {
                pose: Some(Pose {
                    position: Some(Vector3 {
                        x: 0.5 * (o.min_x_m + o.max_x_m),
                        y: 0.5 * (o.min_y_m + o.max_y_m),
                        z: 0.75,
                    }),
                    orientation: Some(unit_quaternion()),
                }),
                size: Some(Vector3 {
                    x: (o.max_x_m - o.min_x_m).max(spec.resolution_m),
                    y: (o.max_y_m - o.min_y_m).max(spec.resolution_m),
                    z: 1.5,
                }),
                color: Some(Color {
                    r: 0.95,
                    g: 0.3,
                    b: 0.25,
                    a: 0.6,
                }),
            })
            .collect();
        let update = SceneUpdate {
            deletions: vec![],
            entities: vec![SceneEntity {
                timestamp: Some(t),
                frame_id: "lidar".into(),
                id: "road_objects".into(),
                cubes,
                ..Default::default()
            }],
        };
        self.objects.log_with_time(&update, ns);
        let (s, c) = (0.5 * odom[2]).sin_cos();
        let tf = FrameTransform {
            timestamp: Some(t),
            parent_frame_id: "odom".into(),
            child_frame_id: "lidar".into(),
            translation: Some(Vector3 {
                x: odom[0],
                y: odom[1],
                z: 0.0,
            }),
            rotation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: s,
                w: c,
            }),
        };
        self.tf.log_with_time(&tf, ns);
    }

    /// Close the file and move it to its final name; returns that path.
    pub fn finish(self) -> Result<PathBuf, FoxgloveError> {
        close(self.handle, &self.tmp, &self.path)
    }
}

/// A new MCAP writer on a temporary name beside `path`.
fn open(path: &Path) -> Result<(PathBuf, Writer, Arc<Context>), FoxgloveError> {
    let tmp = super::temp_path(path);
    let io = |source| FoxgloveError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io)?;
    }
    let file = std::fs::File::create(&tmp).map_err(io)?;
    let ctx = Context::new();
    let handle = McapWriter::new()
        .context(&ctx)
        .create(BufWriter::new(file))
        .map_err(|e| FoxgloveError::Mcap {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    Ok((tmp, handle, ctx))
}

type Writer = McapWriterHandle<BufWriter<std::fs::File>>;

/// Close, sync and move to the final name.
fn close(handle: Writer, tmp: &Path, path: &Path) -> Result<PathBuf, FoxgloveError> {
    let w = handle.close().map_err(|e| FoxgloveError::Mcap {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let io = |source| FoxgloveError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = w.into_inner().map_err(|e| io(e.into_error()))?;
    file.sync_all().map_err(io)?;
    std::fs::rename(tmp, path).map_err(io)?;
    Ok(path.to_path_buf())
}

/// Exterior and interior rings of the road area, map CRS metres.
fn rings(road: &RoadMap) -> Vec<Vec<[f64; 2]>> {
    let ring = |ls: &geo::LineString<f64>| ls.coords().map(|c| [c.x, c.y]).collect();
    road.road_area()
        .iter()
        .flat_map(|p| std::iter::once(ring(p.exterior())).chain(p.interiors().iter().map(ring)))
        .collect()
}

fn unit_quaternion() -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    }
}

fn identity() -> Pose {
    Pose {
        position: Some(Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(unit_quaternion()),
    }
}
