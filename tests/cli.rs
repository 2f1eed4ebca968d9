//! Process-level tests: exit codes and the shape of outputs.

use crate::common::labeler;

#[test]
fn help_exits_zero_and_lists_subcommands() {
    let out = labeler().arg("--help").output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    for sub in ["inspect", "decode", "map", "grid", "simulate"] {
        assert!(text.contains(sub), "--help does not mention {sub}:\n{text}");
    }
}

#[test]
fn usage_error_exits_two() {
    let out = labeler().args(["inspect"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = labeler().args(["no-such-command"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn missing_input_exits_one_and_names_the_file() {
    let out = labeler()
        .args(["inspect", "/nonexistent/drive.mcap"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/drive.mcap"), "{err}");
}

#[test]
fn bad_config_exits_one_and_names_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[decode]\nwrong_key = 3\n").unwrap();
    let out = labeler()
        .args(["--config", cfg.to_str().unwrap(), "inspect", "x.mcap"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("wrong_key") && err.contains("bad.toml"),
        "{err}"
    );
}

/// The CPU training recipe the README measures is a valid config of exactly those values.
#[test]
fn shipped_cpu_training_config_parses() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/train-cpu.toml");
    let out = labeler()
        .args(["--json", "config", "--config", path])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = &v["train"];
    assert_eq!(t["optimizer"], "adam", "{t}");
    assert_eq!(t["learning_rate"], 0.01, "{t}");
    assert_eq!(t["lr_decay_epochs"], 3, "{t}");
    assert_eq!(t["batch_size"], 2, "{t}");
    assert_eq!(t["epochs"], 12, "{t}");
    assert_eq!(t["width_divisor"], 4, "{t}");
}
