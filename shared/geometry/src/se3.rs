//! SE(3) exponential and logarithm maps, twist ordering (ρ, φ): translation part first.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3, Vector6};

/// The skew-symmetric matrix `[v]×`.
#[inline]
pub fn hat(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Left Jacobian of SO(3), V in `t = V·ρ`.
fn so3_left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = phi.norm_squared();
    let k = hat(phi);
    if theta2 < 1e-12 {
        return Matrix3::identity() + 0.5 * k + k * k / 6.0;
    }
    let theta = theta2.sqrt();
    let a = (1.0 - theta.cos()) / theta2;
    let b = (theta - theta.sin()) / (theta2 * theta);
    Matrix3::identity() + a * k + b * k * k
}

/// exp: twist (ρ, φ) → rigid transform.
pub fn exp(xi: &Vector6<f64>) -> Isometry3<f64> {
    let rho = Vector3::new(xi[0], xi[1], xi[2]);
    let phi = Vector3::new(xi[3], xi[4], xi[5]);
    let rot = UnitQuaternion::from_scaled_axis(phi);
    let t = so3_left_jacobian(&phi) * rho;
    Isometry3::from_parts(Translation3::from(t), rot)
}

/// Inverse of the left Jacobian of SO(3) in closed form (Barfoot, eq. 7.95):
/// `V⁻¹ = I − ½[φ]× + (1/θ²)(1 − θ sin θ / (2(1 − cos θ)))[φ]×²`. Finite for every angle of a
/// unit quaternion's scaled axis (θ ≤ π), so no numerical inversion can fail.
fn so3_left_jacobian_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = phi.norm_squared();
    let k = hat(phi);
    if theta2 < 1e-12 {
        return Matrix3::identity() - 0.5 * k + k * k / 12.0;
    }
    let theta = theta2.sqrt();
    let c = (1.0 - theta * theta.sin() / (2.0 * (1.0 - theta.cos()))) / theta2;
    Matrix3::identity() - 0.5 * k + c * k * k
}

/// log: rigid transform → twist (ρ, φ); inverse of [`exp`] for rotation angles below π (at
/// exactly π the axis sign is ambiguous; `exp(log(T)) = T` still holds).
pub fn log(t: &Isometry3<f64>) -> Vector6<f64> {
    let phi = t.rotation.scaled_axis();
    let rho = so3_left_jacobian_inv(&phi) * t.translation.vector;
    Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_exp_round_trip() {
        for (i, xi) in [
            Vector6::new(0.1, -0.2, 0.3, 0.01, 0.02, -0.03),
            Vector6::new(1.0, 2.0, 3.0, 1.0, -0.5, 0.7),
            Vector6::new(0.0, 0.0, 0.0, 1e-9, 0.0, 0.0),
        ]
        .iter()
        .enumerate()
        {
            let back = log(&exp(xi));
            assert!((back - xi).norm() < 1e-9, "case {i}: {back} vs {xi}");
        }
    }

    /// Random twists with rotation angles over (0, π), a third of them within 1e-3 of π or
    /// below 1e-6: `log(exp(ξ)) = ξ` below π, and `exp(log(T)) = T` everywhere.
    #[test]
    fn random_round_trips_including_angles_near_pi() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for case in 0..20_000 {
            let axis = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            if axis.norm() < 1e-3 {
                continue;
            }
            let angle = match case % 3 {
                0 => std::f64::consts::PI - rng.random_range(1e-9..1e-3),
                1 => rng.random_range(0.0..1e-6),
                _ => rng.random_range(0.0..std::f64::consts::PI),
            };
            let phi = axis.normalize() * angle;
            let rho = Vector3::new(
                rng.random_range(-10.0..10.0),
                rng.random_range(-10.0..10.0),
                rng.random_range(-10.0..10.0),
            );
            let xi = Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z);
            let t = exp(&xi);
            let back = log(&t);
            assert!(back.iter().all(|v| v.is_finite()), "case {case}: {back}");
            let again = exp(&back);
            let dt = (again.translation.vector - t.translation.vector).norm();
            let dr = again.rotation.angle_to(&t.rotation);
            assert!(
                dt < 1e-6 && dr < 1e-9,
                "case {case}: exp(log(T)) off by {dt} m, {dr} rad"
            );
            if angle < std::f64::consts::PI - 1e-6 {
                let tol = 1e-7 * (1.0 + rho.norm());
                assert!((back - xi).norm() < tol, "case {case}: {back} vs {xi}");
            }
        }
    }

    #[test]
    fn closed_form_inverse_matches_the_jacobian() {
        for phi in [
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(0.0, 3.0, 0.1),
            Vector3::new(1e-8, 0.0, 0.0),
        ] {
            let p = so3_left_jacobian(&phi) * so3_left_jacobian_inv(&phi);
            assert!((p - Matrix3::identity()).norm() < 1e-9, "{phi}: {p}");
        }
    }
}
