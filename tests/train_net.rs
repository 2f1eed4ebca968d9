//! `labeler train` end to end on a simulated drive (a light RoadSeg-Cartesian, width divisor
//! 4, two epochs on four scans), `--resume`, and the trained network as a mass source:
//! `classify eval` and `roadmap --models`, alone and fused with a GLR model.

use labeler::sources::load_source;

use crate::common::{label_short_drive, labeler_in, ok_json, simulate};

#[test]
fn train_resume_and_use_a_roadseg_model() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "7", "10s", &[]);
    label_short_drive(dir, "5m");
    let train = |epochs: &str, resume: bool| {
        let mut c = labeler_in(dir);
        c.args([
            "--json",
            "train",
            "out/dataset",
            "--variant",
            "roadseg-cartesian",
            "--out",
            "rc.safetensors",
            "--epochs",
            epochs,
            "--max-scans",
            "4",
            "--batch",
            "2",
            "--width-divisor",
            "4",
        ]);
        if resume {
            c.arg("--resume");
        }
        ok_json(&mut c)
    };
    let s = train("2", false);
    let rows = s["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{s}");
    for r in rows {
        assert!(r["train_loss"].as_f64().unwrap().is_finite(), "{s}");
        assert!(r["val_f1"].as_f64().is_some(), "{s}");
    }
    let csv = std::fs::read_to_string(dir.join("rc.safetensors.curves.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(dir.join("rc.safetensors.checkpoint.safetensors").exists());

    // Resume: the first two epochs are kept as they were, a third is added.
    let r = train("3", true);
    let rows3 = r["rows"].as_array().unwrap();
    assert_eq!(rows3.len(), 3, "{r}");
    assert_eq!(&rows3[..2], &rows[..], "{r}");

    // The model is a mass source like a GLR model.
    let src = load_source(&dir.join("rc.safetensors")).unwrap();
    assert_eq!(src.name(), "rc");
    ok_json(labeler_in(dir).args([
        "--json",
        "classify",
        "train",
        "out/dataset",
        "--features",
        "cartesian",
        "--out",
        "cart.json",
        "--max-points",
        "20000",
    ]));
    let e = ok_json(labeler_in(dir).args([
        "--json",
        "classify",
        "eval",
        "out/dataset",
        "--models",
        "rc.safetensors,cart.json",
        "--split",
        "val",
    ]));
    eprintln!("eval: {e}");
    for row in e["results"].as_array().unwrap() {
        let h = row["mean_entropy_misclassified_bits"].as_f64().unwrap();
        assert!(h.is_finite() && h >= 0.0, "{row}");
    }

    // α re-derived from the training scans, then from decoded (unlabelled) range images:
    // the sum of α, hence the logit, is kept; the source is recorded.
    let vanilla =
        labeler::nn::NetworkModel::load(&dir.join("rc.safetensors"), &burn::tensor::Device::flex())
            .unwrap();
    let sum0: f64 = vanilla.info.alpha.iter().sum();
    let a = ok_json(labeler_in(dir).args([
        "--json",
        "classify",
        "alpha",
        "rc.safetensors",
        "out/dataset",
        "--out",
        "rc-train.safetensors",
    ]));
    let alpha: Vec<f64> = a["alpha"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(alpha.len(), vanilla.info.alpha.len(), "{a}");
    assert!(
        (alpha.iter().sum::<f64>() - sum0).abs() < 1e-4 * sum0.abs().max(1.0),
        "{a}"
    );
    assert_ne!(alpha, vanilla.info.alpha, "{a}");
    assert_eq!(a["alpha_from"], "training", "{a}");
    let rec = std::fs::read_dir(dir.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .unwrap();
    labeler_in(dir)
        .args([
            "decode",
            rec.to_str().unwrap(),
            "--out",
            "decoded",
            "--format",
            "npy",
            "--complete-only",
        ])
        .assert()
        .success();
    let u = ok_json(labeler_in(dir).args([
        "--json",
        "classify",
        "alpha",
        "rc.safetensors",
        "decoded",
        "--out",
        "rc-unlabelled.safetensors",
    ]));
    assert_eq!(u["alpha_from"], "unlabelled", "{u}");
    assert!(u["images"].as_u64().unwrap() >= 50, "{u}");
    let e3 = ok_json(labeler_in(dir).args([
        "--json",
        "classify",
        "eval",
        "out/dataset",
        "--models",
        "rc.safetensors,rc-train.safetensors,rc-unlabelled.safetensors",
    ]));
    let rows = e3["results"].as_array().unwrap();
    assert_eq!(rows.len(), 7, "{e3}");
    let rm = ok_json(labeler_in(dir).args([
        "--json",
        "roadmap",
        rec.to_str().unwrap(),
        "--models",
        "rc.safetensors,cart.json",
        "--out",
        "roadmap",
        "--duration",
        "1.5",
    ]));
    assert!(rm["mapped"].as_u64().unwrap() >= 10, "{rm}");
}
