//! Motion-only bundle adjustment: refine one camera pose against fixed map points.
//!
//! Gauss–Newton with Levenberg damping on SE(3) (left perturbation), a Huber kernel, and
//! ORB-SLAM's outlier schedule: `rounds` rounds of `iterations` steps; after each round every
//! observation (outliers included) is re-classified by χ² against [`super::CHI2_2D`], outliers
//! are left out of the next round, and the kernel is dropped in the last rounds.

use super::robust::Huber;
use super::{pose_jacobian, project, projection_jacobian, CHI2_2D};
use nalgebra::{Isometry3, Matrix6, Vector2, Vector3, Vector6};
use sol_geometry::PinholeCamera;

/// One 2-D observation of a fixed 3-D point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseObservation {
    /// Point in world coordinates.
    pub point_world: Vector3<f64>,
    /// Observed (undistorted) keypoint pixel.
    pub pixel: Vector2<f64>,
    /// Information weight 1/σ² of the keypoint's pyramid level (σ = scale^level).
    pub inv_sigma2: f64,
}

/// Parameters of [`optimize_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseOptimParams {
    /// Number of re-classification rounds (ORB-SLAM: 4).
    pub rounds: usize,
    /// Gauss–Newton iterations per round (ORB-SLAM: 10).
    pub iterations: usize,
    /// χ² threshold for inliers.
    pub chi2: f64,
    /// Rounds (from the start) that use the Huber kernel; later rounds are plain least squares.
    pub robust_rounds: usize,
}

impl Default for PoseOptimParams {
    fn default() -> Self {
        Self {
            rounds: 4,
            iterations: 10,
            chi2: CHI2_2D,
            robust_rounds: 2,
        }
    }
}

/// Result of [`optimize_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseOptimReport {
    /// Observations classified inlier after the last round.
    pub inliers: usize,
    /// Final sum of χ² over the inliers.
    pub chi2_sum: f64,
}

/// Refines `pose_cw` (world → camera) in place; `outlier[i]` is set for rejected observations.
///
/// `outlier` must have the same length as `obs`; entries set on input are re-evaluated like the
/// others (an observation is only excluded for the round after it failed the test). Points
/// behind the camera count as outliers. With fewer than 3 usable observations the pose is left
/// unchanged and 0 inliers are reported.
pub fn optimize_pose(
    cam: &PinholeCamera,
    pose_cw: &mut Isometry3<f64>,
    obs: &[PoseObservation],
    outlier: &mut [bool],
    params: &PoseOptimParams,
) -> PoseOptimReport {
    let n = obs.len().min(outlier.len());
    if n < 3 {
        return PoseOptimReport {
            inliers: 0,
            chi2_sum: 0.0,
        };
    }
    let huber = Huber::from_chi2(params.chi2);
    let mut inliers = 0;
    let mut chi2_sum = 0.0;
    for round in 0..params.rounds.max(1) {
        let kernel = (round < params.robust_rounds).then_some(huber);
        gauss_newton(
            cam,
            pose_cw,
            &obs[..n],
            &outlier[..n],
            kernel,
            params.iterations,
        );
        // Re-classify every observation at the new pose.
        inliers = 0;
        chi2_sum = 0.0;
        for (o, out) in obs[..n].iter().zip(outlier[..n].iter_mut()) {
            match chi2_of(cam, pose_cw, o) {
                Some(c) if c <= params.chi2 => {
                    *out = false;
                    inliers += 1;
                    chi2_sum += c;
                }
                _ => *out = true,
            }
        }
        if inliers < 10 {
            break;
        }
    }
    PoseOptimReport { inliers, chi2_sum }
}

/// χ² of one observation at `pose_cw`, `None` when the point is behind the camera.
#[inline]
pub fn chi2_of(cam: &PinholeCamera, pose_cw: &Isometry3<f64>, o: &PoseObservation) -> Option<f64> {
    let pc = pose_cw.rotation * o.point_world + pose_cw.translation.vector;
    if pc.z <= 1e-6 {
        return None;
    }
    let e = o.pixel - project(cam, &pc);
    Some(e.norm_squared() * o.inv_sigma2)
}

/// Robust cost of the current inliers (used to accept or reject a damped step).
fn cost(
    cam: &PinholeCamera,
    pose_cw: &Isometry3<f64>,
    obs: &[PoseObservation],
    outlier: &[bool],
    kernel: Option<Huber>,
) -> f64 {
    let mut c = 0.0;
    for (o, &out) in obs.iter().zip(outlier) {
        if out {
            continue;
        }
        let chi2 = chi2_of(cam, pose_cw, o).unwrap_or(1e6);
        c += kernel.map_or(chi2, |k| k.cost(chi2));
    }
    c
}

/// Damped Gauss–Newton iterations on the inlier set.
fn gauss_newton(
    cam: &PinholeCamera,
    pose_cw: &mut Isometry3<f64>,
    obs: &[PoseObservation],
    outlier: &[bool],
    kernel: Option<Huber>,
    iterations: usize,
) {
    let mut lambda = 1e-4;
    let mut current = cost(cam, pose_cw, obs, outlier, kernel);
    for _ in 0..iterations {
        let mut h = Matrix6::<f64>::zeros();
        let mut b = Vector6::<f64>::zeros();
        for (o, &out) in obs.iter().zip(outlier) {
            if out {
                continue;
            }
            let pc = pose_cw.rotation * o.point_world + pose_cw.translation.vector;
            if pc.z <= 1e-6 {
                continue;
            }
            let e = o.pixel - project(cam, &pc);
            let chi2 = e.norm_squared() * o.inv_sigma2;
            let w = o.inv_sigma2 * kernel.map_or(1.0, |k| k.weight(chi2));
            let j = pose_jacobian(&projection_jacobian(cam, &pc), &pc);
            h += j.transpose() * j * w;
            b -= j.transpose() * e * w;
        }
        let mut accepted = false;
        for _ in 0..6 {
            let mut hd = h;
            for k in 0..6 {
                hd[(k, k)] += lambda * (h[(k, k)] + 1e-9);
            }
            let Some(chol) = hd.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let dx = chol.solve(&b);
            let candidate = super::compose_left(&dx, pose_cw);
            let c = cost(cam, &candidate, obs, outlier, kernel);
            if c <= current {
                *pose_cw = candidate;
                // Converged when the step no longer changes the cost (relative 1e-10) or the
                // pose (1e-10). Stopping earlier (1e-6 / 1e-8) saved ~1 ms of pose time but
                // moved 7-Scenes RGB-D stride 6 from 4.55 to 11.24 cm ATE (a less converged
                // motion-model pose passed local-map tracking with half the inliers).
                let converged = (current - c) <= 1e-10 * current.max(1e-12) || dx.norm() < 1e-10;
                current = c;
                lambda = (lambda * 0.3).max(1e-7);
                accepted = true;
                if converged {
                    return;
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};
    use sol_geometry::se3;

    fn cam() -> PinholeCamera {
        PinholeCamera::new(525.0, 525.0, 319.5, 239.5, 640, 480).unwrap()
    }

    /// Points in front of a camera at `truth`, observed with pixel noise `sigma`.
    fn scene(truth: &Isometry3<f64>, n: usize, sigma: f64, seed: u64) -> Vec<PoseObservation> {
        let cam = cam();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma.max(1e-12)).unwrap();
        let inv = truth.inverse();
        let mut out = Vec::new();
        while out.len() < n {
            let u = rng.random_range(0.0..640.0);
            let v = rng.random_range(0.0..480.0);
            let z = rng.random_range(1.0..5.0);
            let pc = cam.unproject(u, v, z);
            let pw = inv * pc;
            let level = rng.random_range(0..4);
            let s2 = 1.2f64.powi(2 * level);
            let pixel = Vector2::new(u, v)
                + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)) * s2.sqrt();
            out.push(PoseObservation {
                point_world: pw.coords,
                pixel,
                inv_sigma2: 1.0 / s2,
            });
        }
        out
    }

    fn truth() -> Isometry3<f64> {
        se3::exp(&Vector6::new(0.2, -0.1, 0.3, 0.05, -0.08, 0.02))
    }

    #[test]
    fn recovers_pose_from_noisy_observations_with_outliers() {
        let truth = truth();
        let mut obs = scene(&truth, 300, 1.0, 7);
        // 20 % gross outliers.
        let mut rng = rand::rngs::StdRng::seed_from_u64(99);
        for o in obs.iter_mut().step_by(5) {
            o.pixel += Vector2::new(rng.random_range(-80.0..80.0), rng.random_range(-80.0..80.0));
        }
        let mut pose = se3::exp(&Vector6::new(0.05, 0.05, -0.05, 0.02, 0.01, -0.02)) * truth;
        let mut outlier = vec![false; obs.len()];
        let rep = optimize_pose(&cam(), &mut pose, &obs, &mut outlier, &Default::default());
        let err = se3::log(&(pose * truth.inverse()));
        assert!(
            err.fixed_rows::<3>(0).norm() < 0.01,
            "translation error {err}"
        );
        assert!(
            err.fixed_rows::<3>(3).norm() < 0.002,
            "rotation error {err}"
        );
        let flagged = outlier.iter().step_by(5).filter(|&&o| o).count();
        assert!(
            flagged >= 55,
            "only {flagged} of 60 gross outliers rejected"
        );
        assert!(
            rep.inliers >= 220 && rep.inliers <= 245,
            "inliers {}",
            rep.inliers
        );
    }

    #[test]
    fn depth_scale_error_scales_translation_only() {
        // Map built from depth scaled ×1.3 about the reference camera (world origin): the
        // plain 2-D residual is still zero at the pose whose translation is ×1.3.
        let truth = truth();
        let mut obs = scene(&truth, 200, 0.0, 3);
        for o in &mut obs {
            o.point_world *= 1.3;
        }
        let mut pose = Isometry3::identity();
        let mut outlier = vec![false; obs.len()];
        let rep = optimize_pose(&cam(), &mut pose, &obs, &mut outlier, &Default::default());
        assert_eq!(rep.inliers, 200);
        assert!(rep.chi2_sum < 1e-6, "chi2 {}", rep.chi2_sum);
        let dt = pose.translation.vector - truth.translation.vector * 1.3;
        assert!(dt.norm() < 1e-6, "translation {dt}");
        assert!(pose.rotation.angle_to(&truth.rotation) < 1e-8);
    }

    #[test]
    fn too_few_observations_leave_pose_unchanged() {
        let truth = truth();
        let obs = scene(&truth, 2, 0.0, 1);
        let mut pose = Isometry3::identity();
        let mut outlier = vec![false; 2];
        let rep = optimize_pose(&cam(), &mut pose, &obs, &mut outlier, &Default::default());
        assert_eq!(rep.inliers, 0);
        assert_eq!(pose, Isometry3::identity());
    }
}
