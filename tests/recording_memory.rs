//! Streaming keeps memory flat: the live heap while reading message 4000 of a generated bag is
//! no larger than while reading message 100. Measured with a counting global allocator, so this
//! binary holds only this test (no other thread allocates meanwhile).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use labeler::recording::{self, SCAN_TYPE};

#[path = "common/recording.rs"]
mod common;

struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

const MESSAGES: u64 = 4_000;

/// Peak live heap over messages [100, 1000) and over [1000, MESSAGES) of one stream.
fn peaks(rec: &recording::Recording) -> (usize, usize, u64) {
    let mut early = 0;
    let mut packets = 0u64;
    PEAK.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
    for p in rec.lidar_packets(None).unwrap() {
        let p = p.unwrap();
        packets += 1;
        if p.msg_index == 100 && early == 0 {
            PEAK.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
        }
        if p.msg_index == 1_000 && early == 0 {
            early = PEAK.load(Ordering::Relaxed);
            PEAK.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
        }
    }
    (early, PEAK.load(Ordering::Relaxed), packets)
}

/// The inputs pass over the same bag, every message kept: it hands them on a batch of chunks
/// at a time, so the peak after message 1000 is that of one batch again, not the file's 9.7 MB.
fn inputs_pass_is_flat(path: &std::path::Path) {
    let rec = recording::open(path).unwrap();
    let (mut early, mut n) = (0, 0u64);
    PEAK.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
    let indexed = rec.for_each_kept(&|_, _| true, &mut |m| {
        let m = m.unwrap();
        n += 1;
        if m.msg_index == 1_000 {
            early = PEAK.load(Ordering::Relaxed);
            PEAK.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
        }
    });
    let late = PEAK.load(Ordering::Relaxed);
    eprintln!("inputs pass: live heap peak {early} B (to message 1000), {late} B (after)");
    assert!(indexed);
    assert_eq!(n, MESSAGES);
    assert!(early > 0);
    assert!(
        late <= early + early / 4 && late < 6 * 1024 * 1024,
        "inputs pass: live heap peak {early} B to message 1000, {late} B after"
    );
}

#[test]
fn live_heap_does_not_grow_with_recording_length() {
    let dir = tempfile::tempdir().unwrap();
    // 4000 scans of 2 packets: about 9.7 MB of CDR per file.
    let msgs: Vec<(u64, Vec<u8>)> = (0..MESSAGES)
        .map(|i| {
            (
                i * 1_000,
                common::cdr_le(&common::scan(2, i as u32, "velodyne")),
            )
        })
        .collect();
    let topics = [("/velodyne_packets", SCAN_TYPE, msgs)];
    let mcap = dir.path().join("long.mcap");
    let db3 = dir.path().join("long.db3");
    common::write_mcap(&mcap, &topics);
    common::write_db3(&db3, &topics);
    drop(topics);
    inputs_pass_is_flat(&mcap);
    for path in [mcap, db3] {
        let rec = recording::open(&path).unwrap();
        let (early, late, packets) = peaks(&rec);
        eprintln!(
            "{}: live heap peak {early} B (messages 100..1000), {late} B (1000..{MESSAGES})",
            path.display()
        );
        assert_eq!(packets, 2 * MESSAGES);
        // Late peak may differ by allocator noise, not by anything proportional to the
        // 3000 messages read in between (≈ 7 MB).
        assert!(
            late <= early + 64 * 1024,
            "{}: live heap peak {early} B over messages 100..1000, {late} B over 1000..{MESSAGES}",
            path.display()
        );
        assert!(late < 4 * 1024 * 1024, "{}: peak {late} B", path.display());
    }
}
