//! Local bundle adjustment: jointly refine keyframe poses and map points.
//!
//! Levenberg–Marquardt on the plain 2-D reprojection residual with a Huber kernel. Each step
//! eliminates the points with the Schur complement (3×3 blocks, inverted in closed form), solves
//! the reduced pose system densely (Cholesky on a 6m×6m matrix, m = free keyframes — a local
//! window stays small) and back-substitutes the point updates. ORB-SLAM's schedule: a robust
//! pass, then observations with χ² > [`super::CHI2_2D`] (or behind the camera) are dropped and a
//! second pass refines without the kernel. The outlier observations are returned so the caller
//! can erase them from the map.

use super::robust::Huber;
use super::{point_jacobian, pose_jacobian, project, projection_jacobian, CHI2_2D};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix2x3, Matrix2x6, Matrix3, Matrix6x3, Vector2};
use nalgebra::{Vector3, Vector6};
use sol_geometry::PinholeCamera;

/// A keyframe pose in the problem; `fixed` ones anchor the gauge and are not updated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaKeyframe {
    /// World-to-camera pose.
    pub pose_cw: Isometry3<f64>,
    /// Held constant during optimisation.
    pub fixed: bool,
}

/// One observation of point `point` in keyframe `keyframe` (indices into the problem's slices).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaObservation {
    /// Index into the keyframe slice.
    pub keyframe: usize,
    /// Index into the point slice.
    pub point: usize,
    /// Observed (undistorted) keypoint pixel.
    pub pixel: Vector2<f64>,
    /// 1/σ² of the keypoint's pyramid level.
    pub inv_sigma2: f64,
}

/// Parameters of [`local_bundle_adjust`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalBaParams {
    /// LM iterations of the robust first pass (ORB-SLAM: 5).
    pub robust_iterations: usize,
    /// LM iterations after outlier removal (ORB-SLAM: 10).
    pub refine_iterations: usize,
    /// χ² inlier threshold.
    pub chi2: f64,
}

impl Default for LocalBaParams {
    fn default() -> Self {
        Self {
            robust_iterations: 5,
            refine_iterations: 10,
            chi2: CHI2_2D,
        }
    }
}

/// What [`local_bundle_adjust`] did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LocalBaReport {
    /// Indices (into the observation slice) that failed the χ² or depth test at the end.
    pub outliers: Vec<usize>,
    /// Robust cost before optimisation.
    pub initial_cost: f64,
    /// Plain cost of the inliers after optimisation.
    pub final_cost: f64,
    /// LM steps that were accepted.
    pub accepted_steps: usize,
}

/// Refines the non-fixed keyframe poses and all points in place.
///
/// Observations with out-of-range indices are ignored (counted as outliers). Returns an empty
/// report when there is nothing to optimise.
pub fn local_bundle_adjust(
    cam: &PinholeCamera,
    keyframes: &mut [BaKeyframe],
    points: &mut [Vector3<f64>],
    obs: &[BaObservation],
    params: &LocalBaParams,
) -> LocalBaReport {
    let mut active: Vec<bool> = obs
        .iter()
        .map(|o| o.keyframe < keyframes.len() && o.point < points.len())
        .collect();
    let mut report = LocalBaReport::default();
    if obs.is_empty() || points.is_empty() {
        return report;
    }
    let huber = Huber::from_chi2(params.chi2);
    let mut problem = Problem::new(cam, keyframes, points.len(), obs);
    report.initial_cost = problem.cost(keyframes, points, &active, Some(huber));
    report.accepted_steps += problem.run(
        keyframes,
        points,
        &active,
        Some(huber),
        params.robust_iterations,
    );
    // Drop outliers, refine without the kernel.
    for (i, o) in obs.iter().enumerate() {
        if active[i] && chi2_of(cam, keyframes, points, o).is_none_or(|c| c > params.chi2) {
            active[i] = false;
        }
    }
    report.accepted_steps +=
        problem.run(keyframes, points, &active, None, params.refine_iterations);
    for (i, o) in obs.iter().enumerate() {
        let valid = o.keyframe < keyframes.len() && o.point < points.len();
        if !valid || chi2_of(cam, keyframes, points, o).is_none_or(|c| c > params.chi2) {
            report.outliers.push(i);
        }
    }
    let all: Vec<bool> = obs
        .iter()
        .enumerate()
        .map(|(i, _)| !report.outliers.contains(&i))
        .collect();
    report.final_cost = problem.cost(keyframes, points, &all, None);
    report
}

/// χ² of one observation, `None` when the point is behind the camera.
fn chi2_of(
    cam: &PinholeCamera,
    kfs: &[BaKeyframe],
    pts: &[Vector3<f64>],
    o: &BaObservation,
) -> Option<f64> {
    let t = kfs.get(o.keyframe)?.pose_cw;
    let pc = t.rotation * pts.get(o.point)? + t.translation.vector;
    if pc.z <= 1e-6 {
        return None;
    }
    Some((o.pixel - project(cam, &pc)).norm_squared() * o.inv_sigma2)
}

/// Work buffers and the structure of one problem (which keyframes are free, points' observations).
struct Problem<'a> {
    cam: &'a PinholeCamera,
    obs: &'a [BaObservation],
    /// Slot of each keyframe in the reduced system, `None` for fixed ones.
    slot: Vec<Option<usize>>,
    free: usize,
    /// Observation indices per point.
    point_obs: Vec<Vec<usize>>,
    jpose: Vec<Matrix2x6<f64>>,
    jpt: Vec<Matrix2x3<f64>>,
    res: Vec<Vector2<f64>>,
    weight: Vec<f64>,
    lambda: f64,
}

impl<'a> Problem<'a> {
    fn new(
        cam: &'a PinholeCamera,
        kfs: &[BaKeyframe],
        n_points: usize,
        obs: &'a [BaObservation],
    ) -> Self {
        let mut slot = Vec::with_capacity(kfs.len());
        let mut free = 0;
        for k in kfs {
            if k.fixed {
                slot.push(None);
            } else {
                slot.push(Some(free));
                free += 1;
            }
        }
        let mut point_obs = vec![Vec::new(); n_points];
        for (i, o) in obs.iter().enumerate() {
            if o.keyframe < kfs.len() && o.point < n_points {
                point_obs[o.point].push(i);
            }
        }
        let n = obs.len();
        Self {
            cam,
            obs,
            slot,
            free,
            point_obs,
            jpose: vec![Matrix2x6::zeros(); n],
            jpt: vec![Matrix2x3::zeros(); n],
            res: vec![Vector2::zeros(); n],
            weight: vec![0.0; n],
            lambda: 1e-3,
        }
    }

    fn cost(
        &self,
        kfs: &[BaKeyframe],
        pts: &[Vector3<f64>],
        active: &[bool],
        kernel: Option<Huber>,
    ) -> f64 {
        let mut c = 0.0;
        for (o, _) in self.obs.iter().zip(active).filter(|(_, &a)| a) {
            let chi2 = chi2_of(self.cam, kfs, pts, o).unwrap_or(1e4);
            c += kernel.map_or(chi2, |k| k.cost(chi2));
        }
        c
    }

    /// Residuals, Jacobians and IRLS weights at the current estimate.
    fn linearise(
        &mut self,
        kfs: &[BaKeyframe],
        pts: &[Vector3<f64>],
        active: &[bool],
        kernel: Option<Huber>,
    ) {
        for (i, o) in self.obs.iter().enumerate() {
            self.weight[i] = 0.0;
            if !active[i] {
                continue;
            }
            let t = kfs[o.keyframe].pose_cw;
            let pc = t.rotation * pts[o.point] + t.translation.vector;
            if pc.z <= 1e-6 {
                continue;
            }
            let e = o.pixel - project(self.cam, &pc);
            let chi2 = e.norm_squared() * o.inv_sigma2;
            let jp = projection_jacobian(self.cam, &pc);
            self.res[i] = e;
            self.jpose[i] = pose_jacobian(&jp, &pc);
            self.jpt[i] = point_jacobian(&jp, &t.rotation.to_rotation_matrix().into_inner());
            self.weight[i] = o.inv_sigma2 * kernel.map_or(1.0, |k| k.weight(chi2));
        }
    }

    /// Runs up to `iterations` LM steps; returns the number of accepted steps.
    fn run(
        &mut self,
        kfs: &mut [BaKeyframe],
        pts: &mut [Vector3<f64>],
        active: &[bool],
        kernel: Option<Huber>,
        iterations: usize,
    ) -> usize {
        let mut accepted = 0;
        let mut current = self.cost(kfs, pts, active, kernel);
        let mut linearised = false;
        for _ in 0..iterations {
            if !linearised {
                self.linearise(kfs, pts, active, kernel);
                linearised = true;
            }
            let Some((dx, dl)) = self.solve_step() else {
                self.lambda *= 10.0;
                continue;
            };
            let old_k: Vec<Isometry3<f64>> = kfs.iter().map(|k| k.pose_cw).collect();
            let old_p = pts.to_vec();
            for (k, s) in kfs.iter_mut().zip(&self.slot) {
                if let Some(s) = s {
                    let xi = Vector6::from_iterator(dx.rows(6 * s, 6).iter().copied());
                    k.pose_cw = super::compose_left(&xi, &k.pose_cw);
                }
            }
            for (p, d) in pts.iter_mut().zip(&dl) {
                *p += d;
            }
            let c = self.cost(kfs, pts, active, kernel);
            if c < current {
                let small = current - c < 1e-9 * current.max(1e-12);
                current = c;
                self.lambda = (self.lambda / 3.0).max(1e-9);
                accepted += 1;
                linearised = false;
                if small {
                    break;
                }
            } else {
                for (k, o) in kfs.iter_mut().zip(old_k) {
                    k.pose_cw = o;
                }
                pts.copy_from_slice(&old_p);
                self.lambda *= 4.0;
                if self.lambda > 1e8 {
                    break;
                }
            }
        }
        accepted
    }

    /// Builds the damped normal equations, reduces them by the Schur complement on the points,
    /// solves for the pose steps and back-substitutes the point steps.
    fn solve_step(&self) -> Option<(DVector<f64>, Vec<Vector3<f64>>)> {
        let m = self.free;
        let mut s = DMatrix::<f64>::zeros(6 * m, 6 * m);
        let mut rhs = DVector::<f64>::zeros(6 * m);
        // Pose-pose blocks and gradients.
        let mut diag_blocks = vec![nalgebra::Matrix6::<f64>::zeros(); m];
        for (i, o) in self.obs.iter().enumerate() {
            let w = self.weight[i];
            if w == 0.0 {
                continue;
            }
            if let Some(a) = self.slot[o.keyframe] {
                let j = &self.jpose[i];
                diag_blocks[a] += j.transpose() * j * w;
                let g = -(j.transpose() * self.res[i] * w);
                let mut r = rhs.rows_mut(6 * a, 6);
                r += g;
            }
        }
        for (a, blk) in diag_blocks.iter().enumerate() {
            let mut d = *blk;
            for k in 0..6 {
                d[(k, k)] += self.lambda * blk[(k, k)] + 1e-9;
            }
            s.view_mut((6 * a, 6 * a), (6, 6)).copy_from(&d);
        }
        // Eliminate the points.
        let mut hinv = vec![Matrix3::<f64>::zeros(); self.point_obs.len()];
        let mut bl = vec![Vector3::<f64>::zeros(); self.point_obs.len()];
        let mut ys: Vec<(usize, Matrix6x3<f64>)> = Vec::new();
        for (p, list) in self.point_obs.iter().enumerate() {
            let mut hll = Matrix3::<f64>::zeros();
            let mut b = Vector3::<f64>::zeros();
            for &i in list {
                let w = self.weight[i];
                if w == 0.0 {
                    continue;
                }
                hll += self.jpt[i].transpose() * self.jpt[i] * w;
                b -= self.jpt[i].transpose() * self.res[i] * w;
            }
            for k in 0..3 {
                hll[(k, k)] += self.lambda * hll[(k, k)] + 1e-9;
            }
            let Some(inv) = hll.try_inverse() else {
                continue;
            };
            hinv[p] = inv;
            bl[p] = b;
            ys.clear();
            for &i in list {
                let w = self.weight[i];
                if w == 0.0 {
                    continue;
                }
                if let Some(a) = self.slot[self.obs[i].keyframe] {
                    let wi: Matrix6x3<f64> = self.jpose[i].transpose() * self.jpt[i] * w;
                    let y = wi * inv;
                    let mut r = rhs.rows_mut(6 * a, 6);
                    r -= y * b;
                    ys.push((a, y));
                }
            }
            for &(a, y) in &ys {
                for &i in list {
                    let w = self.weight[i];
                    if w == 0.0 {
                        continue;
                    }
                    if let Some(c) = self.slot[self.obs[i].keyframe] {
                        let wj: Matrix6x3<f64> = self.jpose[i].transpose() * self.jpt[i] * w;
                        let mut blk = s.view_mut((6 * a, 6 * c), (6, 6));
                        blk -= y * wj.transpose();
                    }
                }
            }
        }
        let dx = if m > 0 {
            s.cholesky()?.solve(&rhs)
        } else {
            DVector::zeros(0)
        };
        if dx.iter().any(|v| !v.is_finite()) {
            return None;
        }
        // Back-substitute the points.
        let mut dl = vec![Vector3::zeros(); self.point_obs.len()];
        for (p, list) in self.point_obs.iter().enumerate() {
            let mut b = bl[p];
            for &i in list {
                let w = self.weight[i];
                if w == 0.0 {
                    continue;
                }
                if let Some(a) = self.slot[self.obs[i].keyframe] {
                    let wi: Matrix6x3<f64> = self.jpose[i].transpose() * self.jpt[i] * w;
                    let xa = Vector6::from_iterator(dx.rows(6 * a, 6).iter().copied());
                    b -= wi.transpose() * xa;
                }
            }
            dl[p] = hinv[p] * b;
        }
        Some((dx, dl))
    }
}

#[cfg(test)]
mod tests;
