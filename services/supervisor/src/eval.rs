//! `sol eval traj|depth`: thin CLI over `sol-metrics`.

use anyhow::Context;
use clap::{Subcommand, ValueEnum};
use sol_datasets::{Trajectory, TrajectoryFormat};
use sol_metrics::{
    depth_eval, Alignment, Association, Crop, DepthOptions, RpeDelta, Scaling, TrajEvalOptions,
};
use std::path::PathBuf;

/// Trajectory file format on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum FormatArg {
    /// `timestamp tx ty tz qx qy qz qw`, associated by timestamp.
    Tum,
    /// 3×4 row-major per line, associated by row (frame) index; an all-`nan` row is a frame
    /// without a pose.
    Kitti,
    /// Ground truth an EuRoC / ASL CSV (`state_groundtruth_estimate0/data.csv`, ns
    /// timestamps), associated by timestamp with the estimate: TUM (`trajectory.tum`, as
    /// `evo_ape euroc` takes it) or, for a path ending in `.csv`, EuRoC CSV
    /// (`trajectory.euroc.csv`, which `sol run` also writes for an EuRoC input).
    Euroc,
}

/// Alignment on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum AlignArg {
    /// Rigid Umeyama alignment.
    Se3,
    /// Similarity alignment (monocular scale).
    Sim3,
    /// No alignment.
    None,
}

/// Unit of the RPE delta.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum RpeUnit {
    /// Frames.
    Frames,
    /// Metres of travelled path.
    M,
}

/// Depth scaling on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ScalingArg {
    /// Per-image median ratio.
    Median,
    /// Per-image mean ratio.
    Mean,
    /// Metric, no scaling.
    None,
}

/// Evaluation subcommands.
#[derive(Subcommand)]
pub enum EvalCommand {
    /// ATE / RPE / KITTI segment errors of an estimated trajectory (numbers match `evo`).
    Traj {
        /// Ground-truth trajectory file.
        #[arg(long)]
        gt: PathBuf,
        /// Estimated trajectory file.
        #[arg(long)]
        est: PathBuf,
        /// File format of both files.
        #[arg(long, value_enum, default_value = "tum")]
        format: FormatArg,
        /// Alignment of the estimate before errors are taken.
        #[arg(long, value_enum, default_value = "se3")]
        align: AlignArg,
        /// RPE delta (integer for frames).
        #[arg(long, default_value_t = 1.0)]
        rpe_delta: f64,
        /// RPE delta unit.
        #[arg(long, value_enum, default_value = "frames")]
        rpe_unit: RpeUnit,
        /// Pick RPE pairs on the ground truth instead of the estimate (evo default: estimate).
        #[arg(long)]
        rpe_pairs_from_gt: bool,
        /// KITTI segment lengths in metres, comma separated.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "100,200,300,400,500,600,700,800"
        )]
        kitti_segments: Vec<f64>,
        /// Short segment lengths (m) for drift on short sequences.
        #[arg(long, value_delimiter = ',', default_value = "10,20,50")]
        short_segments: Vec<f64>,
        /// Maximal timestamp difference for TUM association, seconds (evo default).
        #[arg(long, default_value_t = 0.01)]
        max_diff: f64,
        /// Print the full report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Depth metrics of predicted depth PNGs (metres × 5000, named `<timestamp>.png`).
    Depth {
        /// Dataset folder with ground-truth depth (TUM layout or KITTI raw).
        #[arg(long)]
        dataset: PathBuf,
        /// Folder of predicted depth PNGs.
        #[arg(long)]
        pred: PathBuf,
        /// Scaling of predictions.
        #[arg(long, value_enum, default_value = "median")]
        scaling: ScalingArg,
        /// Minimal ground-truth depth, metres.
        #[arg(long, default_value_t = 0.1)]
        min_depth: f64,
        /// Maximal ground-truth depth, metres.
        #[arg(long, default_value_t = 10.0)]
        max_depth: f64,
        /// Apply the KITTI Garg crop.
        #[arg(long)]
        kitti_crop: bool,
        /// Prediction PNG value per metre (default 5000; u16 then ends at 13.1 m).
        #[arg(long, default_value_t = sol_datasets::PRED_DEPTH_SCALE)]
        pred_scale: f64,
        /// A second prediction folder (e.g. the same run with `--no-adapt`): both are then
        /// summarised on the frames both evaluated, with the AbsRel ratio (run / baseline).
        #[arg(long)]
        baseline: Option<PathBuf>,
        /// Print the full report as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Runs one evaluation subcommand.
///
/// The result goes to stdout in one write; a reader that closed the pipe early (`| head`) is
/// not an error.
pub fn run(cmd: EvalCommand) -> anyhow::Result<()> {
    let mut out = String::new();
    report(cmd, &mut out)?;
    let mut stdout = std::io::stdout().lock();
    match std::io::Write::write_all(&mut stdout, out.as_bytes())
        .and_then(|()| std::io::Write::flush(&mut stdout))
    {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

/// Computes one evaluation and writes its text (or JSON) report into `out`.
fn report(cmd: EvalCommand, out: &mut String) -> anyhow::Result<()> {
    use std::fmt::Write as _;
    match cmd {
        EvalCommand::Traj {
            gt,
            est,
            format,
            align,
            rpe_delta,
            rpe_unit,
            rpe_pairs_from_gt,
            kitti_segments,
            short_segments,
            max_diff,
            json,
        } => {
            let (gt_fmt, est_fmt, association) = match format {
                FormatArg::Tum => (
                    TrajectoryFormat::Tum,
                    TrajectoryFormat::Tum,
                    Association::Time { max_diff },
                ),
                FormatArg::Kitti => (
                    TrajectoryFormat::Kitti,
                    TrajectoryFormat::Kitti,
                    Association::Index,
                ),
                FormatArg::Euroc => (
                    TrajectoryFormat::Euroc,
                    if est
                        .extension()
                        .is_some_and(|x| x.eq_ignore_ascii_case("csv"))
                    {
                        TrajectoryFormat::Euroc
                    } else {
                        TrajectoryFormat::Tum
                    },
                    Association::Time { max_diff },
                ),
            };
            let g = Trajectory::load(&gt, gt_fmt).with_context(|| "loading ground truth")?;
            let e = Trajectory::load(&est, est_fmt).with_context(|| "loading estimate")?;
            let rpe_delta = match rpe_unit {
                RpeUnit::Frames => {
                    anyhow::ensure!(
                        rpe_delta >= 1.0 && rpe_delta.fract() == 0.0,
                        "--rpe-delta must be a positive integer for --rpe-unit frames"
                    );
                    RpeDelta::Frames(rpe_delta as usize)
                }
                RpeUnit::M => {
                    anyhow::ensure!(rpe_delta > 0.0, "--rpe-delta must be positive");
                    RpeDelta::Metres(rpe_delta)
                }
            };
            let opts = TrajEvalOptions {
                association,
                alignment: match align {
                    AlignArg::Se3 => Alignment::Se3,
                    AlignArg::Sim3 => Alignment::Sim3,
                    AlignArg::None => Alignment::None,
                },
                rpe_delta,
                rpe_pairs_from_gt,
                segment_lengths: kitti_segments,
                short_segment_lengths: short_segments,
            };
            let r = sol_metrics::evaluate_trajectory(
                &g.timestamps,
                &g.poses,
                &e.timestamps,
                &e.poses,
                &opts,
            )?;
            if json {
                writeln!(out, "{}", serde_json::to_string_pretty(&r)?)?;
            } else {
                writeln!(
                    out,
                    "matched {} of {} gt / {} est poses, alignment {:?}, scale {:.6}",
                    r.matched, r.gt_poses, r.est_poses, r.alignment, r.scale
                )?;
                writeln!(
                    out,
                    "ATE  rmse {:.6} m  mean {:.6}  median {:.6}  max {:.6}",
                    r.ate_rmse_m, r.ate_mean_m, r.ate_median_m, r.ate_max_m
                )?;
                writeln!(
                    out,
                    "RPE  trans rmse {:.6} m  rot rmse {:.6} deg  ({} pairs)",
                    r.rpe_trans_rmse_m, r.rpe_rot_rmse_deg, r.rpe.pairs
                )?;
                for s in r
                    .segments
                    .per_length
                    .iter()
                    .chain(&r.short_segments.per_length)
                {
                    writeln!(
                        out,
                        "segment {:>5} m: t_rel {:.4} %  r_rel {:.4} deg/100m  ({} segments)",
                        s.length_m, s.t_rel_pct, s.r_rel_deg_per_100m, s.segments
                    )?;
                }
                match (r.kitti_t_rel_pct, r.kitti_r_rel_deg_per_100m) {
                    (Some(t), Some(rr)) => {
                        writeln!(out, "KITTI t_rel {t:.4} %  r_rel {rr:.4} deg/100m")?
                    }
                    _ => writeln!(
                        out,
                        "KITTI t_rel undefined (sequence shorter than {:?} m)",
                        r.segments.undefined_lengths
                    )?,
                }
            }
            Ok(())
        }
        EvalCommand::Depth {
            dataset,
            pred,
            scaling,
            min_depth,
            max_depth,
            kitti_crop,
            pred_scale,
            baseline,
            json,
        } => {
            anyhow::ensure!(
                min_depth > 0.0 && max_depth > min_depth,
                "need 0 < --min-depth < --max-depth"
            );
            anyhow::ensure!(pred_scale > 0.0, "--pred-scale must be positive");
            let opts = DepthOptions {
                scaling: match scaling {
                    ScalingArg::Median => Scaling::Median,
                    ScalingArg::Mean => Scaling::Mean,
                    ScalingArg::None => Scaling::None,
                },
                min_depth,
                max_depth,
                crop: if kitti_crop { Crop::Garg } else { Crop::None },
                pred_scale,
            };
            if let Some(base) = baseline {
                let c = depth_eval::compare_depth_dirs(&dataset, &pred, &base, &opts)?;
                if json {
                    writeln!(out, "{}", serde_json::to_string_pretty(&c)?)?;
                } else {
                    writeln!(
                        out,
                        "{} common images ({} in the run only, {} in the baseline only)",
                        c.common_frames, c.run_only, c.baseline_only
                    )?;
                    for (name, m) in [("run", &c.run.mean), ("baseline", &c.baseline.mean)] {
                        writeln!(
                            out,
                            "{name:<8} abs_rel {:.4}  rmse {:.4}  d1 {:.4}",
                            m.abs_rel, m.rmse, m.delta1
                        )?;
                    }
                    writeln!(out, "abs_rel ratio {:.4}", c.abs_rel_ratio)?;
                }
                return Ok(());
            }
            let r = depth_eval::evaluate_depth_dir(&dataset, &pred, &opts)?;
            if json {
                writeln!(out, "{}", serde_json::to_string_pretty(&r)?)?;
            } else {
                let m = &r.summary.mean;
                writeln!(
                    out,
                    "{} images ({} predictions found, {} skipped, {} gt frames)",
                    r.summary.images, r.predictions_found, r.skipped, r.gt_frames
                )?;
                writeln!(out,
                    "abs_rel {:.4}  sq_rel {:.4}  rmse {:.4}  rmse_log {:.4}  d1 {:.4}  d2 {:.4}  d3 {:.4}",
                    m.abs_rel, m.sq_rel, m.rmse, m.rmse_log, m.delta1, m.delta2, m.delta3
                )?;
                writeln!(
                    out,
                    "scale median {:.4}  rel std {:.4}",
                    r.summary.scale_median, r.summary.scale_rel_std
                )?;
            }
            Ok(())
        }
    }
}
