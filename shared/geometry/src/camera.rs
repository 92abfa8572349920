//! Pinhole camera with optional Brown–Conrady distortion and resize-aware intrinsics.

pub use crate::distortion::Distortion;
use nalgebra::{Matrix3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Border samples per image side used by [`PinholeCamera::undistorted_bounds`].
const BOUNDS_SAMPLES_PER_SIDE: usize = 64;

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
    /// A distortion coefficient is not finite.
    #[error("invalid distortion: {field} = {value} (must be finite)")]
    DistortionCoefficient {
        /// Name of the coefficient (`k1`, `k2`, `p1`, `p2`, `k3`).
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The distortion model cannot be inverted at a pixel of the image (it folds over inside
    /// the field of view, so the coefficients do not describe this image).
    #[error(
        "distortion cannot be inverted at pixel ({u:.1}, {v:.1}) of the {width}×{height} image"
    )]
    NotInvertible {
        /// Pixel column.
        u: f64,
        /// Pixel row.
        v: f64,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
}

/// An axis-aligned pixel rectangle `[min_x, max_x) × [min_y, max_y)`: the region of the ideal
/// (undistorted) image plane that the distorted image covers (ORB-SLAM's `ComputeImageBounds`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageBounds {
    /// Smallest x.
    pub min_x: f64,
    /// Smallest y.
    pub min_y: f64,
    /// Largest x (exclusive).
    pub max_x: f64,
    /// Largest y (exclusive).
    pub max_y: f64,
}

impl ImageBounds {
    /// The rectangle of a `width × height` image, `[0, width) × [0, height)`.
    pub fn of_image(width: u32, height: u32) -> Self {
        Self {
            min_x: 0.0,
            min_y: 0.0,
            max_x: width as f64,
            max_y: height as f64,
        }
    }

    /// True when the pixel lies inside the rectangle.
    #[inline]
    pub fn contains(&self, p: &Point2<f64>) -> bool {
        p.x >= self.min_x && p.y >= self.min_y && p.x < self.max_x && p.y < self.max_y
    }

    /// Width `max_x − min_x`.
    pub fn width(&self) -> f64 {
        self.max_x - self.min_x
    }

    /// Height `max_y − min_y`.
    pub fn height(&self) -> f64 {
        self.max_y - self.min_y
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
        for (field, value) in self.distortion.named() {
            if !value.is_finite() {
                return Err(CameraError::DistortionCoefficient { field, value });
            }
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

    /// The same intrinsics without distortion: the ideal pinhole camera in which undistorted
    /// pixels ([`PinholeCamera::undistort_pixel`]) live.
    pub fn undistorted(&self) -> Self {
        Self {
            distortion: Distortion::default(),
            ..*self
        }
    }

    /// The ideal (undistorted) pixel of an observed pixel, in the same K
    /// (`cv::undistortPoints` with `P = K`); `None` where the lens model cannot be inverted.
    #[inline]
    pub fn try_undistort_pixel(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        if self.distortion.is_zero() {
            return Some((u, v));
        }
        let (x, y) = self
            .distortion
            .try_undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)?;
        Some((self.fx * x + self.cx, self.fy * y + self.cy))
    }

    /// [`PinholeCamera::try_undistort_pixel`], the pixel unchanged where it cannot be inverted.
    #[inline]
    pub fn undistort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        self.try_undistort_pixel(u, v).unwrap_or((u, v))
    }

    /// The observed (raw image) pixel of an ideal pixel: the inverse of
    /// [`PinholeCamera::undistort_pixel`].
    #[inline]
    pub fn distort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        if self.distortion.is_zero() {
            return (u, v);
        }
        let (x, y) = self
            .distortion
            .distort((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        (self.fx * x + self.cx, self.fy * y + self.cy)
    }

    /// The bounding box of the image border mapped to undistorted pixels, computed once per
    /// calibration (ORB-SLAM's `ComputeImageBounds`, sampling the whole border rather than only
    /// the four corners so pincushion lenses, whose edge midpoints bulge out, are covered).
    /// Without distortion it is the image rectangle.
    pub fn undistorted_bounds(&self) -> Result<ImageBounds, CameraError> {
        if self.distortion.is_zero() {
            return Ok(ImageBounds::of_image(self.width, self.height));
        }
        let (w, h) = (self.width as f64, self.height as f64);
        let mut b = ImageBounds {
            min_x: f64::INFINITY,
            min_y: f64::INFINITY,
            max_x: f64::NEG_INFINITY,
            max_y: f64::NEG_INFINITY,
        };
        let n = BOUNDS_SAMPLES_PER_SIDE;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            for (u, v) in [(t * w, 0.0), (t * w, h), (0.0, t * h), (w, t * h)] {
                let (x, y) = self
                    .try_undistort_pixel(u, v)
                    .ok_or(CameraError::NotInvertible {
                        u,
                        v,
                        width: self.width,
                        height: self.height,
                    })?;
                b.min_x = b.min_x.min(x);
                b.min_y = b.min_y.min(y);
                b.max_x = b.max_x.max(x);
                b.max_y = b.max_y.max(y);
            }
        }
        Ok(b)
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

    fn euroc() -> PinholeCamera {
        PinholeCamera::new(458.654, 457.296, 367.215, 248.375, 752, 480)
            .unwrap()
            .with_distortion(Distortion {
                k1: -0.28340811,
                k2: 0.07395907,
                p1: 0.00019359,
                p2: 1.76187114e-05,
                k3: 0.0,
            })
    }

    /// Property: distort_pixel(undistort_pixel(p)) = p over every pixel region of a strongly
    /// distorted image, and the undistorted pixels lie inside the undistorted bounds.
    #[test]
    fn pixel_round_trip_over_the_image() {
        use rand::{Rng, SeedableRng};
        let cam = euroc();
        let bounds = cam.undistorted_bounds().unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for _ in 0..20000 {
            let (u, v) = (rng.random_range(0.0..752.0), rng.random_range(0.0..480.0));
            let (x, y) = cam.try_undistort_pixel(u, v).unwrap();
            assert!(bounds.contains(&Point2::new(x, y)), "{u} {v} -> {x} {y}");
            let (ud, vd) = cam.distort_pixel(x, y);
            assert!((ud - u).abs() < 1e-6 && (vd - v).abs() < 1e-6, "{u} {v}");
        }
    }

    #[test]
    fn bounds_follow_the_lens() {
        // Barrel (k1 < 0): the corners move outward, the box is larger than the image.
        let b = euroc().undistorted_bounds().unwrap();
        assert!(
            b.min_x < -20.0 && b.max_x > 772.0 && b.min_y < -10.0 && b.max_y > 490.0,
            "{b:?}"
        );
        // Pincushion (k1 > 0): the box lies inside the image.
        let cam = PinholeCamera::new(517.3, 516.5, 318.6, 255.3, 640, 480)
            .unwrap()
            .with_distortion(Distortion {
                k1: 0.2624,
                k2: -0.9531,
                p1: -0.0054,
                p2: 0.0026,
                k3: 1.1633,
            });
        let b = cam.undistorted_bounds().unwrap();
        assert!(
            b.min_x > 0.0 && b.max_x < 640.0 && b.min_y > 0.0 && b.max_y < 480.0,
            "{b:?}"
        );
        // No distortion: the image itself, and no work.
        let plain = cam.undistorted();
        assert_eq!(
            plain.undistorted_bounds().unwrap(),
            ImageBounds::of_image(640, 480)
        );
        assert_eq!(plain.undistort_pixel(3.5, 7.25), (3.5, 7.25));
        // A model that folds over inside the image is rejected.
        let folded = cam.with_distortion(Distortion {
            k1: -2.0,
            ..Distortion::default()
        });
        assert!(matches!(
            folded.undistorted_bounds(),
            Err(CameraError::NotInvertible { .. })
        ));
    }

    #[test]
    fn rejects_bad_intrinsics() {
        let nan_k1 = PinholeCamera::new(1.0, 1.0, 1.0, 1.0, 10, 10)
            .unwrap()
            .with_distortion(Distortion {
                k1: f64::NAN,
                ..Distortion::default()
            });
        assert!(matches!(
            nan_k1.validate(),
            Err(CameraError::DistortionCoefficient { field: "k1", .. })
        ));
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
