//! Pinhole camera with optional Brown–Conrady distortion and resize-aware intrinsics.

use nalgebra::{Matrix3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Errors for invalid intrinsics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// A focal length, principal point or size was not finite and positive / inside the image.
    #[error("invalid intrinsics: {field} = {value} ({reason})")]
    Invalid {
        /// Name of the offending field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
}

/// Radial (k1, k2, k3) and tangential (p1, p2) distortion coefficients, OpenCV convention.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Distortion {
    /// Radial r² coefficient.
    pub k1: f64,
    /// Radial r⁴ coefficient.
    pub k2: f64,
    /// Tangential coefficient 1.
    pub p1: f64,
    /// Tangential coefficient 2.
    pub p2: f64,
    /// Radial r⁶ coefficient.
    pub k3: f64,
}

impl Distortion {
    /// True when every coefficient is zero (the camera is an ideal pinhole).
    pub fn is_zero(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0 && self.k3 == 0.0
    }

    /// Applies distortion to normalised image coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// Inverts [`Distortion::distort`] by fixed-point iteration (converges for realistic lenses).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.is_zero() {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (dx, dy) = self.distort(x, y);
            x += xd - dx;
            y += yd - dy;
        }
        (x, y)
    }
}

/// A pinhole camera: focal lengths and principal point in pixels for an image of `width`×`height`.
///
/// Intrinsics are tied to an image size so that a network input resize can carry them along
/// ([`PinholeCamera::resized`]) instead of every stage rescaling by hand.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width the intrinsics refer to.
    pub width: u32,
    /// Image height the intrinsics refer to.
    pub height: u32,
    /// Lens distortion (zero for rectified images).
    pub distortion: Distortion,
}

impl PinholeCamera {
    /// Builds an undistorted camera, rejecting non-finite or non-positive intrinsics.
    pub fn new(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, CameraError> {
        let cam = Self {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
            distortion: Distortion::default(),
        };
        cam.validate()?;
        Ok(cam)
    }

    /// Returns the same camera with distortion coefficients set.
    pub fn with_distortion(mut self, distortion: Distortion) -> Self {
        self.distortion = distortion;
        self
    }

    /// Checks that the intrinsics describe a plausible camera for its image size.
    pub fn validate(&self) -> Result<(), CameraError> {
        let bad = |field, value: f64, reason| {
            Err(CameraError::Invalid {
                field,
                value,
                reason,
            })
        };
        if self.width == 0 {
            return bad("width", 0.0, "must be positive");
        }
        if self.height == 0 {
            return bad("height", 0.0, "must be positive");
        }
        for (field, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !v.is_finite() || v <= 0.0 {
                return bad(field, v, "focal length must be finite and positive");
            }
        }
        if !self.cx.is_finite() || self.cx < 0.0 || self.cx > self.width as f64 {
            return bad("cx", self.cx, "principal point must lie inside the image");
        }
        if !self.cy.is_finite() || self.cy < 0.0 || self.cy > self.height as f64 {
            return bad("cy", self.cy, "principal point must lie inside the image");
        }
        Ok(())
    }

    /// The intrinsics for the same view resampled to `width`×`height` (pixel-centre convention:
    /// a pixel centre at `u + 0.5` maps to `(u + 0.5)·s`).
    pub fn resized(&self, width: u32, height: u32) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Self {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            width,
            height,
            distortion: self.distortion,
        }
    }

    /// The 3×3 intrinsic matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Projects a camera-frame point to pixels; `None` behind the camera (z ≤ 0).
    #[inline]
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        if p.z <= 0.0 {
            return None;
        }
        let (mut x, mut y) = (p.x / p.z, p.y / p.z);
        if !self.distortion.is_zero() {
            (x, y) = self.distortion.distort(x, y);
        }
        Some(Point2::new(self.fx * x + self.cx, self.fy * y + self.cy))
    }

    /// True when a pixel lies inside the image bounds.
    #[inline]
    pub fn contains(&self, p: &Point2<f64>) -> bool {
        p.x >= 0.0 && p.y >= 0.0 && p.x < self.width as f64 && p.y < self.height as f64
    }

    /// The unit-depth ray (x, y, 1) through a pixel, undistorted.
    #[inline]
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let (x, y) = self
            .distortion
            .undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        Vector3::new(x, y, 1.0)
    }

    /// The camera-frame point at pixel (u, v) with depth `z` along the optical axis.
    #[inline]
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        Point3::from(self.ray(u, v) * z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_unproject_round_trip() {
        let cam = PinholeCamera::new(585.0, 585.0, 320.0, 240.0, 640, 480)
            .unwrap()
            .with_distortion(Distortion {
                k1: -0.1,
                k2: 0.01,
                p1: 0.001,
                p2: -0.001,
                k3: 0.0,
            });
        let p = cam.unproject(100.0, 400.0, 2.5);
        let q = cam.project(&p).unwrap();
        assert!(
            (q.x - 100.0).abs() < 1e-6 && (q.y - 400.0).abs() < 1e-6,
            "{q}"
        );
    }

    #[test]
    fn rejects_bad_intrinsics() {
        assert!(PinholeCamera::new(f64::NAN, 1.0, 1.0, 1.0, 10, 10).is_err());
        assert!(PinholeCamera::new(100.0, 100.0, 500.0, 1.0, 10, 10).is_err());
        assert!(PinholeCamera::new(100.0, -1.0, 5.0, 5.0, 10, 10).is_err());
    }

    #[test]
    fn resize_keeps_rays() {
        let cam = PinholeCamera::new(585.0, 585.0, 319.5, 239.5, 640, 480).unwrap();
        let small = cam.resized(320, 240);
        // Pixel edges scale: small pixel u_s sits at big pixel 2·(u_s + 0.5) − 0.5.
        let (us, vs) = (100.0, 50.25);
        let r1 = cam.ray(2.0 * (us + 0.5) - 0.5, 2.0 * (vs + 0.5) - 0.5);
        let r2 = small.ray(us, vs);
        assert!((r1 - r2).norm() < 1e-9);
    }
}
