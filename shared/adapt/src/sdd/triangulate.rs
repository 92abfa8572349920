//! Two-view midpoint triangulation of matched pixels into sparse depth of the keyframe.
//!
//! The paper (eq. 4) picks the point minimising the sum of squared distances to the two camera
//! rays; for two rays that is exactly the midpoint of their common perpendicular, which is
//! what [`triangulate`] computes in closed form.

use nalgebra::{Isometry3, Vector3};
use sol_geometry::camera::PinholeCamera;

/// One 2-D correspondence: pixel in the keyframe (target, t) and in its neighbour (source, t−1).
/// Pixels are raw image pixels (as the SLAM's keyframe events carry them); a distorted
/// `camera` undistorts them into rays and distorts the reprojection check.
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
    /// Largest reprojection error of the midpoint in either view, pixels (0 = no check).
    pub max_reproj_px: f64,
    /// Points whose depth is below `median / r` or above `median · r` of the pair's accepted
    /// points are dropped (0 = no check): a near-degenerate baseline or a wrong match can put
    /// a point at a tiny depth, whose inverse then dominates `L_d` (seen live: L_d ≈ 490).
    pub max_depth_ratio: f64,
}

impl Default for TriangulationParams {
    fn default() -> Self {
        Self {
            min_parallax_deg: 1.0,
            min_depth: 1e-3,
            max_reproj_px: 2.0,
            max_depth_ratio: 4.0,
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
    /// Rejected: reprojection error above `max_reproj_px`.
    pub reprojection: usize,
    /// Rejected: depth too far from the pair's median (`max_depth_ratio`).
    pub depth_outlier: usize,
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
                if params.max_reproj_px > 0.0
                    && reprojection_px(camera, t_kf_from_nb, &x, (u1, v1), (u2, v2))
                        > params.max_reproj_px
                {
                    stats.reprojection += 1;
                    continue;
                }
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
    if params.max_depth_ratio > 0.0 && !out.is_empty() {
        let mut z: Vec<f32> = out.iter().map(|p| p.depth).collect();
        let mid = z.len() / 2;
        let med = *z.select_nth_unstable_by(mid, f32::total_cmp).1 as f64;
        let (lo, hi) = (med / params.max_depth_ratio, med * params.max_depth_ratio);
        let before = out.len();
        out.retain(|p| (lo..=hi).contains(&(p.depth as f64)));
        stats.depth_outlier = before - out.len();
        stats.accepted = out.len();
    }
    stats
}

/// Largest pixel distance between the midpoint's projections and the two matched pixels.
fn reprojection_px(
    camera: &PinholeCamera,
    t_kf_from_nb: &Isometry3<f64>,
    x: &Vector3<f64>,
    kf: (f64, f64),
    nb: (f64, f64),
) -> f64 {
    let err = |p: nalgebra::Point3<f64>, (u, v): (f64, f64)| {
        let (pu, pv) = if camera.distortion.is_zero() {
            (
                camera.fx * p.x / p.z + camera.cx,
                camera.fy * p.y / p.z + camera.cy,
            )
        } else {
            // Raw pixels: project through the lens, as the rays came from `camera.ray`.
            match camera.project(&p) {
                Some(q) => (q.x, q.y),
                None => return f64::INFINITY,
            }
        };
        ((pu - u).powi(2) + (pv - v).powi(2)).sqrt()
    };
    let p_kf = nalgebra::Point3::from(*x);
    err(p_kf, kf).max(err(t_kf_from_nb.inverse() * p_kf, nb))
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

    /// A wrong match that triangulates far off the rays (reprojection) and an exact point at a
    /// depth far below the others (depth ratio) are both rejected; the rest are kept.
    #[test]
    fn rejects_reprojection_and_depth_outliers() {
        let cam = cam();
        let t_kf_from_nb =
            Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.0), UnitQuaternion::identity());
        let t_nb_from_kf = t_kf_from_nb.inverse();
        let mut matches = Vec::new();
        let pts = [
            (0.1, 0.2, 2.0),
            (-0.5, 0.1, 3.0),
            (0.4, -0.3, 2.5),
            (0.0, 0.1, 2.2),
            (0.01, 0.0, 0.3),
        ];
        for (x, y, z) in pts {
            let p = Point3::new(x, y, z);
            let (a, b) = (
                cam.project(&p).unwrap(),
                cam.project(&(t_nb_from_kf * p)).unwrap(),
            );
            matches.push(PixelMatch {
                u_kf: a.x as f32,
                v_kf: a.y as f32,
                u_nb: b.x as f32,
                v_nb: b.y as f32,
            });
        }
        // Vertical disparity: the rays miss each other by many pixels.
        let mut bad = matches[0];
        bad.v_nb += 30.0;
        matches.push(bad);
        let mut out = Vec::new();
        let s = triangulate(
            &cam,
            &t_kf_from_nb,
            &matches,
            &TriangulationParams::default(),
            &mut out,
        );
        assert_eq!(
            (s.accepted, s.reprojection, s.depth_outlier),
            (4, 1, 1),
            "{s:?}"
        );
        assert!(out.iter().all(|p| p.depth > 1.0));
        let off = TriangulationParams {
            max_reproj_px: 0.0,
            max_depth_ratio: 0.0,
            ..Default::default()
        };
        assert_eq!(
            triangulate(&cam, &t_kf_from_nb, &matches, &off, &mut out).accepted,
            6
        );
    }
}
