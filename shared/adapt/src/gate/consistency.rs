//! Does the pair's relative pose explain the pair's own feature matches?
//!
//! The tracker's quality fields (inliers, RMSE, state) describe how well a pose fits the map,
//! not whether the relative pose handed to the learner is right: a pose that is off by a few
//! degrees after a bad relocalisation, a wrong loop or a map drift can still have many
//! inliers. What the pose must do, whatever produced it, is put every matched keypoint of
//! the neighbour on the epipolar line of its keyframe keypoint. [`epipolar_residual_px`]
//! measures that: the median Sampson distance of the pair's matches under the pose
//! (first-order geometric distance, both images, in pixels of the matches' camera, lens
//! undistorted through [`PinholeCamera::ray`]). A median is robust to the wrong matches
//! any matcher lets through, so one bad feature does not refuse a pair; a rotation error
//! moves most of them.
//!
//! What it cannot see: an error that moves points *along* their epipolar lines (for a
//! translation-only baseline, a rotation error about the axis orthogonal to both the
//! baseline and the viewing direction mostly does); such a pair only changes the depth
//! scale pattern and passes.

use nalgebra::{Isometry3, Matrix3, Vector3};
use sol_geometry::camera::PinholeCamera;

/// Fewest matches with a finite residual needed to judge a pair (fewer: `None`).
pub const MIN_RESIDUALS: usize = 8;

/// One correspondence of the pair, raw pixels of the judging camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Keyframe pixel u.
    pub u_kf: f32,
    /// Keyframe pixel v.
    pub v_kf: f32,
    /// Neighbour pixel u.
    pub u_nb: f32,
    /// Neighbour pixel v.
    pub v_nb: f32,
}

/// Median Sampson distance (pixels of `camera`) of `matches` under `t_t_from_s` (neighbour
/// camera → keyframe camera). `None` when the baseline is too short to define epipolar
/// lines (pure rotation) or fewer than [`MIN_RESIDUALS`] matches give a finite residual.
/// `scratch` is reused.
pub fn epipolar_residual_px(
    camera: &PinholeCamera,
    t_t_from_s: &Isometry3<f64>,
    matches: impl Iterator<Item = Correspondence>,
    scratch: &mut Vec<f64>,
) -> Option<f64> {
    scratch.clear();
    let t = t_t_from_s.translation.vector;
    let norm = t.norm();
    if norm.is_nan() || norm <= 1e-9 {
        return None;
    }
    // E maps a neighbour ray to the keyframe's epipolar line: x_tᵀ E x_s = 0, E = [t]× R.
    let e: Matrix3<f64> = (t / norm).cross_matrix() * t_t_from_s.rotation.to_rotation_matrix();
    let focal = (camera.fx * camera.fy).sqrt();
    for m in matches {
        let xt = camera.ray(m.u_kf as f64, m.v_kf as f64);
        let xs = camera.ray(m.u_nb as f64, m.v_nb as f64);
        if let Some(d) = sampson(&e, &xt, &xs) {
            scratch.push(d * focal);
        }
    }
    if scratch.len() < MIN_RESIDUALS {
        return None;
    }
    let mid = scratch.len() / 2;
    let (_, m, _) = scratch.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}

/// Sampson distance of one correspondence (normalised image units); `None` if undefined.
fn sampson(e: &Matrix3<f64>, xt: &Vector3<f64>, xs: &Vector3<f64>) -> Option<f64> {
    let (l_t, l_s) = (e * xs, e.transpose() * xt);
    let num = xt.dot(&l_t);
    let den = l_t.x * l_t.x + l_t.y * l_t.y + l_s.x * l_s.x + l_s.y * l_s.y;
    let d = (num * num / den).sqrt();
    (den > 0.0 && d.is_finite()).then_some(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn cam() -> PinholeCamera {
        PinholeCamera::new(525.0, 525.0, 319.5, 239.5, 640, 480).unwrap()
    }

    /// Exact matches of a scene 1.5–4 m deep seen from two poses with a general baseline.
    fn pair() -> (Isometry3<f64>, Vec<Correspondence>) {
        let t_t_from_s = Isometry3::from_parts(
            Translation3::new(0.12, -0.04, 0.05),
            UnitQuaternion::from_euler_angles(0.03, -0.06, 0.02),
        );
        let (c, t_s_from_t) = (cam(), t_t_from_s.inverse());
        let mut m = Vec::new();
        for i in 0..60 {
            let (u, v) = (40.0 + 9.0 * i as f64, 30.0 + (i * 37 % 420) as f64);
            let z = 1.5 + 2.5 * ((i * 13 % 17) as f64 / 16.0);
            let p = c.unproject(u, v, z);
            let Some(q) = c.project(&(t_s_from_t * p)) else {
                continue;
            };
            m.push(Correspondence {
                u_kf: u as f32,
                v_kf: v as f32,
                u_nb: q.x as f32,
                v_nb: q.y as f32,
            });
        }
        (t_t_from_s, m)
    }

    #[test]
    fn exact_pair_has_no_residual() {
        let (t, m) = pair();
        let r = epipolar_residual_px(&cam(), &t, m.iter().copied(), &mut Vec::new()).unwrap();
        assert!(r < 0.01, "{r}");
    }

    /// The same matches under the pose rotated by 5° (about y, the poison bench's error, and
    /// about x) are many pixels off their epipolar lines.
    #[test]
    fn five_degree_rotation_error_shows() {
        let (t, m) = pair();
        for axis in [Vector3::y_axis(), Vector3::x_axis()] {
            let err = UnitQuaternion::from_axis_angle(&axis, 5f64.to_radians());
            let bad = Isometry3::from_parts(Default::default(), err) * t;
            let r = epipolar_residual_px(&cam(), &bad, m.iter().copied(), &mut Vec::new());
            assert!(r.unwrap() > 5.0, "{r:?}");
        }
    }

    #[test]
    fn a_few_wrong_matches_do_not_move_the_median() {
        let (t, mut m) = pair();
        let n = m.len();
        m.iter_mut().take(n / 4).for_each(|c| c.v_nb += 40.0);
        let r = epipolar_residual_px(&cam(), &t, m.iter().copied(), &mut Vec::new()).unwrap();
        assert!(r < 0.01, "{r}");
    }

    #[test]
    fn undefined_without_baseline_or_matches() {
        let (t, m) = pair();
        let rot = Isometry3::from_parts(Default::default(), t.rotation);
        let mut s = Vec::new();
        assert!(epipolar_residual_px(&cam(), &rot, m.iter().copied(), &mut s).is_none());
        let few = m.iter().take(MIN_RESIDUALS - 1).copied();
        assert!(epipolar_residual_px(&cam(), &t, few, &mut s).is_none());
    }

    /// A point and a focal length scaled together give the same pixel residual scaled: the
    /// residual is in pixels of the camera it is given.
    #[test]
    fn residual_is_in_pixels_of_the_camera() {
        let (t, m) = pair();
        let err = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 2f64.to_radians());
        let bad = Isometry3::from_parts(Default::default(), err) * t;
        let full = epipolar_residual_px(&cam(), &bad, m.iter().copied(), &mut Vec::new());
        let half_cam = cam().resized(320, 240);
        let half = m.iter().map(|c| Correspondence {
            u_kf: (c.u_kf + 0.5) / 2.0 - 0.5,
            v_kf: (c.v_kf + 0.5) / 2.0 - 0.5,
            u_nb: (c.u_nb + 0.5) / 2.0 - 0.5,
            v_nb: (c.v_nb + 0.5) / 2.0 - 0.5,
        });
        let half = epipolar_residual_px(&half_cam, &bad, half, &mut Vec::new());
        let (f, h) = (full.unwrap(), half.unwrap());
        assert!((h / f - 0.5).abs() < 0.02, "{f} {h}");
    }
}
