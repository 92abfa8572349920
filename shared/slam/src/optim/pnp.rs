//! RANSAC PnP: a camera pose from 2-D/3-D correspondences with outliers, without a prior.
//!
//! Hypotheses come from [`epnp`] on random minimal samples (a seeded, deterministic
//! generator: the same input gives the same pose bit for bit); a correspondence is an inlier
//! when its squared reprojection error, weighted by its pyramid level's `1/σ²`, is within
//! `chi2` (ORB-SLAM's `5.991·σ²`, i.e. 2.45 px at level 0 and × 1.2 per level). The number of
//! iterations adapts to the inlier ratio found so far (`confidence`). The best hypothesis is
//! re-estimated by EPnP on all its inliers and then refined by the motion-only BA
//! ([`optimize_pose`]), which re-classifies every correspondence. A pose on fewer than
//! `min_inliers` inliers is refused.

use super::epnp::{epnp, EpnpScratch};
use super::pose::{chi2_of, optimize_pose, PoseObservation, PoseOptimParams};
use super::{project, CHI2_2D};
use crate::rng::SplitMix64;
use nalgebra::{Isometry3, Vector2, Vector3};
use sol_geometry::PinholeCamera;

/// Parameters of [`solve_pnp_ransac`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PnpParams {
    /// Largest number of RANSAC iterations (ORB-SLAM2's PnP solver: 300).
    pub max_iterations: usize,
    /// Probability of drawing at least one all-inlier sample, for the adaptive stop.
    pub confidence: f64,
    /// Correspondences per hypothesis (≥ 5: the EPnP here has no four-null-vector case, so
    /// four points give only an approximate pose).
    pub sample_size: usize,
    /// χ² inlier threshold on the σ-weighted squared pixel error.
    pub chi2: f64,
    /// Fewest inliers for an accepted pose (after refinement).
    pub min_inliers: usize,
    /// Seed of the sample generator.
    pub seed: u64,
}

impl Default for PnpParams {
    fn default() -> Self {
        Self {
            max_iterations: 300,
            confidence: 0.99,
            sample_size: 5,
            chi2: CHI2_2D,
            min_inliers: 15,
            seed: 0x005e_ed0f_5017,
        }
    }
}

/// An accepted PnP pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PnpResult {
    /// World-to-camera pose after refinement.
    pub pose_cw: Isometry3<f64>,
    /// Inliers after refinement.
    pub inliers: usize,
    /// RANSAC iterations run.
    pub iterations: usize,
    /// Reprojection RMSE of the inliers, level-0 pixels.
    pub rmse_px: f64,
}

/// Reusable buffers of [`solve_pnp_ransac`] (keep one per caller).
#[derive(Debug, Clone, Default)]
pub struct PnpScratch {
    epnp: EpnpScratch,
    normalized: Vec<Vector2<f64>>,
    order: Vec<usize>,
    sample_world: Vec<Vector3<f64>>,
    sample_norm: Vec<Vector2<f64>>,
    best: Vec<bool>,
}

/// Estimates `T_cw` from `obs` by RANSAC + refinement. On success `outlier[i]` flags the
/// rejected correspondences (`outlier.len()` must equal `obs.len()`); `None` when no pose
/// reaches `min_inliers`.
pub fn solve_pnp_ransac(
    cam: &PinholeCamera,
    obs: &[PoseObservation],
    params: &PnpParams,
    scratch: &mut PnpScratch,
    outlier: &mut [bool],
) -> Option<PnpResult> {
    let n = obs.len().min(outlier.len());
    let s = params.sample_size.max(5);
    if n < s.max(params.min_inliers).max(6) {
        return None;
    }
    let obs = &obs[..n];
    scratch.normalized.clear();
    scratch.normalized.extend(
        obs.iter()
            .map(|o| Vector2::new((o.pixel.x - cam.cx) / cam.fx, (o.pixel.y - cam.cy) / cam.fy)),
    );
    scratch.order.clear();
    scratch.order.extend(0..n);
    let (count, mut pose, it) = best_hypothesis(cam, obs, params, s, scratch)?;
    if count < params.min_inliers {
        return None;
    }
    mark_inliers(cam, &pose, obs, params.chi2, &mut scratch.best);
    // EPnP on all inliers, kept when it explains at least as many correspondences.
    scratch.sample_world.clear();
    scratch.sample_norm.clear();
    for (i, _) in scratch.best.iter().enumerate().filter(|(_, &b)| b) {
        scratch.sample_world.push(obs[i].point_world);
        scratch.sample_norm.push(scratch.normalized[i]);
    }
    if let Some(all) = epnp(
        &scratch.sample_world,
        &scratch.sample_norm,
        &mut scratch.epnp,
    ) {
        if score(cam, &all, obs, params.chi2).0 >= count {
            pose = all;
        }
    }
    for (o, b) in outlier[..n].iter_mut().zip(&scratch.best) {
        *o = !b;
    }
    let optim = PoseOptimParams {
        chi2: params.chi2,
        ..Default::default()
    };
    let report = optimize_pose(cam, &mut pose, obs, &mut outlier[..n], &optim);
    if report.inliers < params.min_inliers {
        return None;
    }
    Some(PnpResult {
        pose_cw: pose,
        inliers: report.inliers,
        iterations: it,
        rmse_px: reprojection_rmse(cam, &pose, obs, &outlier[..n]),
    })
}

/// The RANSAC loop: EPnP on random samples of size `s`, scored by inlier count (then χ² sum).
/// Returns the best hypothesis' inlier count, pose and the iterations run.
fn best_hypothesis(
    cam: &PinholeCamera,
    obs: &[PoseObservation],
    params: &PnpParams,
    s: usize,
    scratch: &mut PnpScratch,
) -> Option<(usize, Isometry3<f64>, usize)> {
    let n = obs.len();
    let mut rng = SplitMix64(params.seed ^ (n as u64).wrapping_mul(0x2545_f491_4f6c_dd1d));
    let mut best: Option<(usize, f64, Isometry3<f64>)> = None;
    let mut needed = params.max_iterations;
    let mut it = 0;
    while it < needed.min(params.max_iterations) {
        it += 1;
        // Partial Fisher–Yates: the first `s` entries of `order` become the sample.
        scratch.sample_world.clear();
        scratch.sample_norm.clear();
        for k in 0..s {
            let j = k + rng.below(n - k);
            scratch.order.swap(k, j);
            let i = scratch.order[k];
            scratch.sample_world.push(obs[i].point_world);
            scratch.sample_norm.push(scratch.normalized[i]);
        }
        let Some(pose) = epnp(
            &scratch.sample_world,
            &scratch.sample_norm,
            &mut scratch.epnp,
        ) else {
            continue;
        };
        let (count, chi2) = score(cam, &pose, obs, params.chi2);
        if best
            .as_ref()
            .is_none_or(|b| count > b.0 || (count == b.0 && chi2 < b.1))
        {
            best = Some((count, chi2, pose));
            let w = count as f64 / n as f64;
            needed = adaptive_iterations(w, s, params.confidence);
        }
    }
    best.map(|(count, _, pose)| (count, pose, it))
}

/// Iterations needed to draw one all-inlier sample of size `s` with probability `confidence`
/// when a fraction `w` of the correspondences are inliers.
fn adaptive_iterations(w: f64, s: usize, confidence: f64) -> usize {
    let p_good = w.clamp(0.0, 1.0).powi(s as i32);
    if p_good >= 1.0 - 1e-12 {
        return 1;
    }
    if p_good <= 1e-12 {
        return usize::MAX;
    }
    let k = (1.0 - confidence.clamp(0.0, 1.0 - 1e-12)).ln() / (1.0 - p_good).ln();
    k.ceil().max(1.0) as usize
}

/// Inlier count and their χ² sum at `pose`.
fn score(
    cam: &PinholeCamera,
    pose: &Isometry3<f64>,
    obs: &[PoseObservation],
    chi2: f64,
) -> (usize, f64) {
    let mut count = 0;
    let mut sum = 0.0;
    for o in obs {
        if let Some(c) = chi2_of(cam, pose, o).filter(|&c| c <= chi2) {
            count += 1;
            sum += c;
        }
    }
    (count, sum)
}

/// `inlier[i]` = correspondence `i` passes the χ² test at `pose`.
fn mark_inliers(
    cam: &PinholeCamera,
    pose: &Isometry3<f64>,
    obs: &[PoseObservation],
    chi2: f64,
    inlier: &mut Vec<bool>,
) {
    inlier.clear();
    inlier.extend(
        obs.iter()
            .map(|o| chi2_of(cam, pose, o).is_some_and(|c| c <= chi2)),
    );
}

/// Root-mean-square reprojection error (level-0 pixels) of the correspondences not flagged in
/// `outlier`; 0 when there are none.
pub fn reprojection_rmse(
    cam: &PinholeCamera,
    pose: &Isometry3<f64>,
    obs: &[PoseObservation],
    outlier: &[bool],
) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (o, &out) in obs.iter().zip(outlier) {
        let pc = pose.rotation * o.point_world + pose.translation.vector;
        if out || pc.z <= 1e-6 {
            continue;
        }
        sum += (o.pixel - project(cam, &pc)).norm_squared();
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}

#[cfg(test)]
mod tests;
