//! EPnP (Lepetit, Moreno-Noguer, Fua, IJCV 2009): a camera pose from n ≥ 4 2-D/3-D
//! correspondences in O(n).
//!
//! Every world point is written as a barycentric combination of four control points (the
//! centroid and the principal axes of the points); the control points in the camera frame are
//! a combination of the null-space vectors of a 12 × 12 matrix, whose weights (betas) come from
//! the control points' pairwise distances: first linear approximations with 1, 2 and 3
//! null-space vectors, then Gauss–Newton on all four betas. The pose is the rigid alignment of
//! the world points to the camera points; of the candidates, the one with the smallest
//! reprojection error on the given points is returned. Exact (noise-free) from 5 points; 4
//! points have a four-dimensional null space, which this implementation only approximates.

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion,
    Vector2, Vector3, Vector4,
};

/// 12 × 12 matrix of the EPnP system.
type Mat12 = SMatrix<f64, 12, 12>;

/// Pairs of control points, in the order of the distance constraints.
const PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

/// Gauss–Newton iterations on the betas (EPnP: 5).
const BETA_ITERATIONS: usize = 5;

/// Scratch buffers of [`epnp`] (barycentric coordinates, camera points), reused across calls.
#[derive(Debug, Clone, Default)]
pub struct EpnpScratch {
    alphas: Vec<Vector4<f64>>,
    camera_points: Vec<Vector3<f64>>,
}

/// World-to-camera pose of a camera observing `world[i]` at normalised image coordinates
/// `normalized[i]` (`((u − cx)/fx, (v − cy)/fy)`); `None` for fewer than 4 points or a
/// degenerate configuration.
pub fn epnp(
    world: &[Vector3<f64>],
    normalized: &[Vector2<f64>],
    scratch: &mut EpnpScratch,
) -> Option<Isometry3<f64>> {
    let n = world.len().min(normalized.len());
    if n < 4 {
        return None;
    }
    let (world, normalized) = (&world[..n], &normalized[..n]);
    let controls = control_points(world)?;
    barycentric(world, &controls, &mut scratch.alphas)?;
    let mtm = system_matrix(&scratch.alphas, normalized);
    let eig = mtm.symmetric_eigen();
    let mut order = [0usize; 12];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i;
    }
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let null: [SVector<f64, 12>; 4] =
        std::array::from_fn(|k| eig.eigenvectors.column(order[k]).into_owned());
    let rho: [f64; 6] = PAIRS.map(|(i, j)| (controls[i] - controls[j]).norm_squared());
    // Differences of the null-space vectors per control-point pair: d[pair][k].
    let diffs: [[Vector3<f64>; 4]; 6] =
        PAIRS.map(|(i, j)| std::array::from_fn(|k| control(&null[k], i) - control(&null[k], j)));
    let mut best: Option<(f64, Isometry3<f64>)> = None;
    for init in [
        betas_n1(&diffs, &rho),
        betas_n2(&diffs, &rho),
        betas_n3(&diffs, &rho),
    ] {
        let Some(mut betas) = init else {
            continue;
        };
        refine_betas(&diffs, &rho, &mut betas);
        let Some(pose) = pose_from_betas(&null, &betas, world, scratch) else {
            continue;
        };
        let err = reprojection_error(&pose, world, normalized);
        if err.is_finite() && best.as_ref().is_none_or(|b| err < b.0) {
            best = Some((err, pose));
        }
    }
    best.map(|b| b.1)
}

/// Control point `j` (0..4) of a 12-vector.
#[inline]
fn control(v: &SVector<f64, 12>, j: usize) -> Vector3<f64> {
    Vector3::new(v[3 * j], v[3 * j + 1], v[3 * j + 2])
}

/// The centroid and the centroid plus each principal axis scaled by its standard deviation.
fn control_points(world: &[Vector3<f64>]) -> Option<[Vector3<f64>; 4]> {
    let n = world.len() as f64;
    let c0 = world.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in world {
        let d = p - c0;
        cov += d * d.transpose();
    }
    let eig = (cov / n).symmetric_eigen();
    let largest = eig.eigenvalues.max();
    if !(largest.is_finite() && largest > 1e-18) {
        return None;
    }
    // A planar (or nearly planar) set keeps a small third axis so the barycentric system stays
    // invertible; the distance constraints fix the camera points all the same.
    let floor = largest * 1e-6;
    let mut c = [c0; 4];
    for k in 0..3 {
        let s = eig.eigenvalues[k].max(floor).sqrt();
        c[k + 1] = c0 + eig.eigenvectors.column(k).into_owned() * s;
    }
    Some(c)
}

/// Barycentric coordinates (a0..a3, summing to 1) of every world point.
fn barycentric(
    world: &[Vector3<f64>],
    c: &[Vector3<f64>; 4],
    out: &mut Vec<Vector4<f64>>,
) -> Option<()> {
    let basis = Matrix3::from_columns(&[c[1] - c[0], c[2] - c[0], c[3] - c[0]]);
    let inv = basis.try_inverse()?;
    out.clear();
    out.extend(world.iter().map(|p| {
        let a = inv * (p - c[0]);
        Vector4::new(1.0 - a.x - a.y - a.z, a.x, a.y, a.z)
    }));
    Some(())
}

/// `Mᵀ M` of the 2n × 12 EPnP system (two rows per point), accumulated without forming `M`.
fn system_matrix(alphas: &[Vector4<f64>], normalized: &[Vector2<f64>]) -> Mat12 {
    let mut mtm = Mat12::zeros();
    for (a, uv) in alphas.iter().zip(normalized) {
        let mut r1 = SVector::<f64, 12>::zeros();
        let mut r2 = SVector::<f64, 12>::zeros();
        for j in 0..4 {
            r1[3 * j] = a[j];
            r1[3 * j + 2] = -a[j] * uv.x;
            r2[3 * j + 1] = a[j];
            r2[3 * j + 2] = -a[j] * uv.y;
        }
        mtm += r1 * r1.transpose() + r2 * r2.transpose();
    }
    mtm
}

/// One null-space vector: the scale that best matches the control-point distances.
fn betas_n1(d: &[[Vector3<f64>; 4]; 6], rho: &[f64; 6]) -> Option<Vector4<f64>> {
    let (mut num, mut den) = (0.0, 0.0);
    for (dp, &r) in d.iter().zip(rho) {
        let l = dp[0].norm();
        num += l * r.sqrt();
        den += l * l;
    }
    (den > 0.0).then(|| Vector4::new(num / den, 0.0, 0.0, 0.0))
}

/// Two null-space vectors: linear least squares on (β1², β1β2, β2²).
fn betas_n2(d: &[[Vector3<f64>; 4]; 6], rho: &[f64; 6]) -> Option<Vector4<f64>> {
    let mut l = SMatrix::<f64, 6, 3>::zeros();
    for (r, dp) in d.iter().enumerate() {
        l[(r, 0)] = dp[0].norm_squared();
        l[(r, 1)] = 2.0 * dp[0].dot(&dp[1]);
        l[(r, 2)] = dp[1].norm_squared();
    }
    let b = (l.transpose() * l).try_inverse()? * l.transpose() * SVector::<f64, 6>::from(*rho);
    let b1 = b[0].abs().sqrt();
    let b2 = b[2].abs().sqrt() * b[1].signum();
    Some(Vector4::new(b1, b2, 0.0, 0.0))
}

/// Three null-space vectors: the 6 × 6 linear system on the products of three betas.
fn betas_n3(d: &[[Vector3<f64>; 4]; 6], rho: &[f64; 6]) -> Option<Vector4<f64>> {
    let mut l = SMatrix::<f64, 6, 6>::zeros();
    for (r, dp) in d.iter().enumerate() {
        l[(r, 0)] = dp[0].norm_squared();
        l[(r, 1)] = 2.0 * dp[0].dot(&dp[1]);
        l[(r, 2)] = 2.0 * dp[0].dot(&dp[2]);
        l[(r, 3)] = dp[1].norm_squared();
        l[(r, 4)] = 2.0 * dp[1].dot(&dp[2]);
        l[(r, 5)] = dp[2].norm_squared();
    }
    let b = l.lu().solve(&SVector::<f64, 6>::from(*rho))?;
    let b1 = b[0].abs().sqrt();
    let b2 = b[3].abs().sqrt() * b[1].signum();
    let b3 = b[5].abs().sqrt() * b[2].signum();
    Some(Vector4::new(b1, b2, b3, 0.0))
}

/// Gauss–Newton on the four betas against the six control-point distances.
fn refine_betas(d: &[[Vector3<f64>; 4]; 6], rho: &[f64; 6], betas: &mut Vector4<f64>) {
    for _ in 0..BETA_ITERATIONS {
        let mut jtj = Matrix4::<f64>::zeros();
        let mut jtr = Vector4::<f64>::zeros();
        for (dp, &r) in d.iter().zip(rho) {
            let v = dp[0] * betas[0] + dp[1] * betas[1] + dp[2] * betas[2] + dp[3] * betas[3];
            let res = v.norm_squared() - r;
            let j = Vector4::new(
                2.0 * v.dot(&dp[0]),
                2.0 * v.dot(&dp[1]),
                2.0 * v.dot(&dp[2]),
                2.0 * v.dot(&dp[3]),
            );
            jtj += j * j.transpose();
            jtr += j * res;
        }
        for k in 0..4 {
            jtj[(k, k)] += 1e-12 + 1e-9 * jtj[(k, k)];
        }
        let Some(step) = jtj.cholesky().map(|c| c.solve(&jtr)) else {
            return;
        };
        *betas -= step;
    }
}

/// Camera points from the betas, then the rigid alignment world → camera.
fn pose_from_betas(
    null: &[SVector<f64, 12>; 4],
    betas: &Vector4<f64>,
    world: &[Vector3<f64>],
    scratch: &mut EpnpScratch,
) -> Option<Isometry3<f64>> {
    let x = null[0] * betas[0] + null[1] * betas[1] + null[2] * betas[2] + null[3] * betas[3];
    let cc: [Vector3<f64>; 4] = std::array::from_fn(|j| control(&x, j));
    scratch.camera_points.clear();
    scratch.camera_points.extend(
        scratch
            .alphas
            .iter()
            .map(|a| cc[0] * a[0] + cc[1] * a[1] + cc[2] * a[2] + cc[3] * a[3]),
    );
    // The null space fixes the camera points up to sign: put them in front of the camera.
    if scratch.camera_points.iter().map(|p| p.z).sum::<f64>() < 0.0 {
        for p in &mut scratch.camera_points {
            *p = -*p;
        }
    }
    rigid_alignment(world, &scratch.camera_points)
}

/// Least-squares rotation and translation with `dst ≈ R·src + t` (Kabsch, reflection-safe).
pub fn rigid_alignment(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> Option<Isometry3<f64>> {
    let n = src.len().min(dst.len());
    if n < 3 {
        return None;
    }
    let nf = n as f64;
    let ms = src[..n].iter().sum::<Vector3<f64>>() / nf;
    let md = dst[..n].iter().sum::<Vector3<f64>>() / nf;
    let mut cov = Matrix3::zeros();
    for (s, d) in src[..n].iter().zip(&dst[..n]) {
        cov += (d - md) * (s - ms).transpose();
    }
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut sign = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        sign[(2, 2)] = -1.0;
    }
    let r = u * sign * vt;
    if !r.iter().all(|v| v.is_finite()) {
        return None;
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = md - rot * ms;
    Some(Isometry3::from_parts(Translation3::from(t), rot))
}

/// Mean squared reprojection error in normalised coordinates (∞ for a point behind).
fn reprojection_error(
    pose: &Isometry3<f64>,
    world: &[Vector3<f64>],
    normalized: &[Vector2<f64>],
) -> f64 {
    let mut sum = 0.0;
    for (p, uv) in world.iter().zip(normalized) {
        let pc = pose.rotation * p + pose.translation.vector;
        if pc.z <= 1e-9 {
            return f64::INFINITY;
        }
        sum += (Vector2::new(pc.x / pc.z, pc.y / pc.z) - uv).norm_squared();
    }
    sum / world.len().max(1) as f64
}
