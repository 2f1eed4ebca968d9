//! One writer per dataset. `run` and `split` hold an exclusive advisory lock on
//! `OUT/.NAME.lock` (beside the dataset folder, so it survives the folder's swap) while they
//! rewrite `OUT/NAME/`; `eval` and `classify` hold a shared one while they read it. The
//! kernel drops the lock when its holder exits or is killed, so there is no stale lock to
//! clean up. A writer records its pid and command line in the lock file, for the message the
//! next one gets.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use crate::platform::{self, LockMode};

/// What the lock is taken for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Reading a committed dataset (shared with other readers).
    Read,
    /// Rewriting the dataset (alone).
    Write,
}

/// Why the lock was not taken.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LockError {
    #[error(
        "{} is in use by {holder} (lock {}): wait for it to finish, or pass --wait",
        dataset.display(),
        lock.display()
    )]
    Busy {
        dataset: PathBuf,
        lock: PathBuf,
        /// "pid 1234 (labeler run --out out)", or what is known of the holder.
        holder: String,
    },
    #[error("cannot lock {}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// A held dataset lock; released when dropped (the file is closed).
#[derive(Debug)]
pub struct DatasetLock {
    _file: File,
    pub path: PathBuf,
    pub access: Access,
}

/// `OUT/.NAME.lock` for the dataset folder `OUT/NAME`.
pub fn lock_path(dataset_dir: &Path) -> PathBuf {
    let name = dataset_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".to_string());
    let parent = dataset_dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    parent.join(format!(".{name}.lock"))
}

impl DatasetLock {
    /// Lock the dataset folder `dataset_dir` (which need not exist yet; its parent must).
    /// Without `wait`, a conflicting holder is an immediate [`LockError::Busy`] naming it;
    /// with `wait`, `on_wait` is told who holds it and the call blocks until it is released.
    pub fn acquire(
        dataset_dir: &Path,
        access: Access,
        wait: bool,
        on_wait: &dyn Fn(&str),
    ) -> Result<DatasetLock, LockError> {
        let path = lock_path(dataset_dir);
        let io_err = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        // Never truncated on open: the holder's note stays readable to those who wait.
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io_err)?;
        let mode = match access {
            Access::Read => LockMode::Shared,
            Access::Write => LockMode::Exclusive,
        };
        if !platform::lock_file(&file, mode, false).map_err(io_err)? {
            let holder = describe_holder(&file, &path);
            if !wait {
                return Err(LockError::Busy {
                    dataset: dataset_dir.to_path_buf(),
                    lock: path.clone(),
                    holder,
                });
            }
            on_wait(&holder);
            platform::lock_file(&file, mode, true).map_err(io_err)?;
        }
        if access == Access::Write {
            note_holder(&file).map_err(io_err)?;
        }
        Ok(DatasetLock {
            _file: file,
            path,
            access,
        })
    }
}

/// Write "pid N: command line" into the held lock file.
fn note_holder(file: &File) -> io::Result<()> {
    let pid = std::process::id();
    let cmd = platform::process_command(pid)
        .unwrap_or_else(|| std::env::args().collect::<Vec<_>>().join(" "));
    file.set_len(0)?;
    let mut w = file;
    w.write_all(format!("pid {pid}: {cmd}\n").as_bytes())?;
    w.flush()
}

/// Who holds the lock: the pids the kernel lists for it and their command lines, else the
/// last writer's note in the file.
fn describe_holder(file: &File, path: &Path) -> String {
    #[cfg(unix)]
    let pids = {
        use std::os::unix::fs::MetadataExt;
        file.metadata()
            .map(|m| platform::flock_holders(m.dev(), m.ino()))
            .unwrap_or_default()
    };
    #[cfg(not(unix))]
    let pids: Vec<u32> = {
        let _ = file;
        Vec::new()
    };
    let described: Vec<String> = pids
        .iter()
        .map(|&pid| match platform::process_command(pid) {
            Some(cmd) => format!("pid {pid} ({})", shorten(&cmd)),
            None => format!("pid {pid}"),
        })
        .collect();
    if !described.is_empty() {
        return described.join(", ");
    }
    match std::fs::read_to_string(path) {
        Ok(note) if note.starts_with("pid ") => {
            let note = note.trim();
            match note.split_once(": ") {
                Some((pid, cmd)) => format!("{pid} ({})", shorten(cmd)),
                None => note.to_string(),
            }
        }
        _ => "another process".to_string(),
    }
}

/// A command line cut to a readable length.
fn shorten(cmd: &str) -> String {
    const MAX_CHARS: usize = 160;
    if cmd.chars().count() <= MAX_CHARS {
        cmd.to_string()
    } else {
        format!("{}…", cmd.chars().take(MAX_CHARS).collect::<String>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lock_file_sits_beside_the_dataset() {
        assert_eq!(
            lock_path(Path::new("out/dataset")),
            Path::new("out/.dataset.lock")
        );
        assert_eq!(
            lock_path(Path::new("out/dataset/")),
            Path::new("out/.dataset.lock")
        );
        assert_eq!(lock_path(Path::new("ds")), Path::new("./.ds.lock"));
    }

    #[test]
    fn writers_exclude_everyone_and_readers_share() {
        let tmp = tempfile::tempdir().unwrap();
        let ds = tmp.path().join("ds");
        let quiet = |_: &str| {};
        let w = DatasetLock::acquire(&ds, Access::Write, false, &quiet).unwrap();
        // A second open file description conflicts even in the same process (flock semantics).
        for access in [Access::Write, Access::Read] {
            let err = DatasetLock::acquire(&ds, access, false, &quiet).unwrap_err();
            let msg = err.to_string();
            let me = format!("pid {}", std::process::id());
            assert!(msg.contains(&me), "{msg}");
            assert!(msg.contains("--wait"), "{msg}");
        }
        drop(w);
        let r1 = DatasetLock::acquire(&ds, Access::Read, false, &quiet).unwrap();
        let r2 = DatasetLock::acquire(&ds, Access::Read, false, &quiet).unwrap();
        assert!(DatasetLock::acquire(&ds, Access::Write, false, &quiet).is_err());
        drop((r1, r2));
        DatasetLock::acquire(&ds, Access::Write, false, &quiet).unwrap();
    }

    #[test]
    fn a_waiting_writer_gets_the_lock_when_it_is_released() {
        let tmp = tempfile::tempdir().unwrap();
        let ds = tmp.path().join("ds");
        let held = DatasetLock::acquire(&ds, Access::Write, false, &|_| {}).unwrap();
        let (tx, rx) = std::sync::mpsc::channel::<String>();
        let ds2 = ds.clone();
        let waiter = std::thread::spawn(move || {
            let tx = std::sync::Mutex::new(tx);
            DatasetLock::acquire(&ds2, Access::Write, true, &|h| {
                let _ = tx.lock().unwrap().send(h.to_string());
            })
            .map(|l| l.access)
        });
        // The waiter has found the lock taken (and named us) before we let go.
        let holder = rx.recv().unwrap();
        assert!(holder.contains(&std::process::id().to_string()), "{holder}");
        drop(held);
        assert_eq!(waiter.join().unwrap().unwrap(), Access::Write);
    }
}
