//! Absolute trajectory error after Umeyama alignment (SE(3), Sim(3) or none).

use crate::stats::ErrorStats;
use crate::MetricsError;
use serde::{Deserialize, Serialize};
use sol_geometry::{umeyama, Isometry3, Point3, Sim3};

/// How the estimate is aligned to the ground truth before errors are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Alignment {
    /// No alignment (both trajectories already share a frame).
    None,
    /// Rigid Umeyama alignment (`evo -a`).
    #[default]
    Se3,
    /// Similarity Umeyama alignment with scale (`evo -as`), for monocular estimates.
    Sim3,
}

/// ATE result: statistics of the position errors after alignment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AteResult {
    /// Error statistics in metres (`rmse` is the usual ATE figure).
    pub stats: ErrorStats,
    /// The alignment applied to the estimate (identity for [`Alignment::None`]).
    pub alignment: Sim3,
    /// Scale of the alignment (1 unless Sim(3)).
    pub scale: f64,
    /// Number of matched pose pairs used.
    pub matched: usize,
}

/// Aligns `est` to `gt` (paired element-wise) and returns the alignment.
pub fn align(
    gt: &[Isometry3<f64>],
    est: &[Isometry3<f64>],
    mode: Alignment,
) -> Result<Sim3, MetricsError> {
    let centre = |p: &Isometry3<f64>| Point3::from(p.translation.vector);
    match mode {
        Alignment::None => Ok(Sim3::identity()),
        Alignment::Se3 | Alignment::Sim3 => {
            let src: Vec<_> = est.iter().map(centre).collect();
            let dst: Vec<_> = gt.iter().map(centre).collect();
            Ok(umeyama(&src, &dst, mode == Alignment::Sim3)?)
        }
    }
}

/// ATE of paired poses: `‖p_gt,i − T(p_est,i)‖` for the alignment `T` chosen by `mode`.
/// Returns the result and the aligned estimate.
pub fn ate(
    gt: &[Isometry3<f64>],
    est: &[Isometry3<f64>],
    mode: Alignment,
) -> Result<(AteResult, Vec<Isometry3<f64>>), MetricsError> {
    if gt.len() != est.len() {
        return Err(MetricsError::LengthMismatch {
            gt: gt.len(),
            est: est.len(),
        });
    }
    if gt.is_empty() {
        return Err(MetricsError::NoMatches);
    }
    let t = align(gt, est, mode)?;
    let aligned: Vec<Isometry3<f64>> = est.iter().map(|p| t.transform_pose(p)).collect();
    let mut errors: Vec<f64> = gt
        .iter()
        .zip(&aligned)
        .map(|(g, e)| (g.translation.vector - e.translation.vector).norm())
        .collect();
    let stats = ErrorStats::from_errors(&mut errors);
    Ok((
        AteResult {
            stats,
            alignment: t,
            scale: t.scale,
            matched: gt.len(),
        },
        aligned,
    ))
}
