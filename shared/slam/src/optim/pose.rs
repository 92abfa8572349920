//! Motion-only bundle adjustment: refine one camera pose against fixed map points.
//!
//! Gauss–Newton with Levenberg damping on SE(3) (left perturbation), a Huber kernel, and
//! ORB-SLAM's outlier schedule: `rounds` rounds of `iterations` steps; after each round every
//! observation (outliers included) is re-classified by χ² against [`super::CHI2_2D`], outliers
//! are left out of the next round, and the kernel is dropped in the last rounds.
//!
//! With a virtual baseline (`PoseOptimParams::bf` > 0) an observation whose keypoint has a
//! measured depth `d` also constrains the point's depth, as ORB-SLAM's RGB-D mode does
//! (`EdgeStereoSE3ProjectXYZOnlyPose`): a third residual on the virtual right-image coordinate
//! `u_R = u − bf/d` against `u − bf/z`, information `I₃/σ²` of the keypoint's level, χ²
//! threshold [`super::CHI2_3D`]. In disparity units a fixed pixel σ is a depth σ that grows as
//! `z²/bf`, so far points pull on depth ever less.

use super::robust::Huber;
use super::{pose_jacobian, project, projection_jacobian, CHI2_2D, CHI2_3D};
use nalgebra::{Isometry3, Matrix6, RowVector3, RowVector6, Vector2, Vector3, Vector6};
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
    /// Measured depth of the keypoint in map units (0 = none): with `PoseOptimParams::bf` > 0
    /// it adds the virtual right-camera residual (see the module doc).
    pub depth: f64,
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
    /// fx × virtual baseline (pixels × map units) of the depth residual; 0 = 2-D residuals only.
    pub bf: f64,
    /// χ² threshold of observations with the depth residual (three degrees of freedom).
    pub chi2_depth: f64,
}

impl Default for PoseOptimParams {
    fn default() -> Self {
        Self {
            rounds: 4,
            iterations: 10,
            chi2: CHI2_2D,
            robust_rounds: 2,
            bf: 0.0,
            chi2_depth: CHI2_3D,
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
    let huber = Kernels {
        mono: Huber::from_chi2(params.chi2),
        depth: Huber::from_chi2(params.chi2_depth),
    };
    let mut inliers = 0;
    let mut chi2_sum = 0.0;
    for round in 0..params.rounds.max(1) {
        let kernel = (round < params.robust_rounds).then_some(huber);
        gauss_newton(cam, pose_cw, &obs[..n], &outlier[..n], kernel, params);
        // Re-classify every observation at the new pose.
        inliers = 0;
        chi2_sum = 0.0;
        for (o, out) in obs[..n].iter().zip(outlier[..n].iter_mut()) {
            match residual(cam, pose_cw, o, params.bf) {
                Some(r) if r.chi2 <= r.threshold(params) => {
                    *out = false;
                    inliers += 1;
                    chi2_sum += r.chi2;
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

/// The Huber kernels of 2-D and of depth (3-D) observations.
#[derive(Debug, Clone, Copy)]
struct Kernels {
    mono: Huber,
    depth: Huber,
}

impl Kernels {
    fn of(&self, r: &Residual) -> Huber {
        if r.has_depth {
            self.depth
        } else {
            self.mono
        }
    }
}

/// One observation's residual at a pose.
struct Residual {
    /// Point in the camera.
    pc: Vector3<f64>,
    /// `pixel − π(pc)`.
    e: Vector2<f64>,
    /// Virtual right-image residual `(u − bf/d) − (u(pc) − bf/z)` (0 without depth).
    e_right: f64,
    /// Whether the depth residual is part of this observation.
    has_depth: bool,
    /// χ² = (|e|² + e_right²)/σ².
    chi2: f64,
}

impl Residual {
    fn threshold(&self, params: &PoseOptimParams) -> f64 {
        if self.has_depth {
            params.chi2_depth
        } else {
            params.chi2
        }
    }
}

/// Residual of `o` at `pose_cw` with virtual baseline `bf`, `None` behind the camera.
#[inline]
fn residual(
    cam: &PinholeCamera,
    pose_cw: &Isometry3<f64>,
    o: &PoseObservation,
    bf: f64,
) -> Option<Residual> {
    let pc = pose_cw.rotation * o.point_world + pose_cw.translation.vector;
    if pc.z <= 1e-6 {
        return None;
    }
    let e = o.pixel - project(cam, &pc);
    let has_depth = bf > 0.0 && o.depth > 0.0;
    let e_right = if has_depth {
        e.x - bf / o.depth + bf / pc.z
    } else {
        0.0
    };
    Some(Residual {
        pc,
        e,
        e_right,
        has_depth,
        chi2: (e.norm_squared() + e_right * e_right) * o.inv_sigma2,
    })
}

/// Robust cost of the current inliers (used to accept or reject a damped step).
fn cost(
    cam: &PinholeCamera,
    pose_cw: &Isometry3<f64>,
    obs: &[PoseObservation],
    outlier: &[bool],
    kernel: Option<Kernels>,
    bf: f64,
) -> f64 {
    let mut c = 0.0;
    for (o, &out) in obs.iter().zip(outlier) {
        if out {
            continue;
        }
        c += match residual(cam, pose_cw, o, bf) {
            Some(r) => kernel.map_or(r.chi2, |k| k.of(&r).cost(r.chi2)),
            None => 1e6,
        };
    }
    c
}

/// Damped Gauss–Newton iterations on the inlier set.
fn gauss_newton(
    cam: &PinholeCamera,
    pose_cw: &mut Isometry3<f64>,
    obs: &[PoseObservation],
    outlier: &[bool],
    kernel: Option<Kernels>,
    params: &PoseOptimParams,
) {
    let bf = params.bf;
    let mut lambda = 1e-4;
    let mut current = cost(cam, pose_cw, obs, outlier, kernel, bf);
    for _ in 0..params.iterations {
        let mut h = Matrix6::<f64>::zeros();
        let mut b = Vector6::<f64>::zeros();
        for (o, &out) in obs.iter().zip(outlier) {
            if out {
                continue;
            }
            let Some(r) = residual(cam, pose_cw, o, bf) else {
                continue;
            };
            let w = o.inv_sigma2 * kernel.map_or(1.0, |k| k.of(&r).weight(r.chi2));
            let jp = projection_jacobian(cam, &r.pc);
            let j = pose_jacobian(&jp, &r.pc);
            h += j.transpose() * j * w;
            b -= j.transpose() * r.e * w;
            if r.has_depth {
                // u_R(pc) = u(pc) − bf/z: the u row of the projection Jacobian plus bf/z² in z.
                let iz = 1.0 / r.pc.z;
                let jr = RowVector3::new(jp[(0, 0)], jp[(0, 1)], jp[(0, 2)] + bf * iz * iz);
                let jd = right_pose_jacobian(&jr, &r.pc);
                h += jd.transpose() * jd * w;
                b -= jd.transpose() * r.e_right * w;
            }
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
            let c = cost(cam, &candidate, obs, outlier, kernel, bf);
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

/// Jacobian of the right-image residual `e_R = u_R,obs − u_R(exp(ξ)·P_c)` with respect to the
/// twist ξ = (ρ, φ), given `jr = ∂u_R/∂P_c` (as [`pose_jacobian`] for one row).
#[inline]
fn right_pose_jacobian(jr: &RowVector3<f64>, pc: &Vector3<f64>) -> RowVector6<f64> {
    let d_rot = jr * sol_geometry::se3::hat(pc);
    RowVector6::new(-jr[0], -jr[1], -jr[2], d_rot[0], d_rot[1], d_rot[2])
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
                depth: 0.0,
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

    /// Error along the optical axis (m) of the pose from `n` points in a narrow cone (60×60 px
    /// about the centre, 0.8–1.5 m deep, pixel noise `sigma`) that carry their true depth, with
    /// virtual baseline `bf` (0 = 2-D only).
    fn forward_error(n: usize, sigma: f64, seed: u64, bf: f64) -> f64 {
        let cam = cam();
        let truth = truth();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma).unwrap();
        let inv = truth.inverse();
        let obs: Vec<PoseObservation> = (0..n)
            .map(|_| {
                let (u, v) = (
                    rng.random_range(290.0..350.0),
                    rng.random_range(210.0..270.0),
                );
                let z = rng.random_range(0.8..1.5);
                PoseObservation {
                    point_world: (inv * cam.unproject(u, v, z)).coords,
                    pixel: Vector2::new(u + noise.sample(&mut rng), v + noise.sample(&mut rng)),
                    inv_sigma2: 1.0,
                    depth: z,
                }
            })
            .collect();
        let mut pose = se3::exp(&Vector6::new(0.02, -0.02, 0.1, 0.0, 0.0, 0.0)) * truth;
        let mut outlier = vec![false; n];
        let params = PoseOptimParams {
            bf,
            ..Default::default()
        };
        optimize_pose(&cam, &mut pose, &obs, &mut outlier, &params);
        // Camera centre error along the true optical axis.
        let dc = pose.inverse().translation.vector - inv.translation.vector;
        (inv.rotation * Vector3::z()).dot(&dc).abs()
    }

    #[test]
    fn measured_depth_fixes_the_forward_translation_of_a_narrow_view() {
        // In a narrow cone moving along the axis is nearly invisible to the 2-D residual (it
        // only changes the small perspective spread); the depth residual measures it directly.
        // Near points: its depth σ is z²/bf per pixel (2.4 cm at 1 m, 21 cm at 3 m).
        let (mut mono, mut depth) = (0.0, 0.0);
        for seed in 0..8 {
            mono += forward_error(40, 1.0, seed, 0.0);
            depth += forward_error(40, 1.0, seed, 525.0 * 0.08);
        }
        // Measured: 0.035 vs 0.063 m summed over the seeds; equal if the depth term is ignored.
        assert!(
            depth < 0.7 * mono,
            "with depth {depth} m, 2-D only {mono} m"
        );
    }

    #[test]
    fn wrong_depth_is_an_outlier_and_zero_depth_is_2d() {
        let truth = truth();
        let mut obs = scene(&truth, 100, 0.0, 5);
        for o in &mut obs {
            o.depth = (truth * nalgebra::Point3::from(o.point_world)).z;
        }
        // Right pixel, depth twice the truth: ≥ bf/(2·5 m) ≈ 4.2 px off in u_R at level 0.
        obs[0].depth *= 2.0;
        obs[0].inv_sigma2 = 1.0;
        obs[1].depth = 0.0; // no depth: judged by the 2-D residual alone
        let mut pose = truth;
        let mut outlier = vec![false; obs.len()];
        let params = PoseOptimParams {
            bf: 525.0 * 0.08,
            ..Default::default()
        };
        let rep = optimize_pose(&cam(), &mut pose, &obs, &mut outlier, &params);
        assert!(
            outlier[0],
            "a depth 100 % off must fail the 3-DoF chi2 test"
        );
        assert!(!outlier[1]);
        assert_eq!(rep.inliers, 99);
        // bf = 0: the same wrong depth is ignored.
        let mut outlier = vec![false; obs.len()];
        let rep = optimize_pose(&cam(), &mut pose, &obs, &mut outlier, &Default::default());
        assert_eq!(rep.inliers, 100);
    }

    #[test]
    fn right_image_jacobian_matches_finite_differences() {
        let cam = cam();
        let bf = 40.0;
        let t = se3::exp(&Vector6::new(0.1, -0.2, 0.05, 0.02, -0.1, 0.03));
        let o = PoseObservation {
            point_world: Vector3::new(0.3, -0.4, 3.0),
            pixel: Vector2::new(300.0, 250.0),
            inv_sigma2: 1.0,
            depth: 2.5,
        };
        let e_r = |t: &Isometry3<f64>| residual(&cam, t, &o, bf).unwrap().e_right;
        let pc = t.rotation * o.point_world + t.translation.vector;
        let jp = projection_jacobian(&cam, &pc);
        let jr = RowVector3::new(jp[(0, 0)], jp[(0, 1)], jp[(0, 2)] + bf / (pc.z * pc.z));
        let j = right_pose_jacobian(&jr, &pc);
        let h = 1e-6;
        for k in 0..6 {
            let mut xi = Vector6::zeros();
            xi[k] = h;
            let num = (e_r(&(se3::exp(&xi) * t)) - e_r(&(se3::exp(&-xi) * t))) / (2.0 * h);
            assert!((num - j[k]).abs() < 1e-4, "column {k}: {num} vs {}", j[k]);
        }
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
