//! PCD `binary_compressed` files from another writer (pypcd4 over liblzf, see
//! `tests/data/pcd/make_fixtures.py`) read as the same cloud written `binary`.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use labeler::dataset::pcd::read_pcd;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/pcd")
        .join(name)
}

#[test]
fn binary_compressed_reads_as_the_binary_twin() {
    let plain = read_pcd(&std::fs::read(fixture("cloud_binary.pcd")).unwrap()).unwrap();
    let packed = std::fs::read(fixture("cloud_binary_compressed.pcd")).unwrap();
    // The fixture is compressed (not stored) and smaller than its twin.
    assert!(packed.windows(23).any(|w| w == b"DATA binary_compressed\n"));
    let twin_len = std::fs::metadata(fixture("cloud_binary.pcd"))
        .unwrap()
        .len();
    assert!((packed.len() as u64) < twin_len);
    let cloud = read_pcd(&packed).unwrap();
    assert_eq!(cloud.len(), 300);
    assert_eq!(cloud.fields, plain.fields);
    assert_eq!(cloud.values, plain.values);
    // Every field type of the file came through: ring is 0..32 repeating, labels signed.
    let ring = cloud.column("ring").unwrap();
    assert!(ring.iter().enumerate().all(|(i, &r)| r == (i % 32) as f64));
    let label = cloud.column("label").unwrap();
    assert!(label.iter().any(|&l| l < 0.0) && label.iter().all(|&l| (-5.0..5.0).contains(&l)));
    let t = cloud.column("t").unwrap();
    assert_eq!(t[299], 299.0 * 1e-5);
}

#[test]
fn ground_command_reads_a_binary_compressed_pcd() {
    let dir = tempfile::tempdir().unwrap();
    let mut flags = Vec::new();
    for name in ["cloud_binary.pcd", "cloud_binary_compressed.pcd"] {
        let out = dir.path().join(format!("{name}.npy"));
        Command::cargo_bin("labeler")
            .unwrap()
            .args(["ground", "--sensor-height", "1.5"])
            .arg(fixture(name))
            .arg("--out")
            .arg(&out)
            .assert()
            .success();
        flags.push(std::fs::read(&out).unwrap());
    }
    assert_eq!(flags[0], flags[1]);
    // One uint8 per point after the .npy header.
    assert!(flags[0].len() > 300);
}
