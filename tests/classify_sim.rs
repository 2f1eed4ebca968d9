//! Issue 6 acceptance on a simulated drive: `labeler simulate` + `run`, then the three GLR
//! variants trained with `labeler classify train`, scored with `classify eval` (fused point F1
//! on the val split above each single variant), masses from `classify predict` and
//! `load_source`, the plausibility identity of the fusion, and the model JSON round trip.

use labeler::dataset::npy::read_npy_f32;
use labeler::evidential::features::{self, FeatureSet};
use labeler::evidential::fuse_pairwise;
use labeler::evidential::glr::GlrModel;
use labeler::sources::load_source;

use crate::common::{label_short_drive, labeler_in, ok_json, simulate};

#[test]
fn fused_glr_classifiers_beat_each_variant_on_a_simulated_drive() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "7", "15s", &[]);
    let (run, split) = label_short_drive(dir, "3m");
    let scans = run["scans"].as_u64().unwrap();
    assert!(scans >= 15, "{run}");
    assert!(split["val_tiles"].as_u64().unwrap() >= 3, "{split}");
    eprintln!("{scans} scans, split {split}");

    let mut single_f1 = Vec::new();
    for set in FeatureSet::ALL {
        let s = ok_json(labeler_in(dir).args([
            "--json",
            "classify",
            "train",
            "out/dataset",
            "--features",
            set.name(),
            "--out",
            &format!("{}.json", set.name()),
            "--max-points",
            "60000",
        ]));
        eprintln!("train {}: {s}", set.name());
        assert!(s["converged"].as_bool().unwrap(), "{s}");
        // Model JSON round trip: load, save, load again.
        let path = dir.join(format!("{}.json", set.name()));
        let m = GlrModel::load(&path).unwrap();
        assert_eq!(m.features, set);
        assert!((m.alpha.iter().sum::<f64>() - m.beta0).abs() < 1e-9);
        let again = dir.join(format!("{}.again.json", set.name()));
        m.save(&again).unwrap();
        assert!(GlrModel::load(&again).unwrap().same_within(&m, 1e-15));
        assert_eq!(load_source(&path).unwrap().name(), set.name());
    }

    let models = "cartesian.json,spherical.json,intensity.json";
    let e = ok_json(labeler_in(dir).args([
        "--json",
        "classify",
        "eval",
        "out/dataset",
        "--models",
        models,
        "--split",
        "val",
    ]));
    let rows = e["results"].as_array().unwrap();
    assert_eq!(rows.len(), 7, "{e}");
    eprintln!(
        "{:<36} {:>9} {:>9} {:>9} {:>9}",
        "val", "precision", "recall", "F1", "IoU"
    );
    for r in rows {
        let names: Vec<&str> = r["models"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        eprintln!(
            "{:<36} {:>9.4} {:>9.4} {:>9.4} {:>9.4}",
            names.join(" + "),
            r["precision"].as_f64().unwrap(),
            r["recall"].as_f64().unwrap(),
            r["f1"].as_f64().unwrap(),
            r["iou"].as_f64().unwrap()
        );
        if names.len() == 1 {
            single_f1.push(r["f1"].as_f64().unwrap());
        }
    }
    let fused = rows[6]["f1"].as_f64().unwrap();
    assert_eq!(rows[6]["models"].as_array().unwrap().len(), 3);
    for (set, f1) in FeatureSet::ALL.iter().zip(&single_f1) {
        assert!(
            fused > *f1,
            "fused F1 {fused:.4} ≤ {} F1 {f1:.4}",
            set.name()
        );
    }

    // Per-pixel checks on one validation scan, through the library: masses sum to 1 and the
    // plausibility of the fused masses is the normalised product of the models' probabilities
    // (computed from the logistic formula, not from the masses).
    let ds = dir.join("out/dataset");
    let val = std::fs::read_to_string(ds.join("splits/val.txt")).unwrap();
    let name = val.lines().next().unwrap().to_string();
    let (shape, image) = read_npy_f32(&ds.join(format!("scans/{name}.npy"))).unwrap();
    let (rows_n, cols, ch) = (shape[0], shape[1], shape[2]);
    // The decoder's 9 channels only, as the grid mapper will give them.
    let decoder: Vec<f32> = image
        .chunks(ch)
        .flat_map(|p| p[..9].iter().copied())
        .collect();
    let sources: Vec<_> = FeatureSet::ALL
        .iter()
        .map(|s| load_source(&dir.join(format!("{}.json", s.name()))).unwrap())
        .collect();
    let masses: Vec<_> = sources
        .iter()
        .map(|s| s.masses(&decoder, rows_n, cols, 9))
        .collect();
    let glrs: Vec<GlrModel> = FeatureSet::ALL
        .iter()
        .map(|s| GlrModel::load(&dir.join(format!("{}.json", s.name()))).unwrap())
        .collect();
    let feats: Vec<_> = glrs
        .iter()
        .map(|m| features::compute(m.features, &decoder, rows_n, cols, 9).unwrap())
        .collect();
    let mut checked = 0;
    for k in 0..feats[0].pixels.len() {
        let pix = feats[0].pixels[k];
        let (mut pp, mut pq) = (1.0, 1.0);
        for (m, f) in glrs.iter().zip(&feats) {
            assert_eq!(f.pixels[k], pix);
            let p = m.probability(&f.values[k * f.dim..][..f.dim]);
            pp *= p;
            pq *= 1.0 - p;
        }
        let per: Vec<_> = masses.iter().map(|v| v[pix]).collect();
        for m in &per {
            assert!((m.total() - 1.0).abs() < 1e-12, "{m:?}");
        }
        let (fused, _) = fuse_pairwise(&per);
        assert!((fused.total() - 1.0).abs() < 1e-12);
        let want = pp / (pp + pq);
        assert!(
            (fused.plausibility_road() - want).abs() < 1e-9,
            "pixel {pix}: {} vs {want}",
            fused.plausibility_road()
        );
        checked += 1;
    }
    assert!(checked > 10_000, "{checked}");
    let invalid = (0..rows_n * cols)
        .find(|&p| image[p * ch + 7] == 0.0)
        .unwrap();
    assert_eq!(masses[0][invalid], labeler::evidential::Mass::VACUOUS);

    // `classify predict`: the file's fused channels are the fusion of its per-model channels.
    ok_json(labeler_in(dir).args([
        "--json",
        "classify",
        "predict",
        "out/dataset",
        "--models",
        models,
        "--split",
        "val",
        "--out",
        "pred",
    ]));
    let (pshape, pred) = read_npy_f32(&dir.join(format!("pred/{name}.npy"))).unwrap();
    assert_eq!(pshape, vec![rows_n, cols, 13]);
    for pix in (0..rows_n * cols).step_by(97) {
        let o = &pred[pix * 13..][..13];
        for j in 0..4 {
            let s: f32 = o[3 * j..3 * j + 3].iter().sum();
            assert!((s - 1.0).abs() < 1e-5, "{o:?}");
        }
        let per: Vec<_> = masses.iter().map(|v| v[pix]).collect();
        let (f, k) = fuse_pairwise(&per);
        assert!((o[9] as f64 - f.road).abs() < 1e-6 && (o[12] as f64 - k).abs() < 1e-6);
    }
}
