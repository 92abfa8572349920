//! Keypoint undistortion, once per frame (ORB-SLAM's `UndistortKeyPoints`).
//!
//! The tracker works in *ideal* pixels: keypoints are undistorted right after extraction
//! ([`super::Frame::prepare`]), and every later stage — projection search, pose optimisation,
//! local BA, triangulation, new points from depth — uses the distortion-free pinhole
//! [`KeypointUndistorter::pinhole`] with the same K. Things that live in the *raw* image stay
//! there: depth maps (dataset or network) are sampled at the raw keypoint before it is
//! undistorted, and keyframe events are handed out in raw pixels
//! ([`KeypointUndistorter::distort_event`]) because their consumers (SDD, DCE) read raw-image
//! depth maps with the distorted camera model. With zero distortion nothing here runs.

use super::keyframe::KeyframeEvent;
use crate::error::SlamError;
use crate::features::Keypoint;
use sol_geometry::{ImageBounds, PinholeCamera};

/// The lens of a calibrated camera as the tracker needs it, computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeypointUndistorter {
    raw: PinholeCamera,
    bounds: ImageBounds,
}

impl KeypointUndistorter {
    /// Prepares undistortion for `cam` (with its distortion) and computes the undistorted image
    /// bounds; errors when the lens model does not invert over the image.
    pub fn new(cam: &PinholeCamera) -> Result<Self, SlamError> {
        Ok(Self {
            raw: *cam,
            bounds: cam.undistorted_bounds()?,
        })
    }

    /// True when the camera has distortion (otherwise every method is the identity).
    #[inline]
    pub fn is_active(&self) -> bool {
        !self.raw.distortion.is_zero()
    }

    /// The distortion-free camera the tracker's geometry uses (same K and size).
    pub fn pinhole(&self) -> PinholeCamera {
        self.raw.undistorted()
    }

    /// The region of the ideal image plane the raw image covers (the image itself without
    /// distortion): the matching grid's area and the visibility test of projected points.
    pub fn bounds(&self) -> ImageBounds {
        self.bounds
    }

    /// Replaces raw keypoint positions by their undistorted ones, in place.
    pub fn undistort(&self, keypoints: &mut [Keypoint]) {
        if !self.is_active() {
            return;
        }
        for k in keypoints {
            let (x, y) = self.raw.undistort_pixel(k.x as f64, k.y as f64);
            k.x = x as f32;
            k.y = y as f32;
        }
    }

    /// The raw (distorted) image pixel of an undistorted one.
    pub fn raw_pixel(&self, u: f32, v: f32) -> (f32, f32) {
        if !self.is_active() {
            return (u, v);
        }
        let (x, y) = self.raw.distort_pixel(u as f64, v as f64);
        (x as f32, y as f32)
    }

    /// Maps an event's (undistorted) keypoint pixels back to raw image pixels, in place.
    pub fn distort_event(&self, event: &mut KeyframeEvent) {
        if !self.is_active() {
            return;
        }
        let raw = |u: f32, v: f32| {
            let (x, y) = self.raw.distort_pixel(u as f64, v as f64);
            (x as f32, y as f32)
        };
        for m in &mut event.matches {
            (m.u_kf, m.v_kf) = raw(m.u_kf, m.v_kf);
            (m.u_nb, m.v_nb) = raw(m.u_nb, m.v_nb);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sol_geometry::Distortion;

    fn keypoint(x: f32, y: f32) -> Keypoint {
        Keypoint {
            x,
            y,
            level: 0,
            angle: 0.0,
            response: 1.0,
            size: 31.0,
        }
    }

    #[test]
    fn undistorts_and_redistorts() {
        let cam = PinholeCamera::new(458.654, 457.296, 367.215, 248.375, 752, 480)
            .unwrap()
            .with_distortion(Distortion {
                k1: -0.2834,
                k2: 0.0740,
                p1: 1.9e-4,
                p2: 1.8e-5,
                k3: 0.0,
            });
        let u = KeypointUndistorter::new(&cam).unwrap();
        assert!(u.is_active());
        assert!(u.pinhole().distortion.is_zero());
        let mut kps = [keypoint(5.0, 7.0), keypoint(367.0, 248.0)];
        u.undistort(&mut kps);
        // A corner keypoint moves outward by tens of pixels, the centre stays put.
        assert!(kps[0].x < -10.0 && kps[0].y < -5.0, "{:?}", kps[0]);
        assert!((kps[1].x - 367.0).abs() < 0.01 && (kps[1].y - 248.0).abs() < 0.01);
        assert!(u
            .bounds()
            .contains(&nalgebra::Point2::new(kps[0].x as f64, kps[0].y as f64)));
        let mut ev = KeyframeEvent {
            keyframe_seq: 1,
            neighbour_seq: 0,
            keyframe_time_s: 0.0,
            neighbour_time_s: 0.0,
            t_kf_from_neighbour: nalgebra::Isometry3::identity(),
            matches: vec![super::super::KeyframeMatch {
                u_kf: kps[0].x,
                v_kf: kps[0].y,
                depth_kf: 1.0,
                u_nb: kps[1].x,
                v_nb: kps[1].y,
                depth_nb: 1.0,
            }],
            quality: super::super::TrackQuality::default(),
        };
        u.distort_event(&mut ev);
        let m = ev.matches[0];
        assert!(
            (m.u_kf - 5.0).abs() < 1e-3 && (m.v_kf - 7.0).abs() < 1e-3,
            "{m:?}"
        );
        assert!((m.u_nb - 367.0).abs() < 1e-3 && (m.v_nb - 248.0).abs() < 1e-3);
    }

    #[test]
    fn zero_distortion_is_untouched() {
        let cam = PinholeCamera::new(585.0, 585.0, 320.0, 240.0, 640, 480).unwrap();
        let u = KeypointUndistorter::new(&cam).unwrap();
        assert!(!u.is_active());
        assert_eq!(u.bounds(), ImageBounds::of_image(640, 480));
        let mut kps = [keypoint(1.25, 2.5)];
        u.undistort(&mut kps);
        assert_eq!((kps[0].x, kps[0].y), (1.25, 2.5));
    }
}
