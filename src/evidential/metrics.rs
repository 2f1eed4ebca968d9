//! Road-grid metrics against a map-derived ground truth (paper section 7.3, after Balaguer et
//! al. 2009): Map-Score, Overall Error and the cross-correlation coefficient, on the cells that
//! received LiDAR points, plus the cell-level decision scores of Pl_Pm(R) > 0.5.
//!
//! Formulas (the paper's printed ones are garbled; these are the standard definitions):
//! - Pl_Pm(R): plausibility transform of the cell mass ([`Mass::plausibility_road`]).
//! - Map-Score (Martin & Moravec 1996, normalised by the cells used): mean of
//!   1 + log2(p_match), p_match = Pl if the truth is road, else 1 − Pl, clamped below at
//!   [`MAP_SCORE_FLOOR`] (the paper's log2(Pl·1_R) is −∞ off the road). 1 for a perfect grid,
//!   0 for a vacuous one (Pl = 0.5), at least 1 + log2(1e-6) ≈ −18.93 per cell.
//! - Overall Error (Carlson 2005): mean |m(R) − 1_R|, on the mass m(R), not on Pl.
//! - Cross-correlation: (mean(Pl·1_R) − mean(Pl)·mean(1_R)) / (σ(Pl)·σ(1_R)), population σ
//!   (the paper prints '*' for the first '−'); NaN when either σ is 0 (e.g. a vacuous grid,
//!   or only road cells used).

use serde::Serialize;

use super::Mass;
use crate::eval::{Binary, Scores};

/// Lower clamp of p_match in the Map-Score, so that a confidently wrong cell scores
/// 1 + log2(1e-6) ≈ −18.93 instead of −∞.
pub const MAP_SCORE_FLOOR: f64 = 1e-6;

/// Channels of an estimated road grid cell (`ROADMAP_DIR/roadgrid/<index:06>.npy`,
/// float32 rows × cols × 5, C order).
pub const ROADGRID_CHANNELS: usize = 5;
/// Channel index of m({R}).
pub const CH_ROAD: usize = 0;
/// Channel index of m({¬R}).
pub const CH_NOT_ROAD: usize = 1;
/// Channel index of m(Ω).
pub const CH_OMEGA: usize = 2;
/// Channel index of the number of LiDAR points of this scan in the cell.
pub const CH_POINTS: usize = 3;
/// Channel index of the observed flag (1 if the cell received ≥ 1 point since it entered the grid).
pub const CH_OBSERVED: usize = 4;

/// Truth grid value of a do-not-care cell (schemas/grid.md).
pub const TRUTH_DONT_CARE: u8 = 255;
/// Truth grid value of a road cell.
pub const TRUTH_ROAD: u8 = 1;

/// Which estimated cells the metrics use (do-not-care truth cells are always left out).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CellSelection {
    /// `observed` = 1: cells that received at least one point since they entered the grid
    /// (the paper's 1_L).
    #[default]
    Observed,
    /// `points` > 0: cells hit by the current scan only.
    Scan,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MetricsError {
    #[error(
        "estimated grid has {found} values, expected {expected} ({cells} truth cells × {ROADGRID_CHANNELS} channels)"
    )]
    Length {
        cells: usize,
        expected: usize,
        found: usize,
    },
    #[error("cell {cell}: invalid mass (m(R) {road}, m(¬R) {not_road}, m(Ω) {omega}): values must be finite and ≥ 0")]
    InvalidMass {
        cell: usize,
        road: f32,
        not_road: f32,
        omega: f32,
    },
    #[error("plot: {0}")]
    Plot(String),
}

/// Metrics of one estimated grid against its truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GridMetrics {
    /// Cells used (selected and not do-not-care).
    pub cells: u64,
    /// Of those, truth road cells.
    pub road_cells: u64,
    pub map_score: f64,
    pub overall_error: f64,
    pub cross_correlation: f64,
    /// Pl_Pm(R) > 0.5 vs truth road.
    pub decision: Binary,
}

impl GridMetrics {
    /// Precision, recall, F1 and IoU of the decision (NaN where undefined).
    pub fn scores(&self) -> Scores {
        self.decision.scores()
    }
}

/// Map-Score: mean over cells of 1 + log2(max(p_match, [`MAP_SCORE_FLOOR`])), p_match = Pl if
/// the cell is road, else 1 − Pl. NaN for no cells. Panics if the slices differ in length.
pub fn map_score(pl_road: &[f64], truth_road: &[bool]) -> f64 {
    assert_eq!(pl_road.len(), truth_road.len(), "map_score: slice lengths");
    mean(pl_road.iter().zip(truth_road).map(|(&pl, &road)| {
        let p_match = if road { pl } else { 1.0 - pl };
        1.0 + p_match.max(MAP_SCORE_FLOOR).log2()
    }))
}

/// Overall Error: mean |m(R) − 1_R|. NaN for no cells. Panics if the slices differ in length.
pub fn overall_error(m_road: &[f64], truth_road: &[bool]) -> f64 {
    assert_eq!(
        m_road.len(),
        truth_road.len(),
        "overall_error: slice lengths"
    );
    mean(
        m_road
            .iter()
            .zip(truth_road)
            .map(|(&m, &road)| (m - road as u8 as f64).abs()),
    )
}

/// Cross-correlation coefficient of Pl and 1_R: covariance over the product of the
/// population standard deviations. NaN when either is 0 or there are no cells. Panics if
/// the slices differ in length.
pub fn cross_correlation(pl_road: &[f64], truth_road: &[bool]) -> f64 {
    assert_eq!(
        pl_road.len(),
        truth_road.len(),
        "cross_correlation: slice lengths"
    );
    let n = pl_road.len() as f64;
    if pl_road.is_empty() {
        return f64::NAN;
    }
    let y = |r: bool| r as u8 as f64;
    let mean_pl = pl_road.iter().sum::<f64>() / n;
    let mean_y = truth_road.iter().map(|&r| y(r)).sum::<f64>() / n;
    // Two-pass (centred) sums: the one-pass form cancels badly when Pl is nearly constant.
    let (mut cov, mut var_pl, mut var_y) = (0.0, 0.0, 0.0);
    for (&pl, &r) in pl_road.iter().zip(truth_road) {
        let (dp, dy) = (pl - mean_pl, y(r) - mean_y);
        cov += dp * dy;
        var_pl += dp * dp;
        var_y += dy * dy;
    }
    let denom = (var_pl * var_y).sqrt();
    if denom > 0.0 {
        cov / denom
    } else {
        f64::NAN
    }
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0u64);
    for v in values {
        sum += v;
        n += 1;
    }
    if n > 0 {
        sum / n as f64
    } else {
        f64::NAN
    }
}

/// All metrics of one estimated grid (`estimate`: rows × cols × [`ROADGRID_CHANNELS`]
/// float32, C order) against its truth grid (`truth`: rows × cols, 1 road, 0 not road,
/// 255 do-not-care), on the cells chosen by `cells`.
pub fn grid_metrics(
    estimate: &[f32],
    truth: &[u8],
    cells: CellSelection,
) -> Result<GridMetrics, MetricsError> {
    let expected = truth.len() * ROADGRID_CHANNELS;
    if estimate.len() != expected {
        return Err(MetricsError::Length {
            cells: truth.len(),
            expected,
            found: estimate.len(),
        });
    }
    let mut pl = Vec::new();
    let mut m_road = Vec::new();
    let mut road = Vec::new();
    let mut decision = Binary::default();
    for (i, (c, &t)) in estimate
        .chunks_exact(ROADGRID_CHANNELS)
        .zip(truth)
        .enumerate()
    {
        let used = match cells {
            CellSelection::Observed => c[CH_OBSERVED] > 0.5,
            CellSelection::Scan => c[CH_POINTS] > 0.0,
        };
        if !used || t == TRUTH_DONT_CARE {
            continue;
        }
        let (r, n, o) = (c[CH_ROAD], c[CH_NOT_ROAD], c[CH_OMEGA]);
        if ![r, n, o].iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(MetricsError::InvalidMass {
                cell: i,
                road: r,
                not_road: n,
                omega: o,
            });
        }
        let mass = Mass {
            road: r as f64,
            not_road: n as f64,
            omega: o as f64,
        };
        let p = mass.plausibility_road();
        let is_road = t == TRUTH_ROAD;
        decision.add(p > 0.5, is_road);
        pl.push(p);
        m_road.push(mass.road);
        road.push(is_road);
    }
    Ok(GridMetrics {
        cells: pl.len() as u64,
        road_cells: road.iter().filter(|&&r| r).count() as u64,
        map_score: map_score(&pl, &road),
        overall_error: overall_error(&m_road, &road),
        cross_correlation: cross_correlation(&pl, &road),
        decision,
    })
}

/// Mean and median of the finite values of a series (NaN ones left out and counted).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    pub mean: f64,
    pub median: f64,
    /// Finite values summarised.
    pub finite: u64,
    /// NaN or infinite values left out.
    pub not_finite: u64,
}

/// [`Stat`] of `values`; mean and median are NaN when no value is finite.
pub fn stat(values: &[f64]) -> Stat {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    };
    Stat {
        mean: mean(v.iter().copied()),
        median,
        finite: n as u64,
        not_finite: (values.len() - n) as u64,
    }
}

/// Width of [`render_plot`]'s image, pixels.
pub const PLOT_WIDTH_PX: u32 = 1200;
/// Height of [`render_plot`]'s image, pixels.
pub const PLOT_HEIGHT_PX: u32 = 900;

/// The three metrics over a drive as three stacked panels (Map-Score, Overall Error,
/// cross-correlation; as the paper's figure), one curve per series, `x` shared (scan index
/// or seconds since start, named by `x_label`). Each series is (legend label, metrics per x).
/// NaN values break the curve. Text uses DejaVu Sans embedded in the binary (no system fonts).
pub fn render_plot(
    x: &[f64],
    series: &[(&str, &[GridMetrics])],
    x_label: &str,
) -> Result<image::RgbImage, MetricsError> {
    use plotters::prelude::*;
    register_font();
    let (w, h) = (PLOT_WIDTH_PX, PLOT_HEIGHT_PX);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let err = |e: &dyn std::fmt::Display| MetricsError::Plot(e.to_string());
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let panels = root.split_evenly((3, 1));
        type Pick = fn(&GridMetrics) -> f64;
        let metrics: [(&str, Pick); 3] = [
            ("Map-Score", |m| m.map_score),
            ("Overall Error", |m| m.overall_error),
            ("Cross-correlation", |m| m.cross_correlation),
        ];
        let (x0, x1) = finite_range(x.iter().copied(), 0.0, 1.0);
        for (k, (panel, (name, pick))) in panels.iter().zip(metrics).enumerate() {
            let values = series.iter().flat_map(|(_, ms)| ms.iter().map(pick));
            let (y0, y1) = match k {
                1 => finite_range(values.chain([0.0]), 0.0, 1.0),
                2 => finite_range(values.chain([0.0, 1.0]), -1.0, 1.0),
                _ => finite_range(values.chain([0.0, 1.0]), 0.0, 1.0),
            };
            let pad = 0.05 * (y1 - y0);
            let mut chart = ChartBuilder::on(panel)
                .caption(name, ("sans-serif", 22))
                .margin(8)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(name)
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 16))
                .draw()
                .map_err(|e| err(&e))?;
            for (s, (label, ms)) in series.iter().enumerate() {
                let color = Palette99::pick(s).to_rgba().stroke_width(2);
                let mut first = true;
                for segment in finite_segments(x, ms, pick) {
                    let drawn = chart
                        .draw_series(LineSeries::new(segment, color))
                        .map_err(|e| err(&e))?;
                    if first {
                        drawn.label(*label).legend(move |(lx, ly)| {
                            PathElement::new(vec![(lx, ly), (lx + 20, ly)], color)
                        });
                        first = false;
                    }
                }
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    image::RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| MetricsError::Plot("image buffer size".into()))
}

/// (min, max) of the finite values, `fallback` when none, widened when flat.
fn finite_range(values: impl Iterator<Item = f64>, lo: f64, hi: f64) -> (f64, f64) {
    let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        a = a.min(v);
        b = b.max(v);
    }
    if a > b {
        (lo, hi)
    } else if a == b {
        (a - 0.5, b + 0.5)
    } else {
        (a, b)
    }
}

/// Runs of consecutive points whose x and value are both finite.
fn finite_segments(
    x: &[f64],
    ms: &[GridMetrics],
    pick: fn(&GridMetrics) -> f64,
) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for (&xi, m) in x.iter().zip(ms) {
        let y = pick(m);
        if xi.is_finite() && y.is_finite() {
            if let Some(last) = out.last_mut() {
                last.push((xi, y));
            }
        } else if out.last().is_some_and(|s| !s.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // DejaVu Sans is a valid TrueType font; a failure would only leave text undrawn.
        let _ = plotters::style::register_font(
            "sans-serif",
            plotters::style::FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(road: f32, not_road: f32, omega: f32, points: f32, observed: f32) -> [f32; 5] {
        [road, not_road, omega, points, observed]
    }

    fn flat(cells: &[[f32; 5]]) -> Vec<f32> {
        cells.iter().flatten().copied().collect()
    }

    #[test]
    fn hand_computed_values_on_a_four_cell_grid() {
        let est = flat(&[
            cell(0.6, 0.2, 0.2, 3.0, 1.0), // Pl = 0.8 / 1.2 = 2/3, road
            cell(0.1, 0.7, 0.2, 0.0, 1.0), // Pl = 0.3 / 1.2 = 1/4, not road
            cell(0.0, 0.0, 1.0, 1.0, 1.0), // Pl = 1/2, road
            cell(0.9, 0.1, 0.0, 2.0, 0.0), // not observed
        ]);
        let truth = [1u8, 0, 1, 0];
        let m = grid_metrics(&est, &truth, CellSelection::Observed).unwrap();
        assert_eq!((m.cells, m.road_cells), (3, 2));
        let ms = (1.0 + (2.0f64 / 3.0).log2() + 1.0 + 0.75f64.log2() + 1.0 + 0.5f64.log2()) / 3.0;
        assert!((m.map_score - ms).abs() < 1e-6, "{} vs {ms}", m.map_score);
        let oe = (0.4 + 0.1 + 1.0) / 3.0;
        assert!((m.overall_error - oe).abs() < 1e-6);
        // Pl = (2/3, 1/4, 1/2), y = (1, 0, 1): means 17/36, 2/3.
        let pl = [2.0 / 3.0, 0.25, 0.5];
        let y = [1.0, 0.0, 1.0];
        let (mp, my) = (17.0 / 36.0, 2.0 / 3.0);
        let cov: f64 = pl
            .iter()
            .zip(y)
            .map(|(p, y)| (p - mp) * (y - my))
            .sum::<f64>()
            / 3.0;
        let sp = (pl.iter().map(|p| (p - mp).powi(2)).sum::<f64>() / 3.0).sqrt();
        let sy = (y.iter().map(|y| (y - my).powi(2)).sum::<f64>() / 3.0).sqrt();
        // The paper's form: mean(Pl·1_R) − mean(Pl)·mean(1_R).
        let paper_cov = (2.0 / 3.0 + 0.5) / 3.0 - mp * my;
        assert!((cov - paper_cov).abs() < 1e-12);
        assert!((m.cross_correlation - cov / (sp * sy)).abs() < 1e-6);
        // Decision Pl > 0.5: cell 0 TP, cell 1 TN, cell 2 (Pl = 0.5) FN.
        assert_eq!(
            m.decision,
            Binary {
                tp: 1,
                fp: 0,
                fn_: 1,
                tn: 1
            }
        );
        // This scan only: cells 0 and 2 (points > 0), cell 3 has points but truth 0 → used too.
        let s = grid_metrics(&est, &truth, CellSelection::Scan).unwrap();
        assert_eq!((s.cells, s.road_cells), (3, 2));
        // Do-not-care truth drops the cell.
        let s = grid_metrics(&est, &[1, 255, 1, 255], CellSelection::Observed).unwrap();
        assert_eq!(s.cells, 2);
    }

    #[test]
    fn perfect_vacuous_and_inverted_grids() {
        let truth = [1u8, 1, 0, 0, 0, 1];
        let y: Vec<bool> = truth.iter().map(|&t| t == 1).collect();
        let perfect: Vec<f64> = y.iter().map(|&r| r as u8 as f64).collect();
        assert_eq!(map_score(&perfect, &y), 1.0);
        assert_eq!(overall_error(&perfect, &y), 0.0);
        assert_eq!(cross_correlation(&perfect, &y), 1.0);
        let vac = vec![0.5; y.len()];
        assert_eq!(map_score(&vac, &y), 0.0);
        assert_eq!(overall_error(&vec![0.0; y.len()], &y), 0.5);
        assert!(cross_correlation(&vac, &y).is_nan());
        let inverted: Vec<f64> = perfect.iter().map(|p| 1.0 - p).collect();
        assert_eq!(cross_correlation(&inverted, &y), -1.0);
        let floor = 1.0 + MAP_SCORE_FLOOR.log2();
        assert!((map_score(&inverted, &y) - floor).abs() < 1e-12);
        // The same through the grid layout and the mass plausibility transform.
        let cells: Vec<[f32; 5]> = y
            .iter()
            .map(|&r| cell(r as u8 as f32, !r as u8 as f32, 0.0, 1.0, 1.0))
            .collect();
        let m = grid_metrics(&flat(&cells), &truth, CellSelection::Observed).unwrap();
        assert_eq!(
            (m.map_score, m.overall_error, m.cross_correlation),
            (1.0, 0.0, 1.0)
        );
        let vacuous: Vec<[f32; 5]> = y.iter().map(|_| cell(0.0, 0.0, 1.0, 1.0, 1.0)).collect();
        let m = grid_metrics(&flat(&vacuous), &truth, CellSelection::Observed).unwrap();
        assert_eq!((m.map_score, m.overall_error), (0.0, 0.5));
        assert!(m.cross_correlation.is_nan());
    }

    #[test]
    fn cross_correlation_is_invariant_to_affine_rescaling() {
        let y = [true, false, true, true, false, false, true];
        let pl = [0.9, 0.2, 0.6, 0.7, 0.45, 0.1, 0.55];
        let cc = cross_correlation(&pl, &y);
        assert!(cc > 0.5 && cc < 1.0, "{cc}");
        for (a, b) in [(2.0, 0.0), (0.3, 0.1), (10.0, -4.0)] {
            let scaled: Vec<f64> = pl.iter().map(|p| a * p + b).collect();
            assert!((cross_correlation(&scaled, &y) - cc).abs() < 1e-12);
        }
        // A negative scale flips the sign.
        let neg: Vec<f64> = pl.iter().map(|p| 1.0 - 2.0 * p).collect();
        assert!((cross_correlation(&neg, &y) + cc).abs() < 1e-12);
    }

    #[test]
    fn map_score_floor_and_empty_selection() {
        assert!((map_score(&[0.0], &[true]) - (1.0 + 1e-6f64.log2())).abs() < 1e-12);
        let m = grid_metrics(
            &flat(&[cell(1.0, 0.0, 0.0, 0.0, 0.0)]),
            &[1],
            CellSelection::Observed,
        )
        .unwrap();
        assert_eq!(m.cells, 0);
        assert!(m.map_score.is_nan() && m.overall_error.is_nan() && m.cross_correlation.is_nan());
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let e = grid_metrics(&[0.0; 9], &[1, 0], CellSelection::Observed).unwrap_err();
        assert!(e.to_string().contains("expected 10") && e.to_string().contains("9 values"));
        let e = grid_metrics(
            &flat(&[cell(0.5, f32::NAN, 0.5, 1.0, 1.0)]),
            &[1],
            CellSelection::Observed,
        )
        .unwrap_err();
        assert!(e.to_string().contains("cell 0"), "{e}");
    }

    #[test]
    fn stat_skips_nan_and_takes_the_middle() {
        let s = stat(&[3.0, f64::NAN, 1.0, 2.0, 10.0]);
        assert_eq!((s.mean, s.median, s.finite, s.not_finite), (4.0, 2.5, 4, 1));
        assert!(stat(&[f64::NAN]).median.is_nan());
    }
}
