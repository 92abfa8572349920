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

/// log: rigid transform → twist (ρ, φ); inverse of [`exp`] for rotation angles below π.
pub fn log(t: &Isometry3<f64>) -> Vector6<f64> {
    let phi = t.rotation.scaled_axis();
    let v = so3_left_jacobian(&phi);
    let rho = v.try_inverse().unwrap_or_else(Matrix3::identity) * t.translation.vector;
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
}
