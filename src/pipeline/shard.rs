//! A labelling run cut into shards for independent tasks (a Slurm array, Ray tasks,
//! Kubernetes Indexed Jobs): every shard plans the same work units from the inputs alone —
//! whole recordings, long ones cut into time windows — deals them to shards by size, and
//! labels its own units into a partial dataset; [`super::merge`] joins the parts.
//!
//! A window is a span of scan start stamps. Its shard decodes the recording from the start
//! (the selection's odometer, every-DIST rule and variance gate are a walk over the whole
//! drive, so a window cannot start mid-walk) but labels only the rotations starting inside
//! it and stops decoding after it: its scans, names and numbers are exactly those an
//! unsharded run gives there.

use std::path::Path;

use super::drive::Found;
pub use super::window::{unit_id, ShardConfig, ShardSpec, Window};
use crate::recording::RecordingConfig;

/// Bytes of a file, or of every file under a folder (a rosbag2 folder).
fn size_bytes(path: &Path) -> u64 {
    let Ok(md) = std::fs::metadata(path) else {
        return 0;
    };
    if !md.is_dir() {
        return md.len();
    }
    std::fs::read_dir(path)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| size_bytes(&e.path()))
        .sum()
}

/// `count` equal windows over `[first, last]`.
fn windows(first_ns: i64, last_ns: i64, count: u32) -> Vec<Window> {
    let span = (last_ns - first_ns) as i128;
    (0..count)
        .map(|k| {
            let edge = |k: u32| first_ns + (span * k as i128 / count as i128) as i64;
            Window {
                index: k,
                count,
                from_ns: if k == 0 { i64::MIN } else { edge(k) },
                to_ns: if k + 1 == count {
                    i64::MAX
                } else {
                    edge(k + 1)
                },
            }
        })
        .collect()
}

/// A work unit and its cost (bytes of recording it covers), for dealing units to shards.
#[derive(Debug, Clone)]
pub struct Unit {
    pub found: Found,
    pub cost: u64,
}

/// Every work unit of a run over `recordings`, in their order: recordings longer than
/// `window_s` (0: none) cut into equal windows. A recording that cannot be opened stays
/// whole (its labelling reports why).
pub fn plan_units(recordings: &[Found], window_s: f64, recording: &RecordingConfig) -> Vec<Unit> {
    let mut out = Vec::new();
    for f in recordings {
        let bytes = size_bytes(&f.path);
        // A drive folder's time span is its capture's.
        let rec_path = if crate::recording::file_drive::is_file_drive(&f.path) {
            crate::recording::file_drive::load(&f.path)
                .ok()
                .map(|d| d.pcap)
        } else {
            Some(f.path.clone())
        };
        let span = (window_s > 0.0)
            .then(|| crate::recording::open_with(rec_path.as_ref()?, recording).ok())
            .flatten()
            .and_then(|rec| rec.quick_time_span_ns().ok().flatten());
        let count = span.map_or(1, |(a, b)| {
            let n = ((b - a) as f64 * 1e-9 / window_s).ceil();
            n.clamp(1.0, 100_000.0) as u32
        });
        match span {
            Some((a, b)) if count > 1 => {
                for w in windows(a, b, count) {
                    out.push(Unit {
                        found: Found {
                            window: Some(w),
                            ..f.clone()
                        },
                        cost: bytes / count as u64,
                    });
                }
            }
            _ => out.push(Unit {
                found: f.clone(),
                cost: bytes,
            }),
        }
    }
    out
}

/// The units of shard `spec`, in plan order: units are dealt largest first, each to the
/// shard with the least work so far (the lowest-numbered on a tie), so every shard computes
/// the same deal from the same plan.
pub fn assign(units: &[Unit], spec: ShardSpec) -> Vec<Found> {
    let mut order: Vec<usize> = (0..units.len()).collect();
    order.sort_by(|&a, &b| units[b].cost.cmp(&units[a].cost).then(a.cmp(&b)));
    let mut load = vec![0u64; spec.count as usize];
    let mut owner = vec![0usize; units.len()];
    for i in order {
        let s = (0..load.len()).min_by_key(|&s| (load[s], s)).unwrap_or(0);
        // Zero-byte units still spread out.
        load[s] += units[i].cost.max(1);
        owner[i] = s;
    }
    units
        .iter()
        .zip(owner)
        .filter(|(_, s)| *s + 1 == spec.index as usize)
        .map(|(u, _)| u.found.clone())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(id: &str, cost: u64) -> Unit {
        Unit {
            found: Found {
                path: id.into(),
                id: id.into(),
                window: None,
            },
            cost,
        }
    }

    #[test]
    fn specs_parse_and_name() {
        let s: ShardSpec = "2/12".parse().unwrap();
        assert_eq!((s.index, s.count), (2, 12));
        assert_eq!(s.dataset_name("d"), "d-shard-02-of-12");
        for bad in ["0/3", "4/3", "1", "a/b", "1/0"] {
            assert!(bad.parse::<ShardSpec>().is_err(), "{bad}");
        }
    }

    #[test]
    fn windows_partition_time() {
        let w = windows(1_000, 10_000, 3);
        assert_eq!(w.len(), 3);
        assert_eq!(w[0].from_ns, i64::MIN);
        assert_eq!(w[2].to_ns, i64::MAX);
        for t in [
            i64::MIN,
            0,
            999,
            1_000,
            3_999,
            4_000,
            9_999,
            10_000,
            i64::MAX - 1,
        ] {
            assert_eq!(w.iter().filter(|x| x.contains(t)).count(), 1, "t = {t}");
        }
        assert_eq!((w[0].to_ns, w[1].to_ns), (4_000, 7_000));
    }

    #[test]
    fn every_unit_goes_to_exactly_one_shard_and_loads_balance() {
        let units: Vec<Unit> = (0..20)
            .map(|i| unit(&format!("r{i:02}"), 100 + (i * 37 % 11) as u64 * 50))
            .collect();
        for n in 1..=5u32 {
            let mut seen = Vec::new();
            let mut loads = Vec::new();
            for i in 1..=n {
                let mine = assign(&units, ShardSpec { index: i, count: n });
                loads.push(
                    mine.iter()
                        .map(|f| units.iter().find(|u| u.found.id == f.id).unwrap().cost)
                        .sum::<u64>(),
                );
                seen.extend(mine.into_iter().map(|f| f.id));
            }
            seen.sort();
            let mut all: Vec<String> = units.iter().map(|u| u.found.id.clone()).collect();
            all.sort();
            assert_eq!(seen, all, "N = {n}");
            let (lo, hi) = (loads.iter().min().unwrap(), loads.iter().max().unwrap());
            // Greedy largest-first: the spread is at most one unit's cost (≤ 600 here).
            assert!(hi - lo <= 600, "N = {n}: loads {loads:?}");
        }
    }
}
