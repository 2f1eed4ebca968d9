//! `labeler split`: regenerate the train/validation split of a dataset without relabelling.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::{Ctx, UsageError};
use crate::dataset::manifest::{self, FinalizeInputs, Manifest};
use crate::dataset::split::SplitConfig;
use crate::dataset::store::RecordingState;
use crate::error::Outcome;
use crate::label::select::parse_distance_m;

/// Example: `labeler split out/dataset --val 0.25 --tile 300m --seed 3`
///
/// Rewrites splits/train.txt, splits/val.txt, splits/buffer.txt, dataset.parquet (its split column) and
/// manifest.json (split summary, train statistics) from the dataset's state files; the
/// labelled scans are not touched. Options default to the dataset's current split settings.
#[derive(Debug, Args)]
pub struct SplitArgs {
    /// Dataset folder written by `labeler run`.
    pub dataset: PathBuf,
    /// Fraction of scans for validation, in [0, 1).
    #[arg(long)]
    pub val: Option<f64>,
    /// Tile side: 200m, 0.5km.
    #[arg(long, value_parser = parse_distance_m)]
    pub tile: Option<f64>,
    /// Seed of the tile shuffle.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Training scans closer than DIST to a validation scan are left out of both splits
    /// (split "buffer"): 50m, 0 keeps them.
    #[arg(long, value_name = "DIST", value_parser = parse_distance_m)]
    pub buffer: Option<f64>,
    /// When another process is writing or reading the dataset (its lock OUT/.NAME.lock is
    /// held), wait for it to finish instead of failing at once.
    #[arg(long)]
    pub wait: bool,
}

pub fn run(args: SplitArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let dir = &args.dataset;
    let _lock = super::lock_dataset(dir, crate::dataset::lock::Access::Write, args.wait)?;
    let mpath = dir.join("manifest.json");
    let bytes = std::fs::read(&mpath).with_context(|| {
        format!(
            "{}: not a dataset folder (no manifest.json; run `labeler run` first)",
            dir.display()
        )
    })?;
    let old: Manifest = serde_json::from_slice(&bytes)
        .with_context(|| format!("{}: unreadable manifest", mpath.display()))?;
    let split = SplitConfig {
        val_fraction: args.val.unwrap_or(old.split.val_fraction),
        tile_m: args.tile.unwrap_or(old.split.tile_m),
        seed: args.seed.unwrap_or(old.split.seed),
        buffer_m: args.buffer.unwrap_or(old.split.buffer_m),
    };
    split
        .validate()
        .map_err(|m| UsageError(format!("split: {m}")))?;
    let mut states: Vec<RecordingState> = Vec::new();
    for r in &old.recordings {
        let p = dir.join(r.state_file());
        let b = std::fs::read(&p).with_context(|| format!("cannot read {}", p.display()))?;
        states.push(
            serde_json::from_slice(&b).with_context(|| format!("{}: unreadable", p.display()))?,
        );
    }
    let mut config = old.config.clone();
    if let Some(obj) = config.as_object_mut() {
        obj.insert("split".into(), serde_json::to_value(&split)?);
    }
    let writers = serde_json::from_value::<crate::config::Config>(config.clone())
        .map(|c| c.writers)
        .unwrap_or_default();
    let m = manifest::finalize(
        dir,
        &states,
        FinalizeInputs {
            split: &split,
            parquet: writers.parquet(),
            parquet_layout: writers.parquet_layout,
            parquet_from: None,
            config,
            layout: old.image.clone(),
            maps: old.maps.clone(),
            recordings_dir: old.recordings_dir.clone(),
            maps_dir: old.maps_dir.clone(),
            map_repairs: old.map_repairs.clone(),
            durability: crate::dataset::Durability::Fsync,
            shard: old.shard.clone(),
        },
    )?;
    if ctx.json {
        println!("{}", serde_json::to_string(&m.split)?);
    } else {
        println!(
            "split        {} train / {} val scans ({} / {} tiles of {} m, seed {}), {} within {} m \
             of validation left out",
            m.split.train_scans,
            m.split.val_scans,
            m.split.train_tiles,
            m.split.val_tiles,
            m.split.tile_m,
            m.split.seed,
            m.split.buffer_scans,
            m.split.buffer_m
        );
        if let Some(d) = m.split.min_train_val_distance_m {
            println!("closest      train and val scans {d:.1} m apart");
        }
    }
    Ok(Outcome::Ok)
}
