//! `adapt_offline`: the online-adaptation loop in one process on a TUM-layout sequence
//! (7-Scenes redkitchen), reporting depth AbsRel of the frozen network and of the depth each
//! frame got when it was processed (online protocol).
//!
//! Supervision source, stated plainly: **dataset ground-truth poses** replace the SLAM's
//! relative poses, and the 2-D matches come from an epipolar NCC search with those poses
//! ([`matching`]) instead of the SLAM's ORB matches. No dataset depth enters training; it is
//! read only for the evaluation. No segmenter runs here: SDD uses one class, DCE no instances.
//!
//! ```text
//! adapt_offline --dataset ../shared/data/7scenes-redkitchen --frames 1000 --out /tmp/adapt
//! ```
//!
//! Poisoned supervision (issue 11, item 5): `--poison-from K --poison-count 20 --poison-deg 5`
//! rotates the relative pose of 20 consecutive keyframe events by 5°; with `--baseline` the
//! report's `poison` section compares the online AbsRel with the frozen network's over the
//! frames from the first corrupted keyframe on (see `tools/poison_bench.sh`).

mod diag;
mod matching;
mod net;
mod run;

use anyhow::Result;
use clap::Parser;
use std::path::PathBuf;

/// Command line.
#[derive(Debug, Parser)]
#[command(about = "Online depth adaptation in one process (GT poses, epipolar matches)")]
pub struct Args {
    /// TUM-layout dataset folder.
    #[arg(long, default_value = "../shared/data/7scenes-redkitchen")]
    pub dataset: PathBuf,
    /// Model folder of the depth network.
    #[arg(long, default_value = "../shared/models/fastdepth-nyu-224")]
    pub model: PathBuf,
    /// Optional config file for the `[adapt]` and `[depth.refiner]` settings.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Frames to process (from the start).
    #[arg(long, default_value_t = 1000)]
    pub frames: usize,
    /// Frames kept to choose a keyframe's neighbour from (the longest gap allowed).
    #[arg(long, default_value_t = 45)]
    pub gap: usize,
    /// Minimal camera baseline between a keyframe and its neighbour (GT metres).
    #[arg(long, default_value_t = 0.1)]
    pub min_baseline: f64,
    /// A keyframe every this many frames.
    #[arg(long, default_value_t = 3)]
    pub every: usize,
    /// Learning steps after each keyframe.
    #[arg(long, default_value_t = 1)]
    pub steps_per_keyframe: usize,
    /// Hard cap on learning steps.
    #[arg(long, default_value_t = 1000)]
    pub max_steps: u64,
    /// Do not adapt (the "w/o OL" baseline).
    #[arg(long)]
    pub no_adapt: bool,
    /// Also run the frozen network on every frame for a paired baseline.
    #[arg(long)]
    pub baseline: bool,
    /// Learn without the regression guard even if the config enables it (`[adapt.guard]`).
    #[arg(long)]
    pub no_guard: bool,
    /// Learn without the supervision gate even if the config enables it (`[adapt.gate]`).
    /// Here the gate's tracking-quality checks have nothing to judge (ground-truth poses, no
    /// map points): what runs is its pose-consistency check (`adapt.gate.max_epipolar_px`).
    #[arg(long)]
    pub no_gate: bool,
    /// Poisoned supervision: corrupt the relative pose of keyframe events from this one on
    /// (counted from 0 over the keyframe events that reach the learner).
    #[arg(long)]
    pub poison_from: Option<usize>,
    /// Poisoned supervision: number of consecutive corrupted keyframe events.
    #[arg(long, default_value_t = 20)]
    pub poison_count: usize,
    /// Poisoned supervision: rotation error (degrees, about the camera's y axis) added to each
    /// corrupted relative pose. The matches are still found with the true pose (as the SLAM's
    /// feature matches are right while its pose is wrong).
    #[arg(long, default_value_t = 5.0)]
    pub poison_deg: f64,
    /// Write `guard_pairs.csv`: every guard check's per-pair scores beside each state's
    /// ground-truth AbsRel on that pair's keyframe (needs `--baseline` for the frozen network).
    #[arg(long)]
    pub guard_diag: bool,
    /// Kernel threads.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Output folder for loss.csv and report.json.
    #[arg(long, default_value = "out/adapt_offline")]
    pub out: PathBuf,
}

fn main() -> Result<()> {
    let args = Args::parse();
    // As the depth service does: learning steps reuse freed memory (`sol_runtime::alloc`).
    sol_runtime::alloc::retain_freed_memory();
    let report = run::run(&args)?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
