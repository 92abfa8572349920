//! Umeyama least-squares alignment of corresponding point sets (with or without scale).
//!
//! S. Umeyama, "Least-squares estimation of transformation parameters between two point
//! patterns", TPAMI 1991 — the same closed form `evo` uses for `-a` / `-as`.

use crate::sim3::Sim3;
use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector3};

/// Why an alignment could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AlignError {
    /// The two point sets have different lengths.
    #[error("point sets differ in length: {src} source vs {dst} target points")]
    LengthMismatch {
        /// Number of source points.
        src: usize,
        /// Number of target points.
        dst: usize,
    },
    /// Fewer points than the alignment needs.
    #[error("need at least {needed} point pairs, got {got}")]
    TooFewPoints {
        /// Minimum number of pairs.
        needed: usize,
        /// Pairs given.
        got: usize,
    },
    /// The source points are (nearly) all identical or not finite, so scale/rotation are undefined.
    #[error("degenerate point set: {reason}")]
    Degenerate {
        /// What is wrong.
        reason: &'static str,
    },
}

/// Finds the similarity `T` minimising `Σ‖dst_i − T(src_i)‖²`; with `with_scale = false` the
/// scale is fixed to 1 (SE(3) alignment).
///
/// Needs at least 3 pairs. A rank-deficient cross-covariance (e.g. collinear points) still
/// yields a rotation; the reflection case is resolved as Umeyama prescribes.
pub fn umeyama(
    src: &[Point3<f64>],
    dst: &[Point3<f64>],
    with_scale: bool,
) -> Result<Sim3, AlignError> {
    if src.len() != dst.len() {
        return Err(AlignError::LengthMismatch {
            src: src.len(),
            dst: dst.len(),
        });
    }
    let n = src.len();
    if n < 3 {
        return Err(AlignError::TooFewPoints { needed: 3, got: n });
    }
    let nf = n as f64;
    let mean = |pts: &[Point3<f64>]| pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / nf;
    let (mu_x, mu_y) = (mean(src), mean(dst));
    if !(mu_x.iter().chain(mu_y.iter()).all(|v| v.is_finite())) {
        return Err(AlignError::Degenerate {
            reason: "non-finite coordinates",
        });
    }
    let mut cov = Matrix3::zeros();
    let mut sigma_x = 0.0;
    for (x, y) in src.iter().zip(dst) {
        let dx = x.coords - mu_x;
        let dy = y.coords - mu_y;
        cov += dy * dx.transpose();
        sigma_x += dx.norm_squared();
    }
    cov /= nf;
    sigma_x /= nf;
    if sigma_x <= f64::EPSILON * (1.0 + mu_x.norm_squared()) {
        return Err(AlignError::Degenerate {
            reason: "source points have no spread",
        });
    }
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(AlignError::Degenerate {
            reason: "SVD failed",
        });
    };
    let d = svd.singular_values;
    let mut s = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        // Flip the direction of the smallest singular value.
        let imin = d.imin();
        s[imin] = -1.0;
    }
    let r = u * Matrix3::from_diagonal(&s) * v_t;
    let scale = if with_scale { d.dot(&s) / sigma_x } else { 1.0 };
    let rotation = UnitQuaternion::from_matrix(&r);
    let translation = mu_y - scale * (rotation * mu_x);
    Ok(Sim3::new(rotation, translation, scale))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_sim3(rng: &mut impl Rng, with_scale: bool) -> Sim3 {
        let axis = Vector3::new(
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(-3.0..3.0),
        );
        let t = Vector3::new(
            rng.random_range(-10.0..10.0),
            rng.random_range(-10.0..10.0),
            rng.random_range(-10.0..10.0),
        );
        let s = if with_scale {
            rng.random_range(0.05..20.0)
        } else {
            1.0
        };
        Sim3::new(UnitQuaternion::from_scaled_axis(axis), t, s)
    }

    fn random_points(rng: &mut impl Rng, n: usize) -> Vec<Point3<f64>> {
        (0..n)
            .map(|_| {
                Point3::new(
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-5.0..5.0),
                )
            })
            .collect()
    }

    /// Property: noise-free correspondences under a random Sim(3)/SE(3) are recovered exactly.
    #[test]
    fn recovers_random_transforms() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for case in 0..200 {
            let with_scale = case % 2 == 0;
            let truth = random_sim3(&mut rng, with_scale);
            let n = rng.random_range(3..60);
            let src = random_points(&mut rng, n);
            let dst: Vec<_> = src.iter().map(|p| truth.transform_point(p)).collect();
            let est = umeyama(&src, &dst, with_scale).unwrap();
            assert!(
                (est.to_homogeneous() - truth.to_homogeneous()).norm() < 1e-8,
                "case {case}: {est:?} vs {truth:?}"
            );
        }
    }

    /// Property: the SE(3) fit of scaled data keeps scale 1 and never beats the Sim(3) fit.
    #[test]
    fn se3_fit_is_rigid_and_no_better_than_sim3() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let cost = |t: &Sim3, s: &[Point3<f64>], d: &[Point3<f64>]| -> f64 {
            s.iter()
                .zip(d)
                .map(|(a, b)| (t.transform_point(a) - b).norm_squared())
                .sum()
        };
        for _ in 0..100 {
            let truth = random_sim3(&mut rng, true);
            let src = random_points(&mut rng, 20);
            let dst: Vec<_> = src
                .iter()
                .map(|p| {
                    truth.transform_point(p)
                        + Vector3::new(
                            rng.random_range(-0.1..0.1),
                            rng.random_range(-0.1..0.1),
                            rng.random_range(-0.1..0.1),
                        )
                })
                .collect();
            let rigid = umeyama(&src, &dst, false).unwrap();
            let sim = umeyama(&src, &dst, true).unwrap();
            assert_eq!(rigid.scale, 1.0);
            assert!(cost(&sim, &src, &dst) <= cost(&rigid, &src, &dst) + 1e-9);
            // Optimality: small perturbations of the Sim(3) solution do not lower the cost.
            let c0 = cost(&sim, &src, &dst);
            for k in 0..6 {
                let mut d = nalgebra::Vector6::zeros();
                d[k] = 1e-4;
                let bumped = Sim3::new(
                    UnitQuaternion::from_scaled_axis(Vector3::new(d[3], d[4], d[5])) * sim.rotation,
                    sim.translation + Vector3::new(d[0], d[1], d[2]),
                    sim.scale,
                );
                assert!(cost(&bumped, &src, &dst) >= c0 - 1e-9);
            }
        }
    }

    #[test]
    fn planar_points_do_not_reflect() {
        // Coplanar points: the cross-covariance is rank 2, where a naive SVD can return a reflection.
        let truth = Sim3::new(
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 2.0)),
            Vector3::new(1.0, 2.0, 3.0),
            1.0,
        );
        let src: Vec<_> = (0..10)
            .map(|i| Point3::new(i as f64, (i * i % 7) as f64, 0.0))
            .collect();
        let dst: Vec<_> = src.iter().map(|p| truth.transform_point(p)).collect();
        let est = umeyama(&src, &dst, false).unwrap();
        assert!(est.rotation.to_rotation_matrix().matrix().determinant() > 0.0);
        assert!((est.to_homogeneous() - truth.to_homogeneous()).norm() < 1e-9);
    }

    #[test]
    fn rejects_bad_input() {
        let p = vec![Point3::new(1.0, 2.0, 3.0); 5];
        assert!(matches!(
            umeyama(&p, &p, true),
            Err(AlignError::Degenerate { .. })
        ));
        assert!(matches!(
            umeyama(&p[..2], &p[..2], true),
            Err(AlignError::TooFewPoints { .. })
        ));
        assert!(matches!(
            umeyama(&p, &p[..4], true),
            Err(AlignError::LengthMismatch { .. })
        ));
        let mut q = p.clone();
        q[0].x = f64::NAN;
        assert!(umeyama(&q, &p, true).is_err());
    }
}
