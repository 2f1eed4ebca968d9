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
