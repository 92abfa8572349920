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

/// How far the rotation block of a 3×4 pose may be from orthonormal, as `‖RᵀR − I‖_F`, for
/// [`isometry_from_3x4`] to take it (its nearest rotation is then well defined and found in a
/// few iterations). Poses printed with 6 significant digits are within about 1e-5.
pub const ROTATION_TOLERANCE: f64 = 1e-2;

/// Why twelve numbers are not a rigid pose `[R | t]`.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PoseBlockError {
    /// A value is NaN or infinite.
    #[error("a value of the 3x4 pose is not finite")]
    NonFinite,
    /// The rotation block is not (close to) a rotation.
    #[error(
        "the rotation block is not a rotation: |R^T R - I| = {orthogonality:.3e} (at most {ROTATION_TOLERANCE:e}), det R = {det:.3e}"
    )]
    NotARotation {
        /// `‖RᵀR − I‖_F`.
        orthogonality: f64,
        /// `det R` (a rotation has +1).
        det: f64,
    },
}

/// The pose of a 3×4 row-major `[R | t]`; `R` is re-orthonormalised (the nearest rotation),
/// so rounding in a file or a message never yields a non-rigid transform.
///
/// A block that is not within [`ROTATION_TOLERANCE`] of a rotation (or holds a non-finite
/// value) is an error: nalgebra's nearest-rotation iteration never returns on some of them
/// (an all-zero or rank-one `R`, or entries whose squares overflow), which the parser fuzz
/// found as a KITTI pose file that hung its reader.
pub fn isometry_from_3x4(m: &[f64; 12]) -> Result<Isometry3<f64>, PoseBlockError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(PoseBlockError::NonFinite);
    }
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let orthogonality = (r.transpose() * r - Matrix3::identity()).norm();
    let det = r.determinant();
    if !(orthogonality <= ROTATION_TOLERANCE && det > 0.0) {
        return Err(PoseBlockError::NotARotation { orthogonality, det });
    }
    let rot = Rotation3::from_matrix_eps(&r, 1e-12, 100, Rotation3::identity());
    Ok(Isometry3::from_parts(
        Translation3::new(m[3], m[7], m[11]),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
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
        let q = isometry_from_3x4(&m).unwrap();
        assert!((q.translation.vector - p.translation.vector).norm() < 1e-12);
        assert!(q.rotation.angle_to(&p.rotation) < 1e-12);
    }

    #[test]
    fn a_slightly_non_orthonormal_rotation_becomes_the_nearest_rotation() {
        let mut m = isometry_to_3x4(&Isometry3::identity());
        m[0] = 1.0 + 1e-6;
        m[1] = 2e-6;
        let q = isometry_from_3x4(&m).unwrap();
        let r = q.rotation.to_rotation_matrix();
        assert!((r.matrix() * r.matrix().transpose() - Matrix3::identity()).norm() < 1e-12);
        assert!(q.rotation.angle() < 1e-5);
    }

    /// Blocks on which nalgebra's nearest-rotation search never returned (found by the parser
    /// fuzz in a KITTI pose file) are errors now, in bounded time.
    #[test]
    fn blocks_that_are_no_rotation_are_errors_not_hangs() {
        let mut zero = [0.0; 12];
        zero[3] = 1.0;
        let mut rank_one = zero;
        rank_one[0] = 1.0;
        let mut huge = isometry_to_3x4(&Isometry3::identity());
        huge[0] = 1e200;
        let mut mirror = isometry_to_3x4(&Isometry3::identity());
        mirror[10] = -1.0;
        for m in [zero, rank_one, huge, mirror] {
            assert!(
                matches!(
                    isometry_from_3x4(&m),
                    Err(PoseBlockError::NotARotation { .. })
                ),
                "{m:?}"
            );
        }
        let mut inf = isometry_to_3x4(&Isometry3::identity());
        inf[5] = f64::INFINITY;
        assert_eq!(isometry_from_3x4(&inf), Err(PoseBlockError::NonFinite));
        let msg = isometry_from_3x4(&zero).unwrap_err().to_string();
        assert!(msg.contains("not a rotation"), "{msg}");
    }
}
