//! `labeler eval-grids`: estimated evidential road grids against map-derived ground-truth
//! grids, scan by scan (paper section 7.3).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use super::Ctx;
use crate::dataset::{self, npy};
use crate::error::Outcome;
use crate::eval::{Binary, Scores};
use crate::evidential::metrics::{self, CellSelection, GridMetrics, Stat, ROADGRID_CHANNELS};

/// Example: `labeler eval-grids out/roadmap --truth out/grids --cells observed`
///
/// Pairs each estimated road grid (ROADMAP_DIR/roadmap.csv, ROADMAP_DIR/roadgrid/<index:06>.npy:
/// float32 rows × cols × 5 = m_road, m_not_road, m_omega, points, observed) with the truth grid
/// of the same stamp_ns (GRIDS_DIR/grids.csv, GRIDS_DIR/<index:06>.npy from `labeler grids
/// --every-scan`), and computes on the chosen cells (do-not-care truth left out): Map-Score,
/// Overall Error, cross-correlation and the precision / recall / F1 / IoU of Pl(R) > 0.5.
/// Writes DIR/grid_metrics.csv (one row per matched scan) and DIR/grid_metrics.png (the three
/// curves over the drive); prints means and medians. Formulas in schemas/roadmap.md.
/// Exit code 3 when some estimated grid had no truth grid of the same stamp_ns.
#[derive(Debug, Args)]
pub struct EvalGridsArgs {
    /// Folder written by `labeler roadmap` (roadmap.csv and roadgrid/).
    #[arg(value_name = "ROADMAP_DIR")]
    pub roadmap: PathBuf,
    /// Folder written by `labeler grids RECORDING --every-scan` (grids.csv and <index:06>.npy).
    #[arg(long, value_name = "GRIDS_DIR")]
    pub truth: PathBuf,
    /// Cells used: "observed" (received ≥ 1 point since entering the grid, as the paper) or
    /// "scan" (hit by this scan's points only).
    #[arg(long, value_enum, default_value_t = Cells::Observed)]
    pub cells: Cells,
    /// Output folder (default: ROADMAP_DIR).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// `--cells` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Cells {
    Observed,
    Scan,
}

/// Failures of this command that name the file and what was expected.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalGridsError {
    #[error(transparent)]
    Npy(#[from] npy::NpyError),
    #[error("{path}: line {line}: {message}")]
    Csv {
        path: String,
        line: u64,
        message: String,
    },
    #[error("{path}: no column {column:?} (header: {header})")]
    MissingColumn {
        path: String,
        column: &'static str,
        header: String,
    },
    #[error(
        "{estimate}: shape {found:?}, expected {expected:?} (truth {truth} is {rows} × {cols}, × {ROADGRID_CHANNELS} channels)"
    )]
    Shape {
        estimate: String,
        truth: String,
        rows: usize,
        cols: usize,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error("{truth}: shape {found:?}, expected 2 dimensions (rows, cols)")]
    TruthShape { truth: String, found: Vec<usize> },
    #[error("{path}")]
    Metrics {
        path: String,
        source: metrics::MetricsError,
    },
    #[error("no estimated grid in {roadmap} has a truth grid of the same stamp_ns in {truth} ({estimated} estimated, {truths} truth)")]
    NoMatch {
        roadmap: String,
        truth: String,
        estimated: usize,
        truths: usize,
    },
}

/// One row of a CSV: (index, stamp_ns, file relative to its folder).
struct Entry {
    index: u64,
    stamp_ns: i64,
    file: PathBuf,
}

/// Read `index`, `stamp_ns` and (when `file_col` is given) the file column of `path`;
/// without one, the file is `<index:06>.npy`.
fn read_index(path: &Path, file_col: Option<&'static str>) -> Result<Vec<Entry>, EvalGridsError> {
    let shown = path.display().to_string();
    let mut rdr = csv::Reader::from_path(path).map_err(|e| EvalGridsError::Csv {
        path: shown.clone(),
        line: 0,
        message: e.to_string(),
    })?;
    let header = rdr
        .headers()
        .map_err(|e| EvalGridsError::Csv {
            path: shown.clone(),
            line: 1,
            message: e.to_string(),
        })?
        .clone();
    let col = |name: &'static str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| EvalGridsError::MissingColumn {
                path: shown.clone(),
                column: name,
                header: header.iter().collect::<Vec<_>>().join(","),
            })
    };
    let (ci, cs) = (col("index")?, col("stamp_ns")?);
    let cf = file_col.map(col).transpose()?;
    let mut out = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| EvalGridsError::Csv {
            path: shown.clone(),
            line: e.position().map_or(0, |p| p.line()),
            message: e.to_string(),
        })?;
        let line = rec.position().map_or(0, |p| p.line());
        let field = |c: usize, name: &str| {
            rec.get(c).ok_or_else(|| EvalGridsError::Csv {
                path: shown.clone(),
                line,
                message: format!("no {name} field"),
            })
        };
        let bad = |name: &str, v: &str| EvalGridsError::Csv {
            path: shown.clone(),
            line,
            message: format!("{name} {v:?} is not an integer"),
        };
        let iv = field(ci, "index")?;
        let index: u64 = iv.trim().parse().map_err(|_| bad("index", iv))?;
        let sv = field(cs, "stamp_ns")?;
        let stamp_ns: i64 = sv.trim().parse().map_err(|_| bad("stamp_ns", sv))?;
        let file = match cf {
            Some(c) => PathBuf::from(field(c, "file")?),
            None => PathBuf::from(format!("{index:06}.npy")),
        };
        out.push(Entry {
            index,
            stamp_ns,
            file,
        });
    }
    Ok(out)
}

/// Metrics of one pair of files.
fn eval_pair(
    estimate: &Path,
    truth: &Path,
    cells: CellSelection,
) -> Result<GridMetrics, EvalGridsError> {
    let (tshape, tvals) = npy::read_npy_u8(truth)?;
    let [rows, cols] = tshape[..] else {
        return Err(EvalGridsError::TruthShape {
            truth: truth.display().to_string(),
            found: tshape,
        });
    };
    let (eshape, evals) = npy::read_npy_f32(estimate)?;
    let expected = vec![rows, cols, ROADGRID_CHANNELS];
    if eshape != expected {
        return Err(EvalGridsError::Shape {
            estimate: estimate.display().to_string(),
            truth: truth.display().to_string(),
            rows,
            cols,
            expected,
            found: eshape,
        });
    }
    metrics::grid_metrics(&evals, &tvals, cells).map_err(|source| EvalGridsError::Metrics {
        path: estimate.display().to_string(),
        source,
    })
}

#[derive(Debug, Serialize)]
struct Summary {
    roadmap: String,
    truth: String,
    cells: CellSelection,
    matched: usize,
    /// Estimated grids without a truth grid of the same stamp_ns (skipped).
    unmatched_estimates: usize,
    /// Truth grids without an estimated grid of the same stamp_ns.
    unmatched_truth: usize,
    map_score: Stat,
    overall_error: Stat,
    cross_correlation: Stat,
    /// Pl(R) > 0.5 pooled over all matched cells of all scans.
    pooled: Scores,
    csv: String,
    png: String,
}

fn fmt(v: f64) -> String {
    format!("{v:.6}")
}

pub fn run(args: EvalGridsArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let cells = match args.cells {
        Cells::Observed => CellSelection::Observed,
        Cells::Scan => CellSelection::Scan,
    };
    let out_dir = args.out.clone().unwrap_or_else(|| args.roadmap.clone());
    let estimates = read_index(&args.roadmap.join("roadmap.csv"), Some("file"))?;
    let truths = read_index(&args.truth.join("grids.csv"), None)?;
    let mut by_stamp: BTreeMap<i64, &Entry> = BTreeMap::new();
    for t in &truths {
        by_stamp.entry(t.stamp_ns).or_insert(t);
    }
    let matched: Vec<(&Entry, &Entry)> = estimates
        .iter()
        .filter_map(|e| by_stamp.get(&e.stamp_ns).map(|t| (e, *t)))
        .collect();
    let unmatched_estimates = estimates.len() - matched.len();
    let used_truth: std::collections::BTreeSet<i64> =
        matched.iter().map(|(e, _)| e.stamp_ns).collect();
    let unmatched_truth = truths
        .iter()
        .filter(|t| !used_truth.contains(&t.stamp_ns))
        .count();
    if matched.is_empty() {
        return Err(EvalGridsError::NoMatch {
            roadmap: args.roadmap.display().to_string(),
            truth: args.truth.display().to_string(),
            estimated: estimates.len(),
            truths: truths.len(),
        }
        .into());
    }
    if unmatched_estimates > 0 {
        log::warn!("{unmatched_estimates} estimated grids have no truth grid of the same stamp_ns");
    }

    let bar = super::progress_bar(Some(matched.len() as u64), "grids", ctx);
    let mut rows: Vec<GridMetrics> = Vec::with_capacity(matched.len());
    for (e, t) in &matched {
        bar.inc(1);
        rows.push(eval_pair(
            &args.roadmap.join(&e.file),
            &args.truth.join(&t.file),
            cells,
        )?);
    }
    bar.finish_and_clear();

    let mut csv = String::from(
        "index,stamp_ns,cells,map_score,overall_error,cross_correlation,precision,recall,f1,iou\n",
    );
    let mut pooled = Binary::default();
    for ((e, _), m) in matched.iter().zip(&rows) {
        let s = m.scores();
        pooled.merge(&m.decision);
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            e.index,
            e.stamp_ns,
            m.cells,
            fmt(m.map_score),
            fmt(m.overall_error),
            fmt(m.cross_correlation),
            fmt(s.precision),
            fmt(s.recall),
            fmt(s.f1),
            fmt(s.iou)
        ));
    }
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let csv_path = out_dir.join("grid_metrics.csv");
    dataset::write_atomic(&csv_path, |w| w.write_all(csv.as_bytes()))
        .with_context(|| format!("cannot write {}", csv_path.display()))?;

    let t0 = matched[0].0.stamp_ns;
    let x: Vec<f64> = matched
        .iter()
        .map(|(e, _)| (e.stamp_ns - t0) as f64 * 1e-9)
        .collect();
    let label = args.roadmap.file_name().map_or_else(
        || "estimate".to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let img = metrics::render_plot(&x, &[(&label, &rows)], "time since first scan (s)")?;
    let png_path = out_dir.join("grid_metrics.png");
    crate::grid::write_png(&png_path, &img)
        .with_context(|| format!("cannot write {}", png_path.display()))?;

    let pick = |f: fn(&GridMetrics) -> f64| metrics::stat(&rows.iter().map(f).collect::<Vec<_>>());
    let summary = Summary {
        roadmap: args.roadmap.display().to_string(),
        truth: args.truth.display().to_string(),
        cells,
        matched: matched.len(),
        unmatched_estimates,
        unmatched_truth,
        map_score: pick(|m| m.map_score),
        overall_error: pick(|m| m.overall_error),
        cross_correlation: pick(|m| m.cross_correlation),
        pooled: pooled.scores(),
        csv: csv_path.display().to_string(),
        png: png_path.display().to_string(),
    };
    if ctx.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!(
            "matched            {} scans ({} estimated without truth, {} truth without estimate)",
            summary.matched, unmatched_estimates, unmatched_truth
        );
        let used = match cells {
            CellSelection::Observed => "observed (received a point since entering the grid)",
            CellSelection::Scan => "scan (hit by this scan)",
        };
        println!("cells              {used}, do-not-care left out");
        println!("                   mean        median      (finite / NaN)");
        for (name, s) in [
            ("map_score", &summary.map_score),
            ("overall_error", &summary.overall_error),
            ("cross_correlation", &summary.cross_correlation),
        ] {
            println!(
                "{name:<18} {:<11.4} {:<11.4} ({} / {})",
                s.mean, s.median, s.finite, s.not_finite
            );
        }
        let p = &summary.pooled;
        println!(
            "Pl > 0.5 (pooled)  precision {:.4}  recall {:.4}  F1 {:.4}  IoU {:.4}",
            p.precision, p.recall, p.f1, p.iou
        );
        println!("out                {}, {}", summary.csv, summary.png);
    }
    Ok(Outcome::from_lost(unmatched_estimates as u64))
}
