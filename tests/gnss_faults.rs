//! Bad GNSS and CAN in a recording: a simulated bag rewritten with a NaN and a negative
//! variance, covariance type UNKNOWN, a NO_FIX status, a duplicate and a backwards stamp, a
//! 1 km jump and a CAN silence longer than `max_pose_gap_s` (1.2 s: the drive is 3 s). Each fault is counted under its
//! own reason, and every scan labelled from the faulty bag has the pose the clean bag gives the
//! same rotation (no pose from a bad fix), none inside the CAN silence.

use std::collections::BTreeMap;
use std::path::Path;

use labeler::recording::{self, cdr::CdrReader};
use labeler::sim::msgs::nav_sat_fix;
use serde_json::Value;

use crate::common::recording::{write_mcap, TopicData};
use crate::common::{json_of, labeler_in, ok_json, simulate};

/// A NavSatFix's fields, read back.
struct Fix {
    stamp_ns: i64,
    frame: String,
    status: i8,
    lla: [f64; 3],
    var_enu: [f64; 3],
}

fn read_fix(data: &[u8]) -> Fix {
    let mut r = CdrReader::new(data).unwrap();
    let stamp_ns = r.ros_time_ns().unwrap();
    let frame = r.string().unwrap().to_string();
    let status = r.i8().unwrap();
    let _service = r.u16().unwrap();
    let lla: [f64; 3] = r.f64_array().unwrap();
    let cov: [f64; 9] = r.f64_array().unwrap();
    Fix {
        stamp_ns,
        frame,
        status,
        lla,
        var_enu: [cov[0], cov[4], cov[8]],
    }
}

fn encode(f: &Fix) -> Vec<u8> {
    nav_sat_fix(f.stamp_ns, &f.frame, f.status, f.lla, f.var_enu)
}

/// (topic, type) → messages (log time, bytes) of a bag.
type Topics = BTreeMap<(String, String), Vec<(u64, Vec<u8>)>>;

fn topics_of(bag: &Path) -> Topics {
    let rec = recording::open(bag).unwrap();
    let mut t = Topics::new();
    for m in rec.messages(None).unwrap() {
        let m = m.unwrap();
        t.entry((m.topic.to_string(), m.msg_type.to_string()))
            .or_default()
            .push((m.log_time_ns as u64, m.data.to_vec()));
    }
    t
}

/// `topics` as `DIR/NAME.mcap`, with the simulator's DBC beside it.
fn write_bag(dir: &Path, name: &str, topics: &Topics, dbc: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let data: Vec<TopicData> = topics
        .iter()
        .map(|((t, ty), v)| {
            let t: &'static str = Box::leak(t.clone().into_boxed_str());
            let ty: &'static str = Box::leak(ty.clone().into_boxed_str());
            (t, ty, v.clone())
        })
        .collect();
    write_mcap(&dir.join(format!("{name}.mcap")), &data);
    std::fs::copy(dbc, dir.join(format!("{name}.dbc"))).unwrap();
}

fn state(out: &Path, name: &str) -> Value {
    serde_json::from_slice(&std::fs::read(out.join(format!("dataset/state/{name}.json"))).unwrap())
        .unwrap()
}

#[test]
fn bad_fixes_and_can_silence_are_counted_and_never_give_a_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "9", "3s", &["--no-truth"]);
    let clean = topics_of(&dir.join("recordings/roundabout_s9.mcap"));
    let dbc = dir.join("recordings/roundabout_s9.dbc");

    let mut faulty = clean.clone();
    let fix_key = faulty
        .keys()
        .find(|(_, ty)| ty.ends_with("NavSatFix"))
        .cloned()
        .unwrap();
    let fixes = faulty.get_mut(&fix_key).unwrap();
    let n = fixes.len();
    assert!(n >= 24, "{n} fixes");
    // Faults over the first 1.2 s, at most two fixes (0.3 s) apart, so that the good fixes
    // around each stay within max_pose_gap_s and the scans there are labelled.
    let at = |k: usize| n * k / 18;
    let edit = |fixes: &mut Vec<(u64, Vec<u8>)>, i: usize, f: &dyn Fn(&mut Fix)| {
        let mut fix = read_fix(&fixes[i].1);
        f(&mut fix);
        fixes[i].1 = encode(&fix);
    };
    edit(fixes, at(1), &|f| f.var_enu[0] = f64::NAN);
    edit(fixes, at(2), &|f| f.var_enu[1] = -0.01);
    edit(fixes, at(3), &|f| f.status = -1);
    edit(fixes, at(4), &|f| f.lla[0] += 0.009); // 1 km north
    let unknown = at(5);
    let len = fixes[unknown].1.len();
    fixes[unknown].1[len - 1] = 0; // COVARIANCE_TYPE_UNKNOWN
                                   // A repeated fix and one stamped 50 ms before its predecessor, each logged just after it.
    let (dup_i, back_i) = (at(6), at(7));
    let dup = (fixes[dup_i].0 + 1, fixes[dup_i].1.clone());
    let mut back = read_fix(&fixes[back_i].1);
    back.stamp_ns -= 50_000_000;
    let back = (fixes[back_i].0 + 1, encode(&back));
    fixes.insert(back_i + 1, back);
    fixes.insert(dup_i + 1, dup);

    // CAN silent for 1.2 s from 1.7 s in (longer than max_pose_gap_s = 0.5 s).
    let t0 = fixes[0].0;
    let (quiet_from, quiet_to) = (t0 + 1_700_000_000, t0 + 2_900_000_000);
    let can_key = faulty
        .keys()
        .find(|(_, ty)| ty.contains("can_msgs"))
        .cloned()
        .unwrap();
    faulty
        .get_mut(&can_key)
        .unwrap()
        .retain(|(t, _)| *t < quiet_from || *t > quiet_to);

    write_bag(&dir.join("clean"), "drive", &clean, &dbc);
    write_bag(&dir.join("faulty"), "drive", &faulty, &dbc);
    let run = |recs: &str, every: &str| {
        let mut c = labeler_in(dir);
        c.args([
            "--json",
            "run",
            "--maps",
            "maps",
            "--threads",
            "1",
            "--every",
            every,
        ])
        .args(["--recordings", recs, "--out", &format!("out_{recs}")]);
        c
    };
    // Every rotation of the clean bag that qualifies: the reference poses.
    ok_json(&mut run("clean", "0"));
    let o = run("faulty", "1m").output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary = json_of(&o.stdout);
    assert!(
        summary["skips"]["no_speed"].as_u64() >= Some(1),
        "{summary}"
    );

    let st = state(&dir.join("out_faulty"), "drive");
    let reference: BTreeMap<i64, (f64, f64)> = state(&dir.join("out_clean"), "drive")["scans"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["stamp_ns"].as_i64().unwrap(),
                (
                    s["east_m"].as_f64().unwrap(),
                    s["north_m"].as_f64().unwrap(),
                ),
            )
        })
        .collect();
    let scans = st["scans"].as_array().unwrap();
    assert!(scans.len() >= 5, "{} scans", scans.len());
    for s in scans {
        let t = s["stamp_ns"].as_i64().unwrap();
        // The paper's compensation takes the last speed at most max_pose_gap_s before the
        // rotation's end (100 ms after its start): none exists for these starts.
        let no_speed = quiet_from as i64 + 600_000_000..quiet_to as i64 - 150_000_000;
        assert!(
            !no_speed.contains(&t),
            "scan at {t} ns labelled while CAN was silent"
        );
        let Some(&(e, n)) = reference.get(&t) else {
            panic!("scan at {t} ns is not a rotation the clean bag labels")
        };
        let d = (s["east_m"].as_f64().unwrap() - e).hypot(s["north_m"].as_f64().unwrap() - n);
        // Dropping a good fix's neighbour changes the interpolation by centimetres; a pose
        // from the jumped fix would be off by up to 1 km.
        assert!(
            d < 0.5,
            "scan at {t} ns is {d:.2} m from the clean bag's pose"
        );
    }
    let reasons: Vec<String> = st["lost_reasons"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap().to_string())
        .collect();
    for want in [
        "covariance not finite (1×)",
        "negative variance (1×)",
        "status -1 (no fix) (1×)",
        "covariance type 0 (unknown) (1×)",
        "duplicate stamp (1×)",
        "stamp goes backwards (1×)",
        "fix jumps (position out of reach of the previous fix) (1×)",
    ] {
        assert!(
            reasons.iter().any(|r| r.ends_with(want)),
            "{want} not in {reasons:#?}"
        );
    }
}
