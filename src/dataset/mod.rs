//! Output writers. Every file is written to a temporary name beside its target, synced, then
//! renamed, so an interrupted run never leaves a half-written output under the final name.

pub mod birdseye;
pub mod fanout;
pub mod foxglove;
pub mod kitti;
pub mod labelled;
pub mod las;
pub mod lock;
pub mod manifest;
pub mod npy;
pub mod parquet;
pub mod pcd;
pub mod preview;
pub mod split;
pub mod stats;
pub mod store;

/// `[dataset]` section.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DatasetConfig {
    /// Extra exports of every labelled scan: "kitti" (SemanticKITTI velodyne/labels/probs),
    /// "las" (LAS 1.4 with P(road) and ground as extra bytes), "foxglove" (one MCAP per
    /// recording with Foxglove schemas). Default [] (`--export` adds).
    pub exports: Vec<String>,
    /// PNG preview of every labelled range image (previews/). Default true.
    pub previews: bool,
    /// Map-derived ground-truth grid around every labelled scan (grids/, [grid] size). Default true.
    pub grids: bool,
    /// Bird's-eye PNG of every labelled scan over its ground-truth grid
    /// (previews/NAME_bev.png). Default true.
    pub birdseye: bool,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            exports: Vec::new(),
            previews: true,
            grids: true,
            birdseye: true,
        }
    }
}

impl DatasetConfig {
    pub fn validate(&self) -> Result<(), String> {
        for e in &self.exports {
            if e != "kitti" && e != "las" && e != "foxglove" {
                return Err(format!(
                    "exports: unknown export {e:?}, expected \"kitti\", \"las\" or \"foxglove\""
                ));
            }
        }
        Ok(())
    }
}
pub mod writers_config;

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// How a written file is made durable. `labeler run` writes thousands of files into a staging
/// folder that is synced once ([`sync_tree`]) before it is swapped in; a per-file fsync (a few
/// ms for a 2 MB image) would dominate the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Durability {
    /// fsync each file before it is renamed into place.
    #[default]
    Fsync,
    /// Only start each file's writeback; the caller must [`sync_tree`] the folder it wrote
    /// before relying on its files.
    Deferred,
}

/// Make a just-written file durable: fsync it, or when syncing is deferred only start its
/// writeback, so the disk works while the run computes and the final [`sync_tree`] has little
/// left to wait for.
pub fn sync_file(file: &File, durability: Durability) -> io::Result<()> {
    match durability {
        Durability::Fsync => file.sync_all(),
        Durability::Deferred => {
            crate::platform::start_writeback(file);
            Ok(())
        }
    }
}

/// Start writing back what is written of a file still being written, when syncing is deferred
/// (a no-op otherwise: the file is fsynced when closed). For large files such as
/// `dataset.parquet`, whose pages would otherwise all wait for the final [`sync_tree`].
pub fn start_writeback(file: &File, durability: Durability) {
    if durability == Durability::Deferred {
        crate::platform::start_writeback(file);
    }
}

/// Flush everything written to the filesystem holding `dir` (Linux `syncfs`), then the folder
/// entry itself.
pub fn sync_tree(dir: &Path) -> io::Result<()> {
    let d = File::open(dir)?;
    crate::platform::sync_filesystem(&d)?;
    d.sync_all()
}

/// Flushes the filesystem holding a folder (`syncfs`) every `period` from a background thread,
/// until dropped. A disk with a write-back cache (a VM's host, a drive's own cache) then
/// empties it while the run computes, so the final [`sync_tree`] waits for the last period's
/// writes only, instead of a backlog of up to a second at the end of a 10-minute drive here.
/// Its failures are left to the final [`sync_tree`], which reports them.
pub struct PeriodicFlush {
    stop: Arc<(Mutex<bool>, Condvar)>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl PeriodicFlush {
    pub fn start(dir: &Path, period: Duration) -> PeriodicFlush {
        let stop = Arc::new((Mutex::new(false), Condvar::new()));
        let thread = File::open(dir).ok().and_then(|d| {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("flush".into())
                .spawn(move || loop {
                    let (lock, cv) = &*stop;
                    let Ok(guard) = lock.lock() else { return };
                    let Ok((guard, _)) = cv.wait_timeout_while(guard, period, |s| !*s) else {
                        return;
                    };
                    if *guard {
                        return;
                    }
                    drop(guard);
                    let _ = crate::platform::sync_filesystem(&d);
                })
                .ok()
        });
        PeriodicFlush { stop, thread }
    }
}

impl Drop for PeriodicFlush {
    fn drop(&mut self) {
        let (lock, cv) = &*self.stop;
        if let Ok(mut s) = lock.lock() {
            *s = true;
        }
        cv.notify_all();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Write `path` atomically: `f` fills a buffered writer on a temporary file in the same folder,
/// which is fsynced and renamed over `path` only when `f` succeeded.
pub fn write_atomic<F>(path: &Path, f: F) -> io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> io::Result<()>,
{
    write_atomic_with(path, Durability::Fsync, f)
}

/// [`write_atomic`] with the given durability.
pub fn write_atomic_with<F>(path: &Path, durability: Durability, f: F) -> io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> io::Result<()>,
{
    let tmp = temp_path(path);
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let result = (|| {
        let file = File::create(&tmp)?;
        let mut w = BufWriter::with_capacity(1 << 20, file);
        f(&mut w)?;
        w.flush()?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        sync_file(&file, durability)?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// `dir/.name.tmp-PID`: hidden, in the same folder (rename stays on one filesystem).
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_string());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_previous_file_intact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.bin");
        write_atomic(&path, |w| w.write_all(b"old")).unwrap();
        let err = write_atomic(&path, |w| {
            w.write_all(b"new, half")?;
            Err(io::Error::other("interrupted"))
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "temporary file was not removed");
    }
}
