//! Operating-system calls, in one place: `unsafe` for FFI and memory maps lives here (and in
//! the decoder's one `set_len`), each with its SAFETY argument. Every call has a portable
//! fallback where the platform lacks it.

use std::fs::File;
use std::io;

/// A read-only memory map of a whole input file.
///
/// The map is valid while the file is unchanged; a file that another process truncates or
/// rewrites while it is read is outside what this tool supports (the contract of every mmap
/// reader), and a changed recording is detected by its hash on the next run.
pub fn map_readonly(file: &File) -> io::Result<memmap2::Mmap> {
    // SAFETY: read-only map; see the contract above.
    unsafe { memmap2::Mmap::map(file) }
}

/// Plain records in memory or, once [`Records::spill_into`] ran, in an unlinked temporary
/// file mapped read-only. Mapped pages are file-backed: the kernel writes them back and drops
/// them under pressure, so a long drive's sample series (about 15 MB an hour) do not grow
/// the run's anonymous memory.
pub enum Records<T> {
    Heap(Vec<T>),
    Mapped {
        map: memmap2::Mmap,
        _records: std::marker::PhantomData<T>,
    },
}

impl<T: bytemuck::Pod> Records<T> {
    /// Moves the records into a temporary file in `dir` (unnamed where the OS allows, removed
    /// at once elsewhere) and maps it; on an error (full disk) they stay in memory.
    pub fn spill_into(&mut self, dir: &std::path::Path) -> io::Result<()> {
        let Records::Heap(v) = self else {
            return Ok(());
        };
        if v.is_empty() {
            return Ok(()); // an empty file cannot be mapped
        }
        let mut file = tempfile::tempfile_in(dir)?;
        io::Write::write_all(&mut file, bytemuck::cast_slice(v))?;
        // The file is this process's alone (unlinked), so map_readonly's contract holds.
        let map = map_readonly(&file)?;
        *self = Records::Mapped {
            map,
            _records: std::marker::PhantomData,
        };
        Ok(())
    }
}

impl<T> From<Vec<T>> for Records<T> {
    fn from(v: Vec<T>) -> Self {
        Records::Heap(v)
    }
}

impl<T: bytemuck::Pod> std::ops::Deref for Records<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        match self {
            Records::Heap(v) => v,
            // A map starts on a page boundary, so any record type is aligned.
            Records::Mapped { map, .. } => bytemuck::cast_slice(map),
        }
    }
}

impl<T: bytemuck::Pod> Clone for Records<T> {
    fn clone(&self) -> Self {
        Records::Heap(self.to_vec())
    }
}

impl<T: bytemuck::Pod> std::fmt::Debug for Records<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let at = if matches!(self, Records::Heap(_)) {
            "memory"
        } else {
            "file"
        };
        write!(f, "{} records in {at}", self.len())
    }
}

/// Hand the allocator's free pages back to the kernel (glibc `malloc_trim`; a no-op with other
/// C libraries). glibc keeps freed chunks of its arenas resident, and a long run's many
/// megabyte-sized image buffers, interleaved with the few that live on, left the resident
/// size growing with the number of scans although the live heap did not.
pub fn release_free_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks the allocator's own free lists; it takes no pointer.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Start writing back a file's dirty pages without waiting (Linux `sync_file_range`); a no-op
/// elsewhere. A failure only means the writeback starts later: the final sync still makes the
/// file durable.
pub fn start_writeback(file: &File) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        // SAFETY: a valid open descriptor; the call reads no memory of ours.
        unsafe { libc::sync_file_range(file.as_raw_fd(), 0, 0, libc::SYNC_FILE_RANGE_WRITE) };
    }
    #[cfg(not(target_os = "linux"))]
    let _ = file;
}

/// Flush everything written to the filesystem holding `dir` (Linux `syncfs`; elsewhere the
/// whole system's `sync`, or nothing where there is none: callers fsync what they must).
pub fn sync_filesystem(dir: &File) -> io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        // SAFETY: syncfs takes a valid open descriptor and touches no memory of ours.
        if unsafe { libc::syncfs(dir.as_raw_fd()) } != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    #[cfg(all(unix, not(target_os = "linux")))]
    {
        let _ = dir;
        // SAFETY: sync takes no arguments and cannot fail.
        unsafe { libc::sync() };
    }
    #[cfg(not(unix))]
    let _ = dir;
    Ok(())
}

/// User + system CPU time of this process so far, s (0 where the OS does not say).
pub fn process_cpu_s() -> f64 {
    #[cfg(unix)]
    {
        // SAFETY: getrusage only writes the struct it is given.
        let mut u: libc::rusage = unsafe { std::mem::zeroed() };
        if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
            return 0.0;
        }
        let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        s(u.ru_utime) + s(u.ru_stime)
    }
    #[cfg(not(unix))]
    0.0
}

/// Advisory whole-file lock modes for [`lock_file`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockMode {
    Shared,
    Exclusive,
}

/// Take an advisory lock on a whole file (`flock` on Linux and the BSDs, `LockFileEx` on
/// Windows, through std), held until `file` is closed: the kernel releases it when its holder
/// dies, so a killed run never leaves a stale lock. `wait`: block until it is granted;
/// otherwise `Ok(false)` when another open file holds a conflicting lock.
pub fn lock_file(file: &File, mode: LockMode, wait: bool) -> io::Result<bool> {
    use std::fs::TryLockError;
    let tried = match (mode, wait) {
        (LockMode::Shared, true) => return file.lock_shared().map(|()| true),
        (LockMode::Exclusive, true) => return file.lock().map(|()| true),
        (LockMode::Shared, false) => file.try_lock_shared(),
        (LockMode::Exclusive, false) => file.try_lock(),
    };
    match tried {
        Ok(()) => Ok(true),
        Err(TryLockError::WouldBlock) => Ok(false),
        Err(TryLockError::Error(e)) => Err(e),
    }
}

/// Process ids holding an advisory `flock` on the file with this device and inode, from
/// `/proc/locks` (Linux; empty elsewhere or when it cannot be read). Waiters are not holders.
pub fn flock_holders(dev: u64, ino: u64) -> Vec<u32> {
    #[cfg(target_os = "linux")]
    {
        // /proc/locks names a device as hex MAJOR:MINOR (glibc's encoding of st_dev).
        let major = ((dev >> 8) & 0xfff) | ((dev >> 32) & !0xfff);
        let minor = (dev & 0xff) | ((dev >> 12) & !0xff);
        let want = format!("{major:02x}:{minor:02x}:{ino}");
        let text = std::fs::read_to_string("/proc/locks").unwrap_or_default();
        let mut pids: Vec<u32> = text
            .lines()
            .filter_map(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                // "1: FLOCK  ADVISORY  WRITE 2432 fe:00:5308755 0 EOF"; waiters have "->".
                (f.len() >= 6 && f[1] == "FLOCK" && f[5] == want)
                    .then(|| f[4].parse().ok())
                    .flatten()
            })
            .collect();
        pids.sort_unstable();
        pids.dedup();
        pids
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (dev, ino);
        Vec::new()
    }
}

/// A process's command line, arguments joined by spaces (None where the OS does not say).
pub fn process_command(pid: u32) -> Option<String> {
    #[cfg(target_os = "linux")]
    {
        let raw = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
        let args: Vec<String> = raw
            .split(|b| *b == 0)
            .filter(|a| !a.is_empty())
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        (!args.is_empty()).then(|| args.join(" "))
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = pid;
        None
    }
}
