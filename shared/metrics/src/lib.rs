//! sol-metrics: trajectory and depth evaluation, numerically matching the reference tools.
//!
//! * [`ate`]: absolute trajectory error after Umeyama SE(3)/Sim(3)/no alignment (as `evo_ape`).
//! * [`rpe`]: relative pose error over a frame or metre delta (as `evo_rpe`).
//! * [`segments`]: KITTI devkit t_rel / r_rel over segment lengths, and short-segment drift.
//! * [`depth`]: AbsRel, SqRel, RMSE, RMSE log, δ thresholds with median/mean scaling and crops.
//! * [`evaluate_trajectory`] / [`depth_eval::evaluate_depth_dir`]: what `sol eval` runs.
//!
//! ```
//! use sol_metrics::{evaluate_trajectory, TrajEvalOptions};
//! use sol_geometry::{Isometry3, Vector3};
//! let t: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
//! let gt: Vec<_> = t.iter().map(|&s| Isometry3::translation(s, s * s, 0.0)).collect();
//! let est: Vec<_> = gt.iter().map(|p| Isometry3::translation(1.0, 0.0, 0.0) * p).collect();
//! let r = evaluate_trajectory(&t, &gt, &t, &est, &TrajEvalOptions::default()).unwrap();
//! assert!(r.ate_rmse_m < 1e-9);
//! ```
#![warn(missing_docs)]

pub mod associate;
pub mod ate;
pub mod depth;
pub mod depth_eval;
pub mod rpe;
pub mod segments;
pub mod stats;

pub use ate::{Alignment, AteResult};
pub use depth::{Crop, DepthEvaluator, DepthMetrics, DepthOptions, DepthSummary, Scaling};
pub use rpe::{RpeDelta, RpeResult};
pub use segments::{SegmentError, SegmentErrors};
pub use stats::ErrorStats;

use serde::{Deserialize, Serialize};
use sol_geometry::Isometry3;

/// Errors of the evaluation.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// Paired inputs differ in length.
    #[error("ground truth has {gt} poses but the estimate {est}")]
    LengthMismatch {
        /// Ground-truth length.
        gt: usize,
        /// Estimate length.
        est: usize,
    },
    /// No pose of the estimate matched the ground truth.
    #[error("no estimated pose matches the ground truth (check timestamps / --format)")]
    NoMatches,
    /// A delta or segment setting produced no pairs.
    #[error("no pose pairs for {what}")]
    NoPairs {
        /// What was attempted.
        what: String,
    },
    /// Alignment failed (too few or degenerate positions).
    #[error("alignment failed: {0}")]
    Align(#[from] sol_geometry::AlignError),
    /// Reading the dataset or predictions failed.
    #[error(transparent)]
    Dataset(#[from] sol_datasets::DatasetError),
    /// No depth image could be evaluated.
    #[error("no depth prediction could be evaluated: {reason}")]
    NoDepth {
        /// Why (e.g. no prediction file matched a dataset timestamp).
        reason: String,
    },
}

/// How estimated and ground-truth poses are paired.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Association {
    /// Nearest timestamp within `max_diff` seconds (TUM; evo's default 0.01 s).
    Time {
        /// Maximal time difference, seconds.
        max_diff: f64,
    },
    /// Same frame (KITTI: equal row stamps; see [`associate::associate_by_index`]).
    Index,
}

/// Options of [`evaluate_trajectory`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrajEvalOptions {
    /// Pairing rule.
    pub association: Association,
    /// Alignment of the estimate (applied before ATE, RPE and segment errors).
    pub alignment: Alignment,
    /// RPE delta.
    pub rpe_delta: RpeDelta,
    /// Choose RPE pairs on the ground truth instead of the estimate (evo default: estimate).
    pub rpe_pairs_from_gt: bool,
    /// KITTI segment lengths (m) for t_rel / r_rel.
    pub segment_lengths: Vec<f64>,
    /// Short segment lengths (m) for drift on sequences below 100 m.
    pub short_segment_lengths: Vec<f64>,
}

impl Default for TrajEvalOptions {
    fn default() -> Self {
        Self {
            association: Association::Time { max_diff: 0.01 },
            alignment: Alignment::Se3,
            rpe_delta: RpeDelta::Frames(1),
            rpe_pairs_from_gt: false,
            segment_lengths: segments::KITTI_LENGTHS.to_vec(),
            short_segment_lengths: segments::SHORT_LENGTHS.to_vec(),
        }
    }
}

/// Everything `sol eval traj --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryReport {
    /// Alignment used.
    pub alignment: Alignment,
    /// ATE RMSE, metres.
    pub ate_rmse_m: f64,
    /// ATE mean, metres.
    pub ate_mean_m: f64,
    /// ATE median, metres.
    pub ate_median_m: f64,
    /// ATE standard deviation, metres.
    pub ate_std_m: f64,
    /// ATE minimum, metres.
    pub ate_min_m: f64,
    /// ATE maximum, metres.
    pub ate_max_m: f64,
    /// Scale of the alignment (1 unless Sim(3)).
    pub scale: f64,
    /// Matched pose pairs.
    pub matched: usize,
    /// Poses in the ground truth file.
    pub gt_poses: usize,
    /// Poses in the estimate file.
    pub est_poses: usize,
    /// Full RPE result (pairs, delta, statistics).
    pub rpe: RpeResult,
    /// RPE translation RMSE, metres.
    pub rpe_trans_rmse_m: f64,
    /// RPE rotation RMSE, degrees.
    pub rpe_rot_rmse_deg: f64,
    /// KITTI t_rel over the requested lengths, percent (`None` if the sequence is too short).
    pub kitti_t_rel_pct: Option<f64>,
    /// KITTI r_rel over the requested lengths, degrees / 100 m.
    pub kitti_r_rel_deg_per_100m: Option<f64>,
    /// Per-length KITTI errors.
    pub segments: SegmentErrors,
    /// Drift over short segments (10/20/50 m by default).
    pub short_segments: SegmentErrors,
}

/// Pairs, aligns and evaluates an estimate against ground truth.
pub fn evaluate_trajectory(
    gt_times: &[f64],
    gt: &[Isometry3<f64>],
    est_times: &[f64],
    est: &[Isometry3<f64>],
    opts: &TrajEvalOptions,
) -> Result<TrajectoryReport, MetricsError> {
    let matches = match opts.association {
        Association::Time { max_diff } => {
            associate::associate_by_time(gt_times, est_times, max_diff)
        }
        Association::Index => associate::associate_by_index(gt_times, est_times),
    };
    if matches.is_empty() {
        return Err(MetricsError::NoMatches);
    }
    let g: Vec<Isometry3<f64>> = matches.iter().map(|&(i, _)| gt[i]).collect();
    let e: Vec<Isometry3<f64>> = matches.iter().map(|&(_, j)| est[j]).collect();
    let (ate, aligned) = ate::ate(&g, &e, opts.alignment)?;
    let rpe = rpe::rpe(&g, &aligned, opts.rpe_delta, opts.rpe_pairs_from_gt)?;
    let segs = segments::segment_errors(&g, &aligned, &opts.segment_lengths)?;
    let short = segments::segment_errors(&g, &aligned, &opts.short_segment_lengths)?;
    Ok(TrajectoryReport {
        alignment: opts.alignment,
        ate_rmse_m: ate.stats.rmse,
        ate_mean_m: ate.stats.mean,
        ate_median_m: ate.stats.median,
        ate_std_m: ate.stats.std,
        ate_min_m: ate.stats.min,
        ate_max_m: ate.stats.max,
        scale: ate.scale,
        matched: ate.matched,
        gt_poses: gt.len(),
        est_poses: est.len(),
        rpe_trans_rmse_m: rpe.trans.rmse,
        rpe_rot_rmse_deg: rpe.rot_deg.rmse,
        rpe,
        kitti_t_rel_pct: segs.t_rel_pct,
        kitti_r_rel_deg_per_100m: segs.r_rel_deg_per_100m,
        segments: segs,
        short_segments: short,
    })
}
