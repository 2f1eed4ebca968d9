use std::fs;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::{Ctx, UsageError};
use crate::dataset::write_atomic;
use crate::error::Outcome;
use crate::sim::{self, ReturnMode};

/// How the simulated drive is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Layout {
    /// A ROS 2 bag (MCAP) and its DBC.
    Bag,
    /// A drive folder as loggers without ROS write it: Velodyne pcap, NMEA log (GGA, RMC,
    /// GST, HDT), candump -l log, DBC and drive.toml.
    Files,
}

/// Simulate a town and a drive. The Lanelet2 map goes to --maps, the bag (MCAP) and its DBC
/// (or with --layout files the drive folder TOWN_sSEED/) and the truth files (Parquet) to
/// --out, named TOWN_sSEED.*.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Town to simulate (see --list).
    #[arg(long, default_value = "roundabout")]
    pub town: String,
    /// List the towns and exit.
    #[arg(long)]
    pub list: bool,
    /// Output folder for the bag, its DBC and its truth file.
    #[arg(long, default_value = "recordings")]
    pub out: PathBuf,
    /// Output folder for the Lanelet2 map.
    #[arg(long, default_value = "maps")]
    pub maps: PathBuf,
    /// Drive duration: seconds, or with a unit (20s, 1.5m).
    #[arg(long, default_value = "20s", value_parser = parse_duration_s)]
    pub duration: f64,
    /// Seed of the town geometry, the scene and every noise source.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Top speed, km/h (overrides [sim] speed_kmh).
    #[arg(long)]
    pub speed_kmh: Option<f64>,
    /// Rotor speed, RPM (overrides [sim] rpm).
    #[arg(long)]
    pub rpm: Option<f64>,
    /// Dual return mode (overrides [sim] return_mode).
    #[arg(long)]
    pub dual: bool,
    /// Skip the per-point truth file (about 9 MB per second of drive), e.g. for long
    /// benchmark drives; the per-scan truth is still written.
    #[arg(long)]
    pub no_truth: bool,
    /// Write the drive as a bag, or as files (pcap + NMEA + candump + DBC in a folder).
    #[arg(long, value_enum, default_value = "bag")]
    pub layout: Layout,
}

pub(crate) fn parse_duration_s(s: &str) -> Result<f64, String> {
    let s = s.trim();
    let (num, mul) = if let Some(v) = s.strip_suffix("ms") {
        (v, 1e-3)
    } else if let Some(v) = s.strip_suffix('s') {
        (v, 1.0)
    } else if let Some(v) = s.strip_suffix("min") {
        (v, 60.0)
    } else if let Some(v) = s.strip_suffix('m') {
        (v, 60.0)
    } else if let Some(v) = s.strip_suffix('h') {
        (v, 3600.0)
    } else {
        (s, 1.0)
    };
    let v: f64 = num.trim().parse().map_err(|_| {
        format!("duration {s:?}: expected a number with an optional unit s, m or h")
    })?;
    if !(v * mul > 0.0 && v * mul <= 86_400.0) {
        return Err(format!(
            "duration {s:?}: expected more than 0 s and at most 24 h"
        ));
    }
    Ok(v * mul)
}

/// What one simulation wrote.
pub struct SimFiles {
    pub map: PathBuf,
    /// The bag, or with `--layout files` the drive folder.
    pub bag: PathBuf,
    pub dbc: PathBuf,
    /// With `--layout files`: what the drive folder holds.
    pub drive_files: Option<sim::files::DriveFiles>,
    /// None with `--no-truth`.
    pub truth_points: Option<PathBuf>,
    pub truth_scans: PathBuf,
    pub summary: sim::DriveSummary,
}

pub fn run(args: SimulateArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    if args.list {
        for (name, what) in sim::town::TOWNS {
            println!("{name:12} {what}");
        }
        return Ok(Outcome::Ok);
    }
    let files = simulate_files(&args, ctx)?;
    let drive_files = files.drive_files.clone();
    let (map_path, bag_path, dbc_path, points_path, scans_path, s) = (
        files.map,
        files.bag,
        files.dbc,
        files.truth_points,
        files.truth_scans,
        files.summary,
    );
    if ctx.json {
        let v = serde_json::json!({
            "town": args.town, "seed": args.seed, "map": map_path, "bag": bag_path, "dbc": dbc_path,
            "truth_points": points_path, "truth_scans": scans_path, "summary": s,
            "drive_files": drive_files.as_ref().map(|d| serde_json::json!({
                "pcap": d.pcap, "nmea": d.nmea, "candump": d.candump, "dbc": d.dbc,
                "drive_toml": d.drive_toml, "data_packets": d.data_packets,
                "position_packets": d.position_packets, "fixes": d.fixes,
                "can_frames": d.can_frames,
            })),
        });
        println!("{v}");
    } else {
        println!(
            "town        {} (seed {}, lap {:.1} s)",
            args.town, args.seed, s.lap_s
        );
        println!("map         {}", map_path.display());
        match &drive_files {
            Some(d) => println!(
                "drive       {} (pcap {} data + {} position packets, nmea {} fixes, candump {} frames)",
                bag_path.display(),
                d.data_packets,
                d.position_packets,
                d.fixes,
                d.can_frames
            ),
            None => println!("bag         {}", bag_path.display()),
        }
        println!("dbc         {}", dbc_path.display());
        match &points_path {
            Some(p) => println!("truth       {} , {}", p.display(), scans_path.display()),
            None => println!("truth       {} (per scan only)", scans_path.display()),
        }
        println!(
            "scans       {} ({} packets, {} points, {:.2} s)",
            s.scans, s.packets, s.points, s.duration_s
        );
        println!(
            "gnss / can  {} fixes, {} frames",
            s.gnss_messages, s.can_frames
        );
    }
    Ok(Outcome::Ok)
}

/// Where the built-in sample drive lives, relative to the working directory.
pub const SAMPLE_BAG: &str = "recordings/roundabout_s7.mcap";

/// The built-in sample drive (30 s of the roundabout town, seed 7: about 220 m, 21 labelled
/// scans at the default 10 m), simulated into
/// `recordings/` and `maps/` on first use. Reproducible: the same command always writes the
/// same bytes.
pub fn builtin_sample(ctx: &Ctx) -> anyhow::Result<PathBuf> {
    let bag = PathBuf::from(SAMPLE_BAG);
    if bag.exists() {
        return Ok(bag);
    }
    log::warn!(
        "{SAMPLE_BAG} is absent: simulating it first (labeler simulate --town roundabout \
         --seed 7 --duration 30s)"
    );
    let args = SimulateArgs {
        town: "roundabout".into(),
        list: false,
        out: PathBuf::from("recordings"),
        maps: PathBuf::from("maps"),
        duration: 30.0,
        seed: 7,
        speed_kmh: None,
        rpm: None,
        dual: false,
        no_truth: false,
        layout: Layout::Bag,
    };
    let files = simulate_files(&args, ctx)?;
    Ok(files.bag)
}

/// Simulate `args.town` and write its map, bag, DBC and truth files atomically.
pub fn simulate_files(args: &SimulateArgs, ctx: &Ctx) -> anyhow::Result<SimFiles> {
    let mut cfg = ctx.config.sim.clone();
    if let Some(v) = args.speed_kmh {
        cfg.speed_kmh = v;
    }
    if let Some(v) = args.rpm {
        cfg.rpm = v;
    }
    if args.dual {
        cfg.return_mode = ReturnMode::Dual;
    }
    cfg.validate()
        .map_err(|m| UsageError(format!("simulate: {m}")))?;
    if !sim::town::TOWNS.iter().any(|t| t.0 == args.town) {
        let known: Vec<_> = sim::town::TOWNS.iter().map(|t| t.0).collect();
        return Err(UsageError(format!(
            "unknown town {:?}; known towns: {}",
            args.town,
            known.join(", ")
        ))
        .into());
    }
    fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    fs::create_dir_all(&args.maps).with_context(|| format!("creating {}", args.maps.display()))?;
    let stem = format!("{}_s{}", args.town, args.seed);
    let world = sim::build_world(&args.town, args.seed, &cfg)?;

    let map_path = args.maps.join(format!("{stem}.osm"));
    write_atomic(&map_path, |w| {
        sim::write_map(&world, &cfg, w).map_err(std::io::Error::other)
    })
    .with_context(|| format!("writing {}", map_path.display()))?;
    let files = args.layout == Layout::Files;
    let dbc_path = args.out.join(format!("{stem}.dbc"));
    if !files {
        write_atomic(&dbc_path, |w| {
            std::io::Write::write_all(w, sim::output::DBC.as_bytes())
        })
        .with_context(|| format!("writing {}", dbc_path.display()))?;
    }

    // The file layout is rewritten from a bag that is not kept: a hidden name, so that a
    // run over --out never sees it.
    let bag_path = if files {
        args.out.join(format!(".{stem}.layout.mcap"))
    } else {
        args.out.join(format!("{stem}.mcap"))
    };
    let points_path = args.out.join(format!("{stem}.truth_points.parquet"));
    let scans_path = args.out.join(format!("{stem}.truth_scans.parquet"));
    let total = (args.duration * cfg.rpm / 60.0).floor().max(1.0) as u64;
    let bar = super::progress_bar(Some(total), "simulate", ctx);
    let mut summary = None;
    let mut drive = |wb: &mut std::io::BufWriter<std::fs::File>,
                     wp: &mut (dyn std::io::Write + Send),
                     ws: &mut std::io::BufWriter<std::fs::File>|
     -> std::io::Result<()> {
        let s = sim::run_drive(
            &world,
            &cfg,
            args.seed,
            args.duration,
            wb,
            wp,
            ws,
            &mut |n| bar.set_position(n),
        )
        .map_err(std::io::Error::other)?;
        summary = Some(s);
        Ok(())
    };
    write_atomic(&bag_path, |wb| {
        write_atomic(&scans_path, |ws| {
            if args.no_truth {
                let _ = std::fs::remove_file(&points_path);
                drive(wb, &mut std::io::sink(), ws)
            } else {
                write_atomic(&points_path, |wp| drive(wb, wp, ws))
            }
        })
    })
    .with_context(|| format!("writing {}", bag_path.display()))?;
    bar.finish_and_clear();
    let s = summary.context("simulation produced no summary")?;
    let (bag_path, dbc_path, drive_files) = if files {
        let dir = args.out.join(&stem);
        let written = sim::files::write_drive_files(&bag_path, &dir, &stem)
            .with_context(|| format!("writing the drive folder {}", dir.display()))?;
        fs::remove_file(&bag_path).with_context(|| format!("removing {}", bag_path.display()))?;
        (dir, written.dbc.clone(), Some(written))
    } else {
        (bag_path, dbc_path, None)
    };
    Ok(SimFiles {
        map: map_path,
        bag: bag_path,
        dbc: dbc_path,
        drive_files,
        truth_points: (!args.no_truth).then_some(points_path),
        truth_scans: scans_path,
        summary: s,
    })
}

#[cfg(test)]
mod tests {
    use super::parse_duration_s;

    #[test]
    fn durations_parse_with_units() {
        assert_eq!(parse_duration_s("60s"), Ok(60.0));
        assert_eq!(parse_duration_s("1.5m"), Ok(90.0));
        assert_eq!(parse_duration_s("2"), Ok(2.0));
        assert!(parse_duration_s("0s").is_err());
        assert!(parse_duration_s("abc").is_err());
    }
}
