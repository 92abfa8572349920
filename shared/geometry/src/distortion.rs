//! Radial-tangential (Brown–Conrady) lens distortion, OpenCV convention, on normalised image
//! coordinates `(x, y) = (X/Z, Y/Z)`.
//!
//! [`Distortion::distort`] is the closed-form forward model of OpenCV (`k1, k2, p1, p2, k3`);
//! [`Distortion::undistort`] inverts it iteratively, as `cv::undistortPoints` does, but with
//! Newton steps on the analytic Jacobian so strong lenses (EuRoC's k1 = −0.28) converge to
//! round-off in a handful of iterations.

use serde::{Deserialize, Serialize};

/// Newton iterations of [`Distortion::undistort`] at most.
const MAX_ITERATIONS: usize = 20;
/// Squared Newton step (normalised units) at which [`Distortion::undistort`] stops: the last
/// step was below 1e-13 (≈ 1e-10 px), so the iterate sits at round-off.
const STEP2: f64 = 1e-26;
/// Largest squared residual of an accepted inverse (1e-10 normalised ≈ 5e-8 px).
const TOLERANCE2: f64 = 1e-20;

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
    /// Every coefficient key of a calibration file, in OpenCV order.
    pub const KEYS: [&'static str; 5] = ["k1", "k2", "p1", "p2", "k3"];
    /// Keys a calibration needs once it gives any coefficient: OpenCV's four- and
    /// five-coefficient radial-tangential models (`k3` optional).
    pub const REQUIRED_KEYS: [&'static str; 4] = ["k1", "k2", "p1", "p2"];

    /// The one rule for a partial coefficient set: once any of [`Self::KEYS`] is given (`has`),
    /// the first of [`Self::REQUIRED_KEYS`] that is missing, else `None`. A missing key would
    /// otherwise silently be 0.
    pub fn missing_key(has: impl Fn(&str) -> bool) -> Option<&'static str> {
        if !Self::KEYS.iter().any(|k| has(k)) {
            return None;
        }
        Self::REQUIRED_KEYS.into_iter().find(|k| !has(k))
    }

    /// True when every coefficient is zero (the camera is an ideal pinhole).
    #[inline]
    pub fn is_zero(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0 && self.k3 == 0.0
    }

    /// The coefficients with their names, in file order (`k1 k2 p1 p2 k3`).
    pub fn named(&self) -> [(&'static str, f64); 5] {
        [
            ("k1", self.k1),
            ("k2", self.k2),
            ("p1", self.p1),
            ("p2", self.p2),
            ("k3", self.k3),
        ]
    }

    /// Applies distortion to normalised image coordinates (ideal → observed).
    #[inline]
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// Jacobian `∂(xd, yd)/∂(x, y)` of [`Distortion::distort`], row-major `[a, b, c, d]`.
    #[inline]
    pub fn jacobian(&self, x: f64, y: f64) -> [f64; 4] {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d(radial)/d(r²)
        let dr = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let dxx = radial + 2.0 * x * x * dr + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
        let dxy = 2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
        let dyx = 2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
        let dyy = radial + 2.0 * y * y * dr + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
        [dxx, dxy, dyx, dyy]
    }

    /// Inverts [`Distortion::distort`] (observed → ideal) by Newton iteration from the observed
    /// point; `None` when it does not converge (a model that folds over at this radius).
    pub fn try_undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        if self.is_zero() {
            return Some((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..MAX_ITERATIONS {
            let (dx, dy) = self.distort(x, y);
            let (ex, ey) = (xd - dx, yd - dy);
            let [a, b, c, d] = self.jacobian(x, y);
            let det = a * d - b * c;
            if !(det.is_finite() && det.abs() > 1e-12) {
                return None;
            }
            let (sx, sy) = ((d * ex - b * ey) / det, (a * ey - c * ex) / det);
            x += sx;
            y += sy;
            if !(x.is_finite() && y.is_finite()) {
                return None;
            }
            if sx * sx + sy * sy <= STEP2 {
                break;
            }
        }
        let (dx, dy) = self.distort(x, y);
        let e2 = (xd - dx).powi(2) + (yd - dy).powi(2);
        (e2 <= TOLERANCE2 && self.unfolded(x, y)).then_some((x, y))
    }

    /// True when the model is locally orientation-preserving with a positive radial factor at
    /// (x, y): the preimage a camera can have (a cubic such as `r − r³` has other roots, on the
    /// far side of the fold, that are no camera ray).
    fn unfolded(&self, x: f64, y: f64) -> bool {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let [a, b, c, d] = self.jacobian(x, y);
        radial > 0.0 && a * d - b * c > 0.0
    }

    /// [`Distortion::try_undistort`], returning the observed point unchanged where the model
    /// cannot be inverted (outside the calibrated field of view).
    #[inline]
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        self.try_undistort(xd, yd).unwrap_or((xd, yd))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    const EUROC: Distortion = Distortion {
        k1: -0.28340811,
        k2: 0.07395907,
        p1: 0.00019359,
        p2: 1.76187114e-05,
        k3: 0.0,
    };
    const PINCUSHION: Distortion = Distortion {
        k1: 0.2624,
        k2: -0.9531,
        p1: -0.0054,
        p2: 0.0026,
        k3: 1.1633,
    };

    #[test]
    fn jacobian_matches_finite_differences() {
        let h = 1e-7;
        for d in [EUROC, PINCUSHION] {
            for (x, y) in [(0.3, -0.2), (-0.7, 0.5), (0.01, 0.02)] {
                let j = d.jacobian(x, y);
                let (xp, yp) = d.distort(x + h, y);
                let (xm, ym) = d.distort(x - h, y);
                let (xq, yq) = d.distort(x, y + h);
                let (xn, yn) = d.distort(x, y - h);
                let num = [
                    (xp - xm) / (2.0 * h),
                    (xq - xn) / (2.0 * h),
                    (yp - ym) / (2.0 * h),
                    (yq - yn) / (2.0 * h),
                ];
                for k in 0..4 {
                    assert!((num[k] - j[k]).abs() < 1e-6, "{k}: {num:?} vs {j:?}");
                }
            }
        }
    }

    /// Property: undistort(distort(x)) = x for random ideal points across a wide field of view.
    #[test]
    fn undistort_inverts_distort() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for d in [EUROC, PINCUSHION] {
            for _ in 0..5000 {
                let (x, y) = (rng.random_range(-0.8..0.8), rng.random_range(-0.55..0.55));
                let (xd, yd) = d.distort(x, y);
                let Some((xu, yu)) = d.try_undistort(xd, yd) else {
                    panic!("{d:?}: no preimage of {x} {y} -> {xd} {yd}");
                };
                assert!((xu - x).abs() < 1e-10 && (yu - y).abs() < 1e-10, "{x} {y}");
            }
        }
    }

    #[test]
    fn a_partial_coefficient_set_names_its_missing_key() {
        assert_eq!(Distortion::missing_key(|_| false), None);
        assert_eq!(Distortion::missing_key(|k| k != "k3"), None);
        assert_eq!(Distortion::missing_key(|k| k == "k1"), Some("k2"));
        assert_eq!(Distortion::missing_key(|k| k == "k3"), Some("k1"));
    }

    #[test]
    fn zero_distortion_is_identity() {
        let d = Distortion::default();
        assert!(d.is_zero());
        assert_eq!(d.distort(0.3, -0.4), (0.3, -0.4));
        assert_eq!(d.undistort(0.3, -0.4), (0.3, -0.4));
    }

    #[test]
    fn folded_model_is_reported() {
        // r_d = r (1 − r²) peaks at r_d ≈ 0.385: larger observed radii have no preimage.
        let d = Distortion {
            k1: -1.0,
            ..Distortion::default()
        };
        assert!(d.try_undistort(0.6, 0.0).is_none());
        assert!(d.try_undistort(0.2, 0.0).is_some());
    }
}
