//! The damaged-input corpus: a simulated bag truncated along its length and with bytes flipped
//! in chunk data, chunk headers, CRCs and the summary section; a db3 with a corrupt page and
//! one without its `messages` table; pcaps with a truncated record and a bad link type; a bag
//! folder whose metadata.yaml names a missing file. Each input is either labelled with every
//! skip counted (exit 3) or refused with an error naming the file (exit 1): never a panic,
//! never a partial file under a final name.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use labeler::recording;

use crate::common::recording::*;
use crate::common::{consistent_scans, json_of, labeler_in, simulate};

/// A 1.2 s simulated drive in `dir` (recordings/, maps/); the bag's path.
fn drive(dir: &Path) -> PathBuf {
    simulate(dir, "8", "1.2s", &["--no-truth"]);
    dir.join("recordings/roundabout_s8.mcap")
}

/// Every message and every Velodyne packet of `path` read through the library, without a
/// panic; the number of items that were errors (0 when the file is refused on open).
fn read_all(path: &Path) -> u64 {
    let what = path.display().to_string();
    catch_unwind(AssertUnwindSafe(|| {
        let Ok(rec) = recording::open(path) else {
            return 0;
        };
        let mut errors = 0;
        if let Ok(it) = rec.messages(None) {
            errors += it.filter(Result::is_err).count() as u64;
        }
        if let Ok(it) = rec.lidar_packets(None) {
            errors += it.filter(Result::is_err).count() as u64;
        }
        errors
    }))
    .unwrap_or_else(|_| panic!("{what}: reading it panicked"))
}

/// `labeler run` of the one recording `rec` (a file or bag folder) into a fresh `out`: exit
/// 3 with the skips counted and a consistent dataset, or exit 1 naming the input and leaving
/// no dataset; never a temporary file left under `out`. The exit code.
fn run_one(dir: &Path, rec: &Path, case: &str) -> i32 {
    let recs = dir.join(format!("case_{case}"));
    std::fs::create_dir_all(&recs).unwrap();
    let name = rec.file_name().unwrap();
    if rec.is_dir() {
        std::fs::rename(rec, recs.join(name)).unwrap();
    } else {
        std::fs::copy(rec, recs.join(name)).unwrap();
        // The DBC beside the bag decodes its CAN frames.
        let dbc = dir.join("recordings/roundabout_s8.dbc");
        if dbc.exists() {
            let stem = Path::new(name).file_stem().unwrap().to_string_lossy();
            std::fs::copy(&dbc, recs.join(format!("{stem}.dbc"))).unwrap();
        }
    }
    let out = dir.join(format!("out_{case}"));
    let o = labeler_in(dir)
        .args([
            "--json",
            "run",
            "--every",
            "3m",
            "--threads",
            "1",
            "--maps",
            "maps",
        ])
        .arg("--recordings")
        .arg(&recs)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{case}: {err}");
    let code = o.status.code().unwrap_or(-1);
    match code {
        3 => {
            let s = json_of(&o.stdout);
            let counted =
                s["lost"].as_u64().unwrap_or(0) + s["failed"].as_array().unwrap().len() as u64;
            assert!(counted > 0, "{case}: exit 3 without a counted skip: {s}");
            if s["scans"].as_u64() > Some(0) {
                consistent_scans(&out.join("dataset"));
            }
        }
        1 => {
            assert!(
                err.contains(&name.to_string_lossy().to_string()),
                "{case}: the error does not name the input: {err}"
            );
            assert!(!out.join("dataset").exists(), "{case}");
        }
        c => panic!("{case}: exit {c}, expected 3 or 1: {err}"),
    }
    let mut stack = vec![out];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            assert!(
                !n.contains(".tmp-"),
                "{case}: {} left behind",
                e.path().display()
            );
            if e.path().is_dir() {
                stack.push(e.path());
            }
        }
    }
    code
}

/// Byte ranges of an MCAP file's parts: (chunk start, chunk length) per chunk, and where the
/// summary section starts.
fn mcap_layout(bytes: &[u8]) -> (Vec<(usize, usize)>, usize) {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let chunks = summary
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset as usize, c.chunk_length as usize))
        .collect();
    let footer = mcap::read::footer(bytes).unwrap();
    (chunks, footer.summary_start as usize)
}

#[test]
fn truncated_bags_are_read_to_the_cut_without_panicking() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let bag = drive(dir);
    let bytes = std::fs::read(&bag).unwrap();
    let cut = dir.join("cut.mcap");
    for k in 0..64 {
        let len = bytes.len() * k / 64;
        std::fs::write(&cut, &bytes[..len]).unwrap();
        let errors = read_all(&cut);
        // Past the magic, every cut loses the footer: the readers must say so.
        if len > 16 {
            assert!(errors > 0 || recording::open(&cut).is_err(), "cut at {len}");
        }
    }
    // Through the whole run: a few cuts, from inside the first chunk to the summary.
    let (chunks, summary_start) = mcap_layout(&bytes);
    let mid = chunks[chunks.len() / 2];
    for (case, len) in [
        ("cut_in_first_chunk", chunks[0].0 + chunks[0].1 / 2),
        ("cut_mid_bag", mid.0 + mid.1 / 3),
        ("cut_in_summary", summary_start + 40),
    ] {
        let p = dir.join(format!("{case}.mcap"));
        std::fs::write(&p, &bytes[..len]).unwrap();
        run_one(dir, &p, case);
    }
}

#[test]
fn flipped_bytes_in_chunks_crcs_and_summary_are_refused_or_counted() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let bag = drive(dir);
    let bytes = std::fs::read(&bag).unwrap();
    let (chunks, summary_start) = mcap_layout(&bytes);
    let (c0, len0) = chunks[chunks.len() / 2];
    // Chunk record: opcode, length (8), start and end time (16), uncompressed size (8),
    // uncompressed CRC (4), compression string, records length (8), records.
    let size_at = c0 + 9 + 16;
    let crc_at = size_at + 8;
    let cases: Vec<(&str, Vec<usize>)> = vec![
        ("chunk_data", vec![c0 + len0 / 2, c0 + len0 / 2 + 1]),
        ("chunk_size_low", vec![size_at]),
        ("chunk_size_high", vec![size_at + 7]),
        ("chunk_crc", vec![crc_at]),
        ("chunk_length", vec![c0 + 1 + 2]),
        (
            "summary",
            (summary_start..bytes.len() - 40).step_by(97).collect(),
        ),
    ];
    for (case, at) in cases {
        let mut b = bytes.clone();
        for i in at {
            b[i] ^= 0x5a;
        }
        let p = dir.join(format!("{case}.mcap"));
        std::fs::write(&p, &b).unwrap();
        read_all(&p);
        run_one(dir, &p, case);
    }
}

/// The simulated bag's messages as db3 topics.
fn bag_topics(bag: &Path) -> Vec<TopicData> {
    let rec = recording::open(bag).unwrap();
    type Topics = std::collections::BTreeMap<(String, String), Vec<(u64, Vec<u8>)>>;
    let mut by_topic = Topics::new();
    for m in rec.messages(None).unwrap() {
        let m = m.unwrap();
        by_topic
            .entry((m.topic.to_string(), m.msg_type.to_string()))
            .or_default()
            .push((m.log_time_ns as u64, m.data.to_vec()));
    }
    by_topic
        .into_iter()
        .map(|((t, ty), v)| {
            let t: &'static str = Box::leak(t.into_boxed_str());
            let ty: &'static str = Box::leak(ty.into_boxed_str());
            (t, ty, v)
        })
        .collect()
}

#[test]
fn damaged_db3_pcap_and_bag_folders_are_refused_or_counted() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let bag = drive(dir);
    let topics = bag_topics(&bag);

    // db3: a page of the messages table overwritten; the messages table dropped.
    let good = dir.join("good.db3");
    write_db3(&good, &topics);
    let mut b = std::fs::read(&good).unwrap();
    let page = 4096;
    let pages = b.len() / page;
    for x in &mut b[(pages / 2) * page + 8..(pages / 2 + 1) * page] {
        *x = 0xA5;
    }
    let corrupt = dir.join("corrupt_page.db3");
    std::fs::write(&corrupt, &b).unwrap();
    read_all(&corrupt);
    run_one(dir, &corrupt, "db3_page");

    let no_messages = dir.join("no_messages.db3");
    std::fs::copy(&good, &no_messages).unwrap();
    rusqlite::Connection::open(&no_messages)
        .unwrap()
        .execute_batch("DROP TABLE messages;")
        .unwrap();
    read_all(&no_messages);
    assert_eq!(run_one(dir, &no_messages, "db3_no_messages"), 1);

    // A bag folder whose metadata.yaml names a file that is not there.
    let folder = dir.join("split_bag");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::copy(&good, folder.join("split_bag_0.db3")).unwrap();
    write_metadata(&folder, "sqlite3", &["split_bag_0.db3", "split_bag_1.db3"]);
    read_all(&folder);
    assert_eq!(run_one(dir, &folder, "bag_missing_file"), 1);
}

#[test]
fn damaged_pcaps_are_refused_or_counted() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let frames: Vec<(u32, u32, Vec<u8>)> = scan(40, 3, "x")
        .packets
        .iter()
        .enumerate()
        .map(|(i, p)| (1, i as u32 * 553, udp_frame(Link::Ethernet, 2368, &p.data)))
        .collect();
    let full = pcap_file(false, false, 1, &frames);
    let cases = [
        ("truncated_record", full[..full.len() - 300].to_vec()),
        ("bad_link_type", pcap_file(false, false, 4242, &frames)),
    ];
    for (case, bytes) in cases {
        let p = dir.join(format!("{case}.pcap"));
        std::fs::write(&p, bytes).unwrap();
        read_all(&p);
        // pcaps carry no pose: `run` lists them as ignored, `inspect` reads them.
        let o = labeler_in(dir).arg("inspect").arg(&p).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "{case}: {err}");
        match o.status.code() {
            Some(3) => {}
            Some(1) => assert!(err.contains(&format!("{case}.pcap")), "{case}: {err}"),
            c => panic!("{case}: exit {c:?}: {err}"),
        }
    }
}
