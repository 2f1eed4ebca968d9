//! Incremental, atomic dataset folders.
//!
//! A run builds `OUT/.NAME.staging-TAG/` and swaps it for `OUT/NAME/` only when everything is
//! written, so an interrupted run leaves the previous dataset intact. Each recording's results
//! are recorded in `state/<recording>.json` with a key (hash of the recording's bytes, its
//! map's bytes, the settings that affect labels, and the tool version): a recording whose key
//! is unchanged is not relabelled (its files are hard-linked from the previous dataset, or
//! kept from the interrupted staging folder, which is how a run resumes).
//!
//! The caller holds the dataset's exclusive lock ([`super::lock`]), so the staging folders
//! beside the dataset belong to no live run. TAG is the hash of the maps and settings, so a
//! rerun of the same command resumes its own folder; folders of other settings are abandoned
//! and removed, and inside the resumed folder every file that no finished recording's state
//! lists (a recording cut off mid-way, an old manifest) is removed before anything is written.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::stats::ChannelSums;
use crate::label::select::SkipCounts;

/// One labelled scan as the dataset indexes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanMeta {
    pub name: String,
    pub recording: String,
    pub scan_index: u64,
    pub stamp_ns: i64,
    pub east_m: f64,
    pub north_m: f64,
    pub up_m: f64,
    pub yaw_rad: f64,
    /// Lidar roll and pitch in the map at scan start, rad (0 in states written before them).
    #[serde(default)]
    pub roll_rad: f64,
    #[serde(default)]
    pub pitch_rad: f64,
    pub crs: String,
    pub sigma_n_m: f64,
    pub sigma_e_m: f64,
    pub sigma_b_m: f64,
    pub speed_mps: f64,
    pub points: u64,
    pub ground_points: u64,
    pub road_points: u64,
    pub ignored_points: u64,
    /// Sums of the image channels over valid pixels (train statistics).
    pub sums: ChannelSums,
    /// Files of this scan, relative to the dataset folder.
    pub files: Vec<String>,
}

/// What one recording contributed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingState {
    pub recording: String,
    pub key: String,
    pub map: String,
    pub crs: String,
    pub extrinsics_source: String,
    pub distance_m: f64,
    pub duration_s: f64,
    pub candidates: u64,
    pub skips: SkipCounts,
    /// Messages or packets the readers skipped (corrupt, unreadable), with reasons.
    pub lost: u64,
    pub lost_reasons: Vec<String>,
    pub scans: Vec<ScanMeta>,
    /// Only this time window of the recording was labelled (a sharded run's unit): `skips`
    /// and `candidates` count the window's rotations, while `lost`, `distance_m` and
    /// `duration_s` cover the recording from its start to the window's end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<crate::pipeline::window::Window>,
}

impl RecordingState {
    /// The work unit's id, which names its state file.
    pub fn unit_id(&self) -> String {
        crate::pipeline::window::unit_id(&self.recording, self.window.as_ref())
    }
}

/// The two folders of a dataset.
#[derive(Debug, Clone)]
pub struct Store {
    pub final_dir: PathBuf,
    pub staging_dir: PathBuf,
    old_dir: PathBuf,
}

/// `OUT/.NAME.staging-*` (and the untagged `.NAME.staging` of earlier versions).
fn staging_dirs(out_dir: &Path, name: &str) -> io::Result<Vec<PathBuf>> {
    let plain = format!(".{name}.staging");
    let tagged = format!("{plain}-");
    let mut v = Vec::new();
    for e in fs::read_dir(out_dir)? {
        let e = e?;
        let n = e.file_name().to_string_lossy().into_owned();
        if (n == plain || n.starts_with(&tagged)) && e.file_type()?.is_dir() {
            v.push(e.path());
        }
    }
    v.sort();
    Ok(v)
}

/// Delete every file under `root/rel` except `state/*` and those in `listed` (relative paths).
fn remove_unlisted(
    root: &Path,
    rel: &Path,
    listed: &std::collections::HashSet<PathBuf>,
) -> io::Result<()> {
    for e in fs::read_dir(root.join(rel))? {
        let e = e?;
        let r = rel.join(e.file_name());
        if e.file_type()?.is_dir() {
            if r != Path::new("state") {
                remove_unlisted(root, &r, listed)?;
            }
        } else if !listed.contains(&r) {
            fs::remove_file(e.path())?;
        }
    }
    Ok(())
}

fn state_path(dir: &Path, recording: &str) -> PathBuf {
    dir.join("state").join(format!("{recording}.json"))
}

fn read_state(path: &Path) -> Option<RecordingState> {
    let bytes = fs::read(path).ok()?;
    serde_json::from_slice(&bytes).ok()
}

impl Store {
    /// The dataset `name` under `out_dir`, staged in `.NAME.staging-TAG` (`tag`: stable
    /// across reruns of the same settings); completes a swap that an earlier run was
    /// interrupted in and removes abandoned staging folders. The caller holds the dataset's
    /// exclusive lock.
    pub fn open(out_dir: &Path, name: &str, tag: &str) -> io::Result<Store> {
        let s = Store {
            final_dir: out_dir.join(name),
            staging_dir: out_dir.join(format!(".{name}.staging-{tag}")),
            old_dir: out_dir.join(format!(".{name}.old")),
        };
        let stagings = staging_dirs(out_dir, name)?;
        if !s.final_dir.exists() && s.old_dir.exists() {
            // Interrupted between the two renames of `commit`: the staging folder with a
            // manifest is complete (every other one was removed before it was finalized).
            match stagings.iter().find(|d| d.join("manifest.json").exists()) {
                Some(done) => fs::rename(done, &s.final_dir)?,
                None => fs::rename(&s.old_dir, &s.final_dir)?,
            }
        }
        if s.old_dir.exists() && s.final_dir.exists() {
            fs::remove_dir_all(&s.old_dir)?;
        }
        for d in stagings {
            if d != s.staging_dir && d.exists() {
                log::info!("removing the abandoned staging folder {}", d.display());
                fs::remove_dir_all(&d)?;
            }
        }
        Ok(s)
    }

    /// State of `recording` in the current dataset.
    pub fn current(&self, recording: &str) -> Option<RecordingState> {
        read_state(&state_path(&self.final_dir, recording))
    }

    /// State of `recording` in an interrupted staging folder.
    pub fn staged(&self, recording: &str) -> Option<RecordingState> {
        read_state(&state_path(&self.staging_dir, recording))
    }

    /// Recordings with a state in the current dataset.
    pub fn current_recordings(&self) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(self.final_dir.join("state"))
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                e.file_name()
                    .to_str()
                    .and_then(|n| n.strip_suffix(".json"))
                    .map(str::to_string)
            })
            .collect();
        v.sort();
        v
    }

    /// Create the staging folder, keeping of what an interrupted run left there only the
    /// finished recordings of `keep` and their files.
    pub fn begin(&self, keep: &[String]) -> io::Result<()> {
        fs::create_dir_all(self.staging_dir.join("state"))?;
        self.tidy(keep)
    }

    /// Remove from the staging folder everything but the finished recordings of `keep` and
    /// their files (after a failed run: the space of a cut-off recording comes back).
    pub fn tidy(&self, keep: &[String]) -> io::Result<()> {
        self.prune(keep);
        let mut listed = std::collections::HashSet::new();
        for e in fs::read_dir(self.staging_dir.join("state"))? {
            let e = e?;
            match read_state(&e.path()) {
                Some(st) => {
                    listed.extend(st.scans.iter().flat_map(|s| &s.files).map(PathBuf::from));
                }
                // A torn or foreign state file resumes nothing.
                None => fs::remove_file(e.path())?,
            }
        }
        remove_unlisted(&self.staging_dir, Path::new(""), &listed)
    }

    /// Bring a recording's finished files from the current dataset into staging.
    pub fn adopt(&self, state: &RecordingState) -> io::Result<()> {
        self.link_files(&self.final_dir, state)?;
        self.save(state)
    }

    /// Hard-link (or copy, across filesystems) the files of `state` from the dataset folder
    /// `src` into staging; returns how many.
    pub fn link_files(&self, src: &Path, state: &RecordingState) -> io::Result<usize> {
        let mut n = 0;
        for scan in &state.scans {
            for f in &scan.files {
                let from = src.join(f);
                let dst = self.staging_dir.join(f);
                if let Some(parent) = dst.parent() {
                    fs::create_dir_all(parent)?;
                }
                let _ = fs::remove_file(&dst);
                if fs::hard_link(&from, &dst).is_err() {
                    fs::copy(&from, &dst).map_err(|e| {
                        io::Error::new(e.kind(), format!("{}: {e}", from.display()))
                    })?;
                }
                n += 1;
            }
        }
        Ok(n)
    }

    /// Delete the staged files of a recording whose staged state is stale (before relabelling).
    pub fn discard_staged(&self, state: &RecordingState) {
        for scan in &state.scans {
            for f in &scan.files {
                let _ = fs::remove_file(self.staging_dir.join(f));
            }
        }
        let _ = fs::remove_file(state_path(&self.staging_dir, &state.unit_id()));
    }

    /// Record a recording as finished in staging (after all its files are written).
    pub fn save(&self, state: &RecordingState) -> io::Result<()> {
        let path = state_path(&self.staging_dir, &state.unit_id());
        let json = serde_json::to_vec_pretty(state).map_err(io::Error::other)?;
        // The staging folder is synced as a whole at commit.
        super::write_atomic_with(&path, super::Durability::Deferred, |w| w.write_all(&json))
    }

    /// Remove staged state files of recordings not in `keep` (inputs that disappeared).
    fn prune(&self, keep: &[String]) {
        let dir = self.staging_dir.join("state");
        for e in fs::read_dir(&dir).into_iter().flatten().flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if let Some(rec) = name.strip_suffix(".json") {
                if !keep.iter().any(|k| k == rec) {
                    if let Some(st) = read_state(&e.path()) {
                        self.discard_staged(&st);
                    }
                    let _ = fs::remove_file(e.path());
                }
            }
        }
    }

    /// Swap staging in for the current dataset (two renames; `open` completes an
    /// interrupted swap).
    pub fn commit(&self) -> io::Result<()> {
        // Files written with deferred syncing become durable here, before the swap.
        super::sync_tree(&self.staging_dir)?;
        if self.old_dir.exists() {
            fs::remove_dir_all(&self.old_dir)?;
        }
        if self.final_dir.exists() {
            fs::rename(&self.final_dir, &self.old_dir)?;
        }
        fs::rename(&self.staging_dir, &self.final_dir)?;
        if let Some(parent) = self
            .final_dir
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
        {
            // The renames themselves are entries of the parent folder.
            fs::File::open(parent)?.sync_all()?;
        }
        if self.old_dir.exists() {
            fs::remove_dir_all(&self.old_dir)?;
        }
        Ok(())
    }
}

use std::io::Write as _;

/// Bytes of a file hashed as one block by [`hash_path`].
const HASH_BLOCK_BYTES: usize = 16 << 20;

/// xxh3-128 of a file (memory-mapped; its length and the xxh3-128 of each 16 MiB block), or
/// of every file under a folder (sorted relative paths, then as for a file), as 32 hex digits.
pub fn hash_path(path: &Path) -> io::Result<String> {
    use xxhash_rust::xxh3::Xxh3;
    let mut h = Xxh3::new();
    let mut files = Vec::new();
    if path.is_dir() {
        collect_files(path, path, &mut files)?;
        files.sort();
    } else {
        files.push(PathBuf::new());
    }
    for rel in files {
        let p = if rel.as_os_str().is_empty() {
            path.to_path_buf()
        } else {
            path.join(&rel)
        };
        h.update(rel.to_string_lossy().as_bytes());
        let f = fs::File::open(&p)?;
        let len = f.metadata()?.len();
        h.update(&len.to_le_bytes());
        if len > 0 {
            let map = crate::platform::map_readonly(&f)?;
            // Blocks hashed in parallel, then their digests in order: a recording is hashed
            // on every core instead of one (the run waits for it before anything else).
            use rayon::prelude::*;
            let digests: Vec<u128> = map
                .par_chunks(HASH_BLOCK_BYTES)
                .map(xxhash_rust::xxh3::xxh3_128)
                .collect();
            for d in digests {
                h.update(&d.to_le_bytes());
            }
        }
    }
    Ok(format!("{:032x}", h.digest128()))
}

fn collect_files(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) -> io::Result<()> {
    for e in fs::read_dir(dir)? {
        let e = e?;
        let p = e.path();
        if p.is_dir() {
            collect_files(root, &p, out)?;
        } else if let Ok(rel) = p.strip_prefix(root) {
            out.push(rel.to_path_buf());
        }
    }
    Ok(())
}

/// xxh3-128 of a string, 32 hex digits.
pub fn hash_str(s: &str) -> String {
    format!("{:032x}", xxhash_rust::xxh3::xxh3_128(s.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(rec: &str, files: &[&str]) -> RecordingState {
        RecordingState {
            window: None,
            recording: rec.into(),
            key: "k".into(),
            map: "m".into(),
            crs: "c".into(),
            extrinsics_source: "e".into(),
            distance_m: 0.0,
            duration_s: 0.0,
            candidates: 0,
            skips: Default::default(),
            lost: 0,
            lost_reasons: vec![],
            scans: vec![ScanMeta {
                name: "s".into(),
                recording: rec.into(),
                scan_index: 0,
                stamp_ns: 0,
                east_m: 0.0,
                north_m: 0.0,
                up_m: 0.0,
                yaw_rad: 0.0,
                roll_rad: 0.0,
                pitch_rad: 0.0,
                crs: "c".into(),
                sigma_n_m: 0.0,
                sigma_e_m: 0.0,
                sigma_b_m: 0.0,
                speed_mps: 0.0,
                points: 0,
                ground_points: 0,
                road_points: 0,
                ignored_points: 0,
                sums: Default::default(),
                files: files.iter().map(|s| s.to_string()).collect(),
            }],
        }
    }

    #[test]
    fn adopt_commit_and_interrupted_swap() {
        let tmp = tempfile::tempdir().unwrap();
        let store = Store::open(tmp.path(), "ds", "t").unwrap();
        store.begin(&["r1".into()]).unwrap();
        fs::create_dir_all(store.staging_dir.join("scans")).unwrap();
        fs::write(store.staging_dir.join("scans/a.npy"), b"A").unwrap();
        store.save(&state("r1", &["scans/a.npy"])).unwrap();
        fs::write(store.staging_dir.join("manifest.json"), b"{}").unwrap();
        store.commit().unwrap();
        assert!(!store.staging_dir.exists());
        assert_eq!(store.current("r1").unwrap().recording, "r1");
        assert_eq!(store.current_recordings(), vec!["r1".to_string()]);

        // Second run: adopt r1 unchanged, then "crash" between the two renames of commit.
        store.begin(&["r1".into()]).unwrap();
        store.adopt(&store.current("r1").unwrap()).unwrap();
        assert_eq!(
            fs::read(store.staging_dir.join("scans/a.npy")).unwrap(),
            b"A"
        );
        fs::write(store.staging_dir.join("manifest.json"), b"{\"v\":2}").unwrap();
        fs::rename(&store.final_dir, &store.old_dir).unwrap();
        let reopened = Store::open(tmp.path(), "ds", "t").unwrap();
        assert_eq!(
            fs::read(reopened.final_dir.join("manifest.json")).unwrap(),
            b"{\"v\":2}"
        );
        assert!(!reopened.old_dir.exists() && !reopened.staging_dir.exists());

        // An interrupted staging without manifest leaves the dataset as it was.
        reopened.begin(&["r1".into()]).unwrap();
        fs::write(reopened.staging_dir.join("junk"), b"x").unwrap();
        let again = Store::open(tmp.path(), "ds", "t").unwrap();
        assert!(again.final_dir.join("manifest.json").exists());
        assert!(again.staging_dir.join("junk").exists(), "kept for resuming");
    }

    #[test]
    fn resuming_keeps_finished_recordings_only_and_drops_other_settings() {
        let tmp = tempfile::tempdir().unwrap();
        let store = Store::open(tmp.path(), "ds", "a").unwrap();
        store.begin(&["r1".into(), "r2".into()]).unwrap();
        let write = |rel: &str| {
            let p = store.staging_dir.join(rel);
            fs::create_dir_all(p.parent().unwrap()).unwrap();
            fs::write(p, rel).unwrap();
        };
        // r1 finished; r2 was cut off after one scan (no state); a manifest and a temp file.
        write("scans/r1_0.npy");
        store.save(&state("r1", &["scans/r1_0.npy"])).unwrap();
        write("scans/r2_0.npy");
        write("manifest.json");
        write("scans/.r2_1.npy.tmp-1");
        fs::write(state_path(&store.staging_dir, "torn"), b"{").unwrap();

        let resumed = Store::open(tmp.path(), "ds", "a").unwrap();
        resumed.begin(&["r1".into(), "r2".into()]).unwrap();
        assert_eq!(resumed.staged("r1").unwrap().recording, "r1");
        let mut left = Vec::new();
        collect_files(&resumed.staging_dir, &resumed.staging_dir, &mut left).unwrap();
        left.sort();
        assert_eq!(
            left,
            [
                PathBuf::from("scans/r1_0.npy"),
                PathBuf::from("state/r1.json")
            ]
        );

        // Other settings: the abandoned folder goes, nothing of it is reused.
        let other = Store::open(tmp.path(), "ds", "b").unwrap();
        assert!(!resumed.staging_dir.exists());
        other.begin(&["r1".into()]).unwrap();
        assert!(other.staged("r1").is_none());
    }

    #[test]
    fn hashes_change_with_content() {
        let tmp = tempfile::tempdir().unwrap();
        let f = tmp.path().join("a.bin");
        fs::write(&f, b"hello").unwrap();
        let h1 = hash_path(&f).unwrap();
        fs::write(&f, b"hellp").unwrap();
        assert_ne!(h1, hash_path(&f).unwrap());
        let d = tmp.path().join("bag");
        fs::create_dir_all(&d).unwrap();
        fs::write(d.join("x.db3"), b"1").unwrap();
        let h2 = hash_path(&d).unwrap();
        fs::write(d.join("metadata.yaml"), b"2").unwrap();
        assert_ne!(h2, hash_path(&d).unwrap());
        assert_eq!(hash_str("a"), hash_str("a"));
    }

    #[test]
    fn hashes_see_every_block_and_their_order() {
        let tmp = tempfile::tempdir().unwrap();
        let f = tmp.path().join("a.bin");
        let n = HASH_BLOCK_BYTES;
        let mut bytes: Vec<u8> = (0..2 * n + 3).map(|i| (i % 251) as u8).collect();
        fs::write(&f, &bytes).unwrap();
        let h = hash_path(&f).unwrap();
        assert_eq!(h, hash_path(&f).unwrap());
        // A byte of the last, short block; then the first two blocks swapped.
        bytes[2 * n + 1] ^= 1;
        fs::write(&f, &bytes).unwrap();
        let h_last = hash_path(&f).unwrap();
        bytes[2 * n + 1] ^= 1;
        let (a, b) = bytes.split_at_mut(n);
        a.swap_with_slice(&mut b[..n]);
        fs::write(&f, &bytes).unwrap();
        let h_swapped = hash_path(&f).unwrap();
        assert!(h != h_last && h != h_swapped && h_last != h_swapped);
    }
}
