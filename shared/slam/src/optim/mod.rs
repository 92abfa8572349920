//! Non-linear least squares on SE(3): motion-only BA ([`pose`]) and local BA ([`local_ba`]).
//!
//! Both minimise the 2-D reprojection residual `e = p_uv − π(T·P_w)` of the paper's
//! equation (e), under which a global scale error in the depth that created the map points
//! cancels (scaling every point and translation by `s` leaves `e` unchanged). Motion-only BA
//! can add ORB-SLAM's RGB-D virtual right-camera term for keypoints with measured depth (see
//! [`pose`]; `slam.tracker.depth_residual_baseline`), which ties the pose to that depth. Poses are world-to-camera `T_cw` and are updated by the LEFT perturbation
//! `T ← exp(ξ)·T` with the twist order (ρ, φ) of [`sol_geometry::se3`]. Keypoint pixels are
//! undistorted once per frame by the tracker ([`crate::tracking::undistort`]), so the plain
//! pinhole projection below is exact.

pub mod epnp;
pub mod local_ba;
pub mod pnp;
pub mod pose;
pub mod robust;

use nalgebra::{Matrix2x3, Matrix2x6, Matrix3, Vector2, Vector3};
use sol_geometry::PinholeCamera;

/// χ² threshold of a 2-D residual at 95 % (two degrees of freedom).
pub const CHI2_2D: f64 = 5.991;

/// χ² threshold of a 3-D residual (u, v and the virtual right-image u_R) at 95 % (three
/// degrees of freedom; ORB-SLAM's stereo/RGB-D edges).
pub const CHI2_3D: f64 = 7.815;

/// Left-multiplies a pose by `exp(ξ)` and re-normalises the rotation quaternion.
///
/// Renormalising matters: the tracker composes poses every frame (velocity = T_k·T_{k−1}⁻¹,
/// prediction = velocity·T_k), which multiplies quaternion norms, so a round-off of 1e-16
/// grows geometrically (≈ 2.4× per frame) and would collapse the rotation within ~40 frames.
#[inline]
pub fn compose_left(
    xi: &nalgebra::Vector6<f64>,
    pose: &nalgebra::Isometry3<f64>,
) -> nalgebra::Isometry3<f64> {
    normalized(&(sol_geometry::se3::exp(xi) * pose))
}

/// The same pose with a unit-norm rotation quaternion.
#[inline]
pub fn normalized(pose: &nalgebra::Isometry3<f64>) -> nalgebra::Isometry3<f64> {
    let q = nalgebra::UnitQuaternion::new_normalize(*pose.rotation.quaternion());
    nalgebra::Isometry3::from_parts(pose.translation, q)
}

/// Projects a camera-frame point with the camera's pinhole intrinsics (no distortion).
#[inline]
pub(crate) fn project(cam: &PinholeCamera, pc: &Vector3<f64>) -> Vector2<f64> {
    let iz = 1.0 / pc.z;
    Vector2::new(cam.fx * pc.x * iz + cam.cx, cam.fy * pc.y * iz + cam.cy)
}

/// Jacobian of the projection `π(P_c)` with respect to `P_c`.
#[inline]
pub(crate) fn projection_jacobian(cam: &PinholeCamera, pc: &Vector3<f64>) -> Matrix2x3<f64> {
    let iz = 1.0 / pc.z;
    let iz2 = iz * iz;
    Matrix2x3::new(
        cam.fx * iz,
        0.0,
        -cam.fx * pc.x * iz2,
        0.0,
        cam.fy * iz,
        -cam.fy * pc.y * iz2,
    )
}

/// Jacobian of the residual `e = obs − π(exp(ξ)·P_c)` with respect to the twist ξ = (ρ, φ) at 0.
#[inline]
pub(crate) fn pose_jacobian(jp: &Matrix2x3<f64>, pc: &Vector3<f64>) -> Matrix2x6<f64> {
    // d(exp(ξ)·P_c)/dξ = [I | −[P_c]×]; the residual has a minus sign in front of π.
    let d_rot = -(jp * (-sol_geometry::se3::hat(pc)));
    let mut j = Matrix2x6::zeros();
    j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-jp));
    j.fixed_view_mut::<2, 3>(0, 3).copy_from(&d_rot);
    j
}

/// Jacobian of the residual with respect to the world point, given the pose rotation `R_cw`.
#[inline]
pub(crate) fn point_jacobian(jp: &Matrix2x3<f64>, r_cw: &Matrix3<f64>) -> Matrix2x3<f64> {
    -(jp * r_cw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Vector6};
    use sol_geometry::se3;

    fn cam() -> PinholeCamera {
        PinholeCamera::new(500.0, 510.0, 320.0, 240.0, 640, 480).unwrap()
    }

    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let cam = cam();
        let t = se3::exp(&Vector6::new(0.1, -0.2, 0.05, 0.02, -0.1, 0.03));
        let pw = Vector3::new(0.3, -0.4, 3.0);
        let obs = Vector2::new(300.0, 250.0);
        let res = |t: &Isometry3<f64>, pw: &Vector3<f64>| {
            let pc = t.transform_vector(pw) + t.translation.vector;
            obs - project(&cam, &pc)
        };
        let pc = t.rotation * pw + t.translation.vector;
        let jp = projection_jacobian(&cam, &pc);
        let jpose = pose_jacobian(&jp, &pc);
        let jpt = point_jacobian(&jp, &t.rotation.to_rotation_matrix().into_inner());
        let h = 1e-6;
        for k in 0..6 {
            let mut xi = Vector6::zeros();
            xi[k] = h;
            let num =
                (res(&(se3::exp(&xi) * t), &pw) - res(&(se3::exp(&-xi) * t), &pw)) / (2.0 * h);
            let diff = (num - jpose.column(k)).norm();
            assert!(diff < 1e-4, "pose column {k}: {num} vs {}", jpose.column(k));
        }
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = h;
            let num = (res(&t, &(pw + d)) - res(&t, &(pw - d))) / (2.0 * h);
            assert!((num - jpt.column(k)).norm() < 1e-4, "point column {k}");
        }
    }
}
