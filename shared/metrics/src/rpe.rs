//! Relative pose error over a fixed frame or path-length delta (`evo_rpe` semantics).

use crate::stats::ErrorStats;
use crate::MetricsError;
use serde::{Deserialize, Serialize};
use sol_geometry::Isometry3;

/// Spacing of the pose pairs compared.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "unit", content = "value")]
pub enum RpeDelta {
    /// Pairs `(i, i + d)` on the grid `0, d, 2d, …` (evo `--delta d --delta_unit f`).
    Frames(usize),
    /// Consecutive pairs whose travelled path first reaches `d` metres (evo `--delta_unit m`).
    Metres(f64),
}

/// RPE result: translation (m) and rotation (deg) error statistics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RpeResult {
    /// Translation part `‖t(E)‖`, metres.
    pub trans: ErrorStats,
    /// Rotation angle of `E`, degrees.
    pub rot_deg: ErrorStats,
    /// Number of pose pairs.
    pub pairs: usize,
    /// The delta used.
    pub delta: RpeDelta,
}

/// Index pairs for `delta`, taken on `poses` (evo picks them on the estimate by default).
pub fn pairs(poses: &[Isometry3<f64>], delta: RpeDelta) -> Vec<(usize, usize)> {
    match delta {
        RpeDelta::Frames(d) => {
            let d = d.max(1);
            let ids: Vec<usize> = (0..poses.len()).step_by(d).collect();
            ids.windows(2).map(|w| (w[0], w[1])).collect()
        }
        RpeDelta::Metres(d) => {
            let mut ids: Vec<usize> = Vec::new();
            if poses.is_empty() {
                return Vec::new();
            }
            ids.push(0);
            let mut path = 0.0;
            for i in 1..poses.len() {
                path += (poses[i].translation.vector - poses[i - 1].translation.vector).norm();
                if path >= d {
                    ids.push(i);
                    path = 0.0;
                }
            }
            ids.windows(2).map(|w| (w[0], w[1])).collect()
        }
    }
}

/// RPE of paired poses: `E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)` over the pairs of `delta`, chosen on
/// the ground truth when `pairs_from_gt`, else on the estimate (evo's default).
pub fn rpe(
    gt: &[Isometry3<f64>],
    est: &[Isometry3<f64>],
    delta: RpeDelta,
    pairs_from_gt: bool,
) -> Result<RpeResult, MetricsError> {
    if gt.len() != est.len() {
        return Err(MetricsError::LengthMismatch {
            gt: gt.len(),
            est: est.len(),
        });
    }
    let ids = pairs(if pairs_from_gt { gt } else { est }, delta);
    if ids.is_empty() {
        return Err(MetricsError::NoPairs {
            what: format!("RPE delta {delta:?} over {} poses", gt.len()),
        });
    }
    let mut t = Vec::with_capacity(ids.len());
    let mut r = Vec::with_capacity(ids.len());
    for &(i, j) in &ids {
        let q_rel = gt[i].inverse() * gt[j];
        let p_rel = est[i].inverse() * est[j];
        let e = q_rel.inverse() * p_rel;
        t.push(e.translation.vector.norm());
        r.push(rotation_angle(&e.rotation).to_degrees());
    }
    Ok(RpeResult {
        trans: ErrorStats::from_errors(&mut t),
        rot_deg: ErrorStats::from_errors(&mut r),
        pairs: ids.len(),
        delta,
    })
}

/// Rotation angle in [0, π] computed as `2·atan2(‖v‖, |w|)`, accurate also for tiny angles
/// (where `2·acos(w)` loses half the digits).
pub fn rotation_angle(q: &sol_geometry::UnitQuaternion<f64>) -> f64 {
    let v = q.imag().norm();
    2.0 * v.atan2(q.w.abs())
}
