//! The engines a sharded run is meant for: the Slurm scripts' bodies run as array tasks (the
//! array variables set as Slurm sets them), and the Ray driver against a local head node on
//! 127.0.0.1 with one shard failing once (Ray retries it). Both merged datasets must equal an
//! unsharded run's (`common::assert_merged_equals`).

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{assert_merged_equals, labeler_in, ok_json, simulate};

const RUN_ARGS: [&str; 4] = ["--every", "5m", "--window", "2s"];

/// A short drive and its unsharded dataset at out/whole.
fn drive(dir: &Path) -> PathBuf {
    simulate(dir, "4", "6s", &["--no-truth"]);
    ok_json(
        labeler_in(dir)
            .args(["--json", "run", "--out", "out", "--name", "whole"])
            .args(RUN_ARGS),
    );
    dir.join("out/whole")
}

fn labeler_bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("labeler")
}

#[test]
fn slurm_array_scripts_label_and_merge_like_one_run() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let whole = drive(dir);
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm");
    // Slurm numbers this array 0..2 (--array=0-2): the scripts map it to shards 1..3.
    for task in 0..3 {
        let out = Command::new("bash")
            .arg(scripts.join("label.sbatch"))
            .current_dir(dir)
            .env("SLURM_ARRAY_TASK_ID", task.to_string())
            .env("SLURM_ARRAY_TASK_MIN", "0")
            .env("SLURM_ARRAY_TASK_MAX", "2")
            .env("SLURM_ARRAY_TASK_COUNT", "3")
            .env("SLURM_CPUS_PER_TASK", "1")
            .env("LABELER", labeler_bin())
            .env("NAME", "ds")
            .env("RUN_ARGS", RUN_ARGS.join(" "))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "task {task}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(dir.join(format!("out/ds-shard-{}-of-3", task + 1)).is_dir());
    }
    let out = Command::new("bash")
        .arg(scripts.join("merge.sbatch"))
        .current_dir(dir)
        .env("SHARDS", "3")
        .env("LABELER", labeler_bin())
        .env("NAME", "ds")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_merged_equals(&whole, &dir.join("out/ds"));
    // Not an array task: a clear refusal.
    let out = Command::new("bash")
        .arg(scripts.join("label.sbatch"))
        .current_dir(dir)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an array task"));
}

/// `ray stop` when the test ends, however it ends.
struct RayHead {
    ray: PathBuf,
    env: Vec<(String, String)>,
}

impl Drop for RayHead {
    fn drop(&mut self) {
        let _ = Command::new(&self.ray)
            .args(["stop", "--force"])
            .envs(self.env.iter().cloned())
            .output();
    }
}

#[test]
fn ray_driver_labels_shards_retries_and_merges_like_one_run() {
    let Some(python) = std::env::var_os("LABELER_RAY_PYTHON") else {
        eprintln!(
            "skipped: LABELER_RAY_PYTHON is not set (a python with ray installed; .ci/run \
             creates one)"
        );
        return;
    };
    let python = PathBuf::from(python);
    let probe = Command::new(&python).args(["-c", "import ray"]).output();
    if !probe.as_ref().is_ok_and(|o| o.status.success()) {
        eprintln!("skipped: {} cannot import ray", python.display());
        return;
    }
    let ray = python.with_file_name("ray");
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let whole = drive(dir);

    // Ray ≥ 2.5x wants a token: one made for this cluster, in the test's folder.
    let token = dir.join("ray_token");
    std::fs::write(&token, format!("{:032x}\n", rand::random::<u128>())).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let env = vec![
        (
            "RAY_AUTH_TOKEN_PATH".to_string(),
            token.display().to_string(),
        ),
        ("RAY_USAGE_STATS_ENABLED".to_string(), "0".to_string()),
    ];
    let head = RayHead {
        ray: ray.clone(),
        env: env.clone(),
    };
    let out = Command::new(&head.ray)
        .args(["start", "--head", "--node-ip-address", "127.0.0.1"])
        .args(["--port", &port.to_string(), "--num-cpus", "2"])
        .args(["--include-dashboard", "false", "--disable-usage-stats"])
        .envs(env.iter().cloned())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ray start: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Shard 2 fails on its first try: the driver's task is retried.
    let wrapper = dir.join("flaky_labeler.sh");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\ncase \"$*\" in *'--shard 2/3'*) [ -e {m} ] || {{ touch {m}; echo \
             'injected failure' >&2; exit 1; }};; esac\nexec {bin} \"$@\"\n",
            m = dir.join("failed_once").display(),
            bin = labeler_bin().display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(
        &wrapper,
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
    let driver = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/labeler_ray.py");
    let out = Command::new(&python)
        .arg(&driver)
        .args(["--address", &format!("127.0.0.1:{port}"), "--shards", "3"])
        .args(["--retries", "2", "--name", "ds", "--labeler"])
        .arg(&wrapper)
        .arg("--workdir")
        .arg(dir)
        .arg("--")
        .args(RUN_ARGS)
        .current_dir(dir)
        .envs(env.iter().cloned())
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    assert!(dir.join("failed_once").exists(), "the failure was injected");
    let summary = crate::common::json_of(&out.stdout);
    assert_eq!(
        summary["shards"].as_array().map(Vec::len),
        Some(3),
        "{summary}"
    );
    assert_merged_equals(&whole, &dir.join("out/ds"));
    drop(head);
}
