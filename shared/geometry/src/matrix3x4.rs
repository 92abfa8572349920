//! Rigid poses as 3×4 row-major `[R | t]` arrays: the layout of sol's messages
//! (`PoseMsg::camera_to_world`, keyframe events, learner samples) and of KITTI pose files.
//! One definition of both directions, so no two layers disagree on the order.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};

/// The 3×4 row-major `[R | t]` of `pose`.
pub fn isometry_to_3x4(pose: &Isometry3<f64>) -> [f64; 12] {
    let m = pose.to_homogeneous();
    let mut out = [0.0; 12];
    for r in 0..3 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

/// The pose of a 3×4 row-major `[R | t]`; `R` is re-orthonormalised (the nearest rotation),
/// so rounding in a file or a message never yields a non-rigid transform.
pub fn isometry_from_3x4(m: &[f64; 12]) -> Isometry3<f64> {
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let rot = Rotation3::from_matrix_eps(&r, 1e-12, 100, Rotation3::identity());
    Isometry3::from_parts(
        Translation3::new(m[3], m[7], m[11]),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn round_trip_and_layout() {
        let p = Isometry3::from_parts(
            Translation3::new(1.0, -2.0, 3.5),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 0.9)),
        );
        let m = isometry_to_3x4(&p);
        assert_eq!([m[3], m[7], m[11]], [1.0, -2.0, 3.5]);
        let r = p.rotation.to_rotation_matrix();
        assert_eq!(m[1], r[(0, 1)]);
        assert_eq!(m[4], r[(1, 0)]);
        let q = isometry_from_3x4(&m);
        assert!((q.translation.vector - p.translation.vector).norm() < 1e-12);
        assert!(q.rotation.angle_to(&p.rotation) < 1e-12);
    }

    #[test]
    fn a_slightly_non_orthonormal_rotation_becomes_the_nearest_rotation() {
        let mut m = isometry_to_3x4(&Isometry3::identity());
        m[0] = 1.0 + 1e-6;
        m[1] = 2e-6;
        let q = isometry_from_3x4(&m);
        let r = q.rotation.to_rotation_matrix();
        assert!((r.matrix() * r.matrix().transpose() - Matrix3::identity()).norm() < 1e-12);
        assert!(q.rotation.angle() < 1e-5);
    }
}
