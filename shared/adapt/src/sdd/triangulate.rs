//! Two-view midpoint triangulation of matched pixels into sparse depth of the keyframe.
//!
//! The paper (eq. 4) picks the point minimising the sum of squared distances to the two camera
//! rays; for two rays that is exactly the midpoint of their common perpendicular, which is
//! what [`triangulate`] computes in closed form.

use nalgebra::{Isometry3, Vector3};
use sol_geometry::camera::PinholeCamera;

/// One 2-D correspondence: pixel in the keyframe (target, t) and in its neighbour (source, t−1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelMatch {
    /// Keyframe pixel x.
    pub u_kf: f32,
    /// Keyframe pixel y.
    pub v_kf: f32,
    /// Neighbour pixel x.
    pub u_nb: f32,
    /// Neighbour pixel y.
    pub v_nb: f32,
}

/// A triangulated point expressed as a pixel of the keyframe with its depth (SLAM units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SparsePoint {
    /// Pixel x in the keyframe.
    pub u: f32,
    /// Pixel y in the keyframe.
    pub v: f32,
    /// Depth along the keyframe's optical axis.
    pub depth: f32,
}

/// Rejection thresholds of the triangulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulationParams {
    /// Minimum angle between the two rays, degrees (low parallax → unreliable depth).
    pub min_parallax_deg: f64,
    /// Minimum accepted depth in both views.
    pub min_depth: f64,
}

impl Default for TriangulationParams {
    fn default() -> Self {
        Self {
            min_parallax_deg: 1.0,
            min_depth: 1e-3,
        }
    }
}

/// Counts of what happened to the matches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TriangulationStats {
    /// Points written.
    pub accepted: usize,
    /// Rejected: parallax below the threshold.
    pub low_parallax: usize,
    /// Rejected: behind or too close to one of the cameras.
    pub bad_depth: usize,
    /// Rejected: keyframe pixel outside the image or non-finite input.
    pub outside: usize,
}

/// Triangulates `matches` with the relative pose `t_kf_from_nb` (maps neighbour-camera points
/// into the keyframe camera) and appends the accepted points to `out` (cleared first).
pub fn triangulate(
    camera: &PinholeCamera,
    t_kf_from_nb: &Isometry3<f64>,
    matches: &[PixelMatch],
    params: &TriangulationParams,
    out: &mut Vec<SparsePoint>,
) -> TriangulationStats {
    out.clear();
    let mut stats = TriangulationStats::default();
    let cos_min = params.min_parallax_deg.to_radians().cos();
    let c2 = t_kf_from_nb.translation.vector;
    let rot = t_kf_from_nb.rotation;
    for m in matches {
        let (u1, v1, u2, v2) = (m.u_kf as f64, m.v_kf as f64, m.u_nb as f64, m.v_nb as f64);
        if ![u1, v1, u2, v2].iter().all(|x| x.is_finite())
            || !camera.contains(&nalgebra::Point2::new(u1, v1))
        {
            stats.outside += 1;
            continue;
        }
        let d1 = camera.ray(u1, v1);
        let d2 = rot * camera.ray(u2, v2);
        let cos = d1.dot(&d2) / (d1.norm() * d2.norm());
        if cos > cos_min {
            stats.low_parallax += 1;
            continue;
        }
        match midpoint(&d1, &c2, &d2) {
            Some((l1, l2, x))
                if l1 > 0.0
                    && l2 > 0.0
                    && x.z >= params.min_depth
                    && depth_in_nb(t_kf_from_nb, &x) >= params.min_depth =>
            {
                out.push(SparsePoint {
                    u: m.u_kf,
                    v: m.v_kf,
                    depth: x.z as f32,
                });
                stats.accepted += 1;
            }
            _ => stats.bad_depth += 1,
        }
    }
    stats
}

/// Depth of a keyframe-frame point in the neighbour camera.
fn depth_in_nb(t_kf_from_nb: &Isometry3<f64>, x: &Vector3<f64>) -> f64 {
    (t_kf_from_nb.inverse() * nalgebra::Point3::from(*x)).z
}

/// Closest points of the rays `λ1·d1` and `c2 + λ2·d2`; returns (λ1, λ2, midpoint).
fn midpoint(
    d1: &Vector3<f64>,
    c2: &Vector3<f64>,
    d2: &Vector3<f64>,
) -> Option<(f64, f64, Vector3<f64>)> {
    // Normal equations of min |λ1 d1 − c2 − λ2 d2|².
    let a = d1.dot(d1);
    let b = d1.dot(d2);
    let c = d2.dot(d2);
    let e = d1.dot(c2);
    let f = d2.dot(c2);
    let det = a * c - b * b;
    if det.abs() < 1e-12 * a * c {
        return None;
    }
    let l1 = (e * c - b * f) / det;
    let l2 = (e * b - a * f) / det;
    let x = 0.5 * (d1 * l1 + c2 + d2 * l2);
    Some((l1, l2, x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Translation3, UnitQuaternion};

    fn cam() -> PinholeCamera {
        PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap()
    }

    /// Points of known depth seen from two poses triangulate back to that depth.
    #[test]
    fn recovers_known_depths_and_rejects_bad_ones() {
        let cam = cam();
        // Neighbour camera 0.3 to the right of the keyframe, slightly rotated.
        let t_kf_from_nb = Isometry3::from_parts(
            Translation3::new(0.3, 0.05, -0.1),
            UnitQuaternion::from_euler_angles(0.02, -0.05, 0.01),
        );
        let t_nb_from_kf = t_kf_from_nb.inverse();
        let mut matches = Vec::new();
        let mut truth = Vec::new();
        for (x, y, z) in [(0.1, 0.2, 2.0), (-0.5, 0.1, 3.0), (0.4, -0.3, 1.5)] {
            let p = Point3::new(x, y, z);
            let a = cam.project(&p).unwrap();
            let b = cam.project(&(t_nb_from_kf * p)).unwrap();
            matches.push(PixelMatch {
                u_kf: a.x as f32,
                v_kf: a.y as f32,
                u_nb: b.x as f32,
                v_nb: b.y as f32,
            });
            truth.push(z);
        }
        // A far point (tiny parallax) and a mismatched pair that meets behind the cameras.
        let far = Point3::new(0.0, 0.0, 1000.0);
        let (a, b) = (
            cam.project(&far).unwrap(),
            cam.project(&(t_nb_from_kf * far)).unwrap(),
        );
        matches.push(PixelMatch {
            u_kf: a.x as f32,
            v_kf: a.y as f32,
            u_nb: b.x as f32,
            v_nb: b.y as f32,
        });
        matches.push(PixelMatch {
            u_kf: 320.0,
            v_kf: 240.0,
            u_nb: 600.0,
            v_nb: 240.0,
        });
        let mut out = Vec::new();
        let s = triangulate(
            &cam,
            &t_kf_from_nb,
            &matches,
            &TriangulationParams::default(),
            &mut out,
        );
        assert_eq!(s.accepted, 3, "{s:?}");
        assert_eq!(s.low_parallax, 1, "{s:?}");
        assert_eq!(s.bad_depth, 1, "{s:?}");
        for (p, z) in out.iter().zip(truth) {
            assert!((p.depth as f64 - z).abs() < 1e-3 * z, "{} vs {z}", p.depth);
        }
    }
}
