//! `labeler eval-grids` on a simulated drive: ground-truth grids from the real `labeler grids`,
//! estimated road grids derived from them in the documented npy layout (perfect, noisy,
//! shifted, vacuous), metric ordering, exact values, CSV rows, the PNG and error messages.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use labeler::dataset::npy::{read_npy_u8, write_f32};
use rand::{Rng, SeedableRng};
use serde_json::Value;

use crate::common::{json_of, labeler_in, simulate};

/// One truth grid as `labeler grids` wrote it.
struct Truth {
    stamp_ns: i64,
    rows: usize,
    cols: usize,
    cells: Vec<u8>,
}

/// A simulated 1 s drive and its every-scan truth grids (40 m × 30 m at 0.4 m to stay quick),
/// shared by the tests of this file.
struct Drive {
    _tmp: tempfile::TempDir,
    dir: PathBuf,
    truths: Vec<Truth>,
}

fn drive() -> &'static Drive {
    static DRIVE: OnceLock<Drive> = OnceLock::new();
    DRIVE.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().to_path_buf();
        std::fs::write(
            dir.join("labeler.toml"),
            "[grid]\nlength_m = 40.0\nwidth_m = 30.0\nresolution_m = 0.4\n",
        )
        .unwrap();
        simulate(&dir, "5", "1s", &[]);
        labeler_in(&dir)
            .args([
                "grids",
                "recordings/roundabout_s5.mcap",
                "--every-scan",
                "--out",
                "truth",
            ])
            .assert()
            .success();
        let csv = std::fs::read_to_string(dir.join("truth/grids.csv")).unwrap();
        let mut truths = Vec::new();
        for line in csv.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let index: usize = f[0].parse().unwrap();
            let (shape, cells) = read_npy_u8(&dir.join(format!("truth/{index:06}.npy"))).unwrap();
            truths.push(Truth {
                stamp_ns: f[1].parse().unwrap(),
                rows: shape[0],
                cols: shape[1],
                cells,
            });
        }
        assert!(truths.len() >= 5, "{} truth grids", truths.len());
        Drive {
            _tmp: tmp,
            dir,
            truths,
        }
    })
}

/// Cells the synthetic mapper "observed": within 12 m of the vehicle; "points" this scan on
/// every other row of those within 8 m.
fn observed_points(t: &Truth, r: usize, c: usize) -> (f32, f32) {
    let x = (t.rows as f64 / 2.0 - r as f64 - 0.5) * 0.4;
    let y = (t.cols as f64 / 2.0 - c as f64 - 0.5) * 0.4;
    let d = x.hypot(y);
    let observed = (d < 12.0) as u8 as f32;
    let points = if d < 8.0 && r.is_multiple_of(2) {
        3.0
    } else {
        0.0
    };
    (observed, points)
}

#[derive(Clone, Copy)]
enum Kind {
    Perfect,
    /// m = 0.8 on the true class, 0.2 on Ω, and 5 % of the cells on the wrong class.
    Noisy,
    /// The noiseless 0.8 / 0.2 grid shifted sideways by 5 cells (2 m).
    Shifted,
    Vacuous,
}

fn mass_of(road: bool, certain: bool) -> [f32; 3] {
    match (road, certain) {
        (true, true) => [1.0, 0.0, 0.0],
        (false, true) => [0.0, 1.0, 0.0],
        (true, false) => [0.8, 0.0, 0.2],
        (false, false) => [0.0, 0.8, 0.2],
    }
}

/// Write ROADMAP_DIR (roadmap.csv, roadgrid/<index:06>.npy) for every truth grid.
fn write_roadmap(dir: &Path, truths: &[Truth], kind: Kind) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut csv = String::from("index,stamp_ns,east_m,north_m,yaw_rad,points,objects,file\n");
    for (i, t) in truths.iter().enumerate() {
        let mut data = Vec::with_capacity(t.rows * t.cols * 5);
        for r in 0..t.rows {
            for c in 0..t.cols {
                let road_at = |c: usize| t.cells[r * t.cols + c] == 1;
                let m = match kind {
                    Kind::Perfect => mass_of(road_at(c), true),
                    Kind::Noisy => mass_of(road_at(c) ^ rng.random_bool(0.05), false),
                    Kind::Shifted => mass_of(road_at((c + 5).min(t.cols - 1)), false),
                    Kind::Vacuous => [0.0, 0.0, 1.0],
                };
                let (observed, points) = observed_points(t, r, c);
                data.extend_from_slice(&[m[0], m[1], m[2], points, observed]);
            }
        }
        let file = format!("roadgrid/{i:06}.npy");
        write_f32(&dir.join(&file), &[t.rows, t.cols, 5], &data).unwrap();
        csv.push_str(&format!("{i},{},0,0,0,0,0,{file}\n", t.stamp_ns));
    }
    std::fs::write(dir.join("roadmap.csv"), csv).unwrap();
}

struct Run {
    summary: Value,
    /// CSV rows: (index, stamp_ns, cells, map_score, overall_error, cross_correlation, …).
    rows: Vec<Vec<String>>,
}

fn eval(dir: &Path, roadmap: &str, extra: &[&str]) -> Run {
    let out = labeler_in(dir)
        .args(["--json", "eval-grids", roadmap, "--truth", "truth"])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = json_of(&out.stdout);
    let csv = std::fs::read_to_string(dir.join(roadmap).join("grid_metrics.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("index,stamp_ns,cells,map_score,overall_error,cross_correlation,precision,recall,f1,iou")
    );
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    Run { summary, rows }
}

fn col(run: &Run, c: usize) -> Vec<f64> {
    run.rows.iter().map(|r| r[c].parse().unwrap()).collect()
}

#[test]
fn metrics_order_perfect_noisy_shifted_vacuous_grids_along_a_drive() {
    let d = drive();
    let kinds = [
        ("perfect", Kind::Perfect),
        ("noisy", Kind::Noisy),
        ("shifted", Kind::Shifted),
        ("vacuous", Kind::Vacuous),
    ];
    for (name, kind) in kinds {
        write_roadmap(&d.dir.join(name), &d.truths, kind);
    }
    let runs: Vec<Run> = kinds.iter().map(|(n, _)| eval(&d.dir, n, &[])).collect();
    let n = d.truths.len();

    // Rows: one per scan, index and stamp from roadmap.csv, cells counted independently.
    for run in &runs {
        assert_eq!(run.rows.len(), n);
        assert_eq!(run.summary["matched"], n);
        assert_eq!(run.summary["unmatched_estimates"], 0);
        for (i, (row, t)) in run.rows.iter().zip(&d.truths).enumerate() {
            assert_eq!(row[0], i.to_string());
            assert_eq!(row[1], t.stamp_ns.to_string());
            let expected = (0..t.rows * t.cols)
                .filter(|&k| {
                    observed_points(t, k / t.cols, k % t.cols).0 == 1.0 && t.cells[k] != 255
                })
                .count();
            assert!(expected > 1000);
            assert_eq!(row[2], expected.to_string());
        }
    }

    // Perfect: exact identities on every scan.
    let p = &runs[0];
    for c in [3, 6, 7, 8, 9] {
        assert!(col(p, c).iter().all(|&v| v == 1.0), "column {c}");
    }
    assert!(col(p, 4).iter().all(|&v| v == 0.0));
    assert!(col(p, 5).iter().all(|&v| v == 1.0));
    // Vacuous: Map-Score 0, OE = fraction of road cells, CC undefined (σ(Pl) = 0) → NaN.
    let v = &runs[3];
    for (row, t) in v.rows.iter().zip(&d.truths) {
        assert_eq!(row[3].parse::<f64>().unwrap(), 0.0);
        let (mut used, mut road) = (0usize, 0usize);
        for k in 0..t.rows * t.cols {
            if observed_points(t, k / t.cols, k % t.cols).0 == 1.0 && t.cells[k] != 255 {
                used += 1;
                road += (t.cells[k] == 1) as usize;
            }
        }
        assert!(
            road > 0 && road < used,
            "the drive must see road and not road"
        );
        let oe: f64 = row[4].parse().unwrap();
        assert!((oe - road as f64 / used as f64).abs() < 1e-6);
        assert_eq!(row[5], "NaN");
    }

    // Ordering, scan by scan: Map-Score and CC decrease, OE increases.
    let (ms, oe, cc): (Vec<_>, Vec<_>, Vec<_>) = (
        runs.iter().map(|r| col(r, 3)).collect(),
        runs.iter().map(|r| col(r, 4)).collect(),
        runs.iter().map(|r| col(r, 5)).collect(),
    );
    for s in 0..n {
        let at = |v: &Vec<Vec<f64>>| v.iter().map(|k| k[s]).collect::<Vec<_>>();
        let (m, o, c) = (at(&ms), at(&oe), at(&cc));
        eprintln!("scan {s}: map-score {m:?} OE {o:?} CC {c:?}");
        assert!(m[0] > m[1] && m[1] > m[2] && m[2] > m[3], "map-score {m:?}");
        assert!(
            o[0] < o[1] && o[1] < o[2] && o[2] < o[3],
            "overall error {o:?}"
        );
        assert!(
            c[0] > c[1] && c[1] > c[2] && c[3].is_nan(),
            "cross-correlation {c:?}"
        );
    }
    assert_eq!(runs[0].summary["map_score"]["median"], 1.0);
    assert_eq!(runs[3].summary["cross_correlation"]["not_finite"], n);

    // This scan's cells only: fewer cells, same identities.
    let scan = eval(&d.dir, "perfect", &["--cells", "scan"]);
    for (row, t) in scan.rows.iter().zip(&d.truths) {
        let expected = (0..t.rows * t.cols)
            .filter(|&k| observed_points(t, k / t.cols, k % t.cols).1 > 0.0 && t.cells[k] != 255)
            .count();
        assert_eq!(row[2], expected.to_string());
        assert_eq!(row[3], "1.000000");
    }

    // The plot: right size, and curves, axes and text drawn (not a blank page).
    let png = std::fs::read(d.dir.join("noisy/grid_metrics.png")).unwrap();
    let img = image::load_from_memory_with_format(&png, image::ImageFormat::Png)
        .unwrap()
        .to_rgb8();
    assert_eq!(img.dimensions(), (1200, 900));
    let dark = img.pixels().filter(|p| p.0.iter().all(|&c| c < 80)).count();
    let coloured = img
        .pixels()
        .filter(|p| {
            let (mx, mn) = (*p.0.iter().max().unwrap(), *p.0.iter().min().unwrap());
            mx - mn > 100
        })
        .count();
    assert!(dark > 5_000, "{dark} dark pixels (axes, text)");
    assert!(coloured > 1_000, "{coloured} coloured pixels (curves)");
    // Each of the three panels has its curve.
    for k in 0..3u32 {
        let in_panel = img
            .enumerate_pixels()
            .filter(|(_, y, p)| {
                *y >= k * 300 && *y < (k + 1) * 300 && {
                    let (mx, mn) = (*p.0.iter().max().unwrap(), *p.0.iter().min().unwrap());
                    mx - mn > 100
                }
            })
            .count();
        assert!(in_panel > 200, "panel {k}: {in_panel} coloured pixels");
    }
}

#[test]
fn errors_name_files_and_shapes_and_unmatched_scans_are_counted() {
    let d = drive();
    let root = d.dir.join("errors");
    let setup = |name: &str| {
        let dir = root.join(name);
        write_roadmap(&dir, &d.truths[..2], Kind::Perfect);
        dir
    };
    let run = |name: &str| {
        labeler_in(&d.dir)
            .args(["eval-grids", &format!("errors/{name}"), "--truth", "truth"])
            .output()
            .unwrap()
    };

    // A missing estimated grid: exit 1, the message names the file.
    let dir = setup("missing");
    std::fs::remove_file(dir.join("roadgrid/000001.npy")).unwrap();
    let out = run("missing");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("roadgrid/000001.npy"), "{err}");

    // Wrong shape: expected (rows, cols, 5) vs found.
    let dir = setup("shape");
    let t = &d.truths[1];
    write_f32(
        &dir.join("roadgrid/000001.npy"),
        &[t.rows, t.cols, 4],
        &vec![0.0; t.rows * t.cols * 4],
    )
    .unwrap();
    let out = run("shape");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    let (r, c) = (t.rows, t.cols);
    assert!(
        err.contains("roadgrid/000001.npy")
            && err.contains(&format!("[{r}, {c}, 4]"))
            && err.contains(&format!("expected [{r}, {c}, 5]")),
        "{err}"
    );

    // A truth grid of the wrong dtype: the file and the dtype are named.
    let dir = setup("dtype");
    let csv = std::fs::read_to_string(dir.join("roadmap.csv")).unwrap();
    std::fs::write(
        dir.join("roadmap.csv"),
        csv.replace("roadgrid/000000.npy", "../../truth/000000.npy"),
    )
    .unwrap();
    let out = run("dtype");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("truth/000000.npy") && err.contains("float32"),
        "{err}"
    );

    // A roadmap.csv without the file column names the column and the file.
    let dir = setup("header");
    let csv = std::fs::read_to_string(dir.join("roadmap.csv")).unwrap();
    std::fs::write(dir.join("roadmap.csv"), csv.replace(",file", ",path")).unwrap();
    let out = run("header");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("roadmap.csv") && err.contains("\"file\""),
        "{err}"
    );

    // An estimated grid whose stamp has no truth grid: skipped, counted, exit code 3.
    let dir = setup("unmatched");
    let mut csv = std::fs::read_to_string(dir.join("roadmap.csv")).unwrap();
    csv.push_str("2,1,0,0,0,0,0,roadgrid/000001.npy\n");
    std::fs::write(dir.join("roadmap.csv"), csv).unwrap();
    let out = labeler_in(&d.dir)
        .args([
            "--json",
            "eval-grids",
            "errors/unmatched",
            "--truth",
            "truth",
        ])
        .args(["--out", "errors/unmatched_out"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    let s = json_of(&out.stdout);
    assert_eq!(s["matched"], 2);
    assert_eq!(s["unmatched_estimates"], 1);
    assert_eq!(s["unmatched_truth"], d.truths.len() - 2);
    let rows = std::fs::read_to_string(root.join("unmatched_out/grid_metrics.csv")).unwrap();
    assert_eq!(rows.lines().count(), 3);
    assert!(root.join("unmatched_out/grid_metrics.png").exists());

    // No stamp in common: an error saying so.
    let dir = setup("nomatch");
    std::fs::write(
        dir.join("roadmap.csv"),
        "index,stamp_ns,east_m,north_m,yaw_rad,points,objects,file\n0,1,0,0,0,0,0,roadgrid/000000.npy\n",
    )
    .unwrap();
    let out = run("nomatch");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("same stamp_ns"), "{err}");
}
