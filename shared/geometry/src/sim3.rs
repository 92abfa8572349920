//! Similarity transforms Sim(3): `x ↦ s·R·x + t`, for scale-free (monocular) evaluation and
//! scale-drift-aware pose handling.

use nalgebra::{Isometry3, Matrix4, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A similarity transform `x ↦ scale · rotation · x + translation` with `scale > 0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sim3 {
    /// Rotation part.
    pub rotation: UnitQuaternion<f64>,
    /// Translation part (applied after scaling and rotating).
    pub translation: Vector3<f64>,
    /// Uniform scale factor.
    pub scale: f64,
}

impl Default for Sim3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Sim3 {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// Builds a similarity from its parts.
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>, scale: f64) -> Self {
        Self {
            rotation,
            translation,
            scale,
        }
    }

    /// A rigid transform as a similarity with the given scale applied before it
    /// (`x ↦ R·(s·x) + t`).
    pub fn from_isometry(iso: &Isometry3<f64>, scale: f64) -> Self {
        Self::new(iso.rotation, iso.translation.vector, scale)
    }

    /// The rigid part (rotation and translation), dropping the scale.
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.translation), self.rotation)
    }

    /// Applies the transform to a point: `s·R·p + t`.
    #[inline]
    pub fn transform_point(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.scale * (self.rotation * p.coords) + self.translation)
    }

    /// Applies the transform to a vector (no translation): `s·R·v`.
    #[inline]
    pub fn transform_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.scale * (self.rotation * v)
    }

    /// Maps a camera-to-world pose into the target frame: the camera centre is transformed as
    /// a point and the orientation is rotated; the result stays a rigid pose.
    pub fn transform_pose(&self, pose: &Isometry3<f64>) -> Isometry3<f64> {
        let t = self.transform_point(&Point3::from(pose.translation.vector));
        Isometry3::from_parts(Translation3::from(t.coords), self.rotation * pose.rotation)
    }

    /// Composition `self ∘ other` (apply `other` first).
    pub fn compose(&self, other: &Sim3) -> Sim3 {
        Sim3 {
            rotation: self.rotation * other.rotation,
            translation: self.scale * (self.rotation * other.translation) + self.translation,
            scale: self.scale * other.scale,
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Sim3 {
        let inv_rot = self.rotation.inverse();
        let inv_s = 1.0 / self.scale;
        Sim3 {
            rotation: inv_rot,
            translation: -(inv_s * (inv_rot * self.translation)),
            scale: inv_s,
        }
    }

    /// The 4×4 matrix `[[s·R, t], [0, 1]]`.
    pub fn to_homogeneous(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        let r = self.rotation.to_rotation_matrix().into_inner() * self.scale;
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
}

impl std::ops::Mul for Sim3 {
    type Output = Sim3;
    fn mul(self, rhs: Sim3) -> Sim3 {
        self.compose(&rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Sim3 {
        Sim3::new(
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 1.1)),
            Vector3::new(1.0, -2.0, 0.5),
            2.5,
        )
    }

    #[test]
    fn inverse_and_compose() {
        let s = sample();
        let id = s * s.inverse();
        assert!((id.to_homogeneous() - Matrix4::identity()).norm() < 1e-12);
        let p = Point3::new(0.2, 0.4, -3.0);
        let q = s.transform_point(&p);
        assert!((s.inverse().transform_point(&q) - p).norm() < 1e-12);
        let m = s.to_homogeneous() * p.to_homogeneous();
        assert!((m.xyz() - q.coords).norm() < 1e-12);
        let two = s * s;
        assert!((two.transform_point(&p) - s.transform_point(&q)).norm() < 1e-12);
    }

    #[test]
    fn transform_pose_keeps_rigidity() {
        let s = sample();
        let pose = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.1, 0.0, -0.2));
        let out = s.transform_pose(&pose);
        let c = s.transform_point(&Point3::from(pose.translation.vector));
        assert!((out.translation.vector - c.coords).norm() < 1e-12);
        assert!(out.rotation.angle_to(&(s.rotation * pose.rotation)) < 1e-12);
    }
}
