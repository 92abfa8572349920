//! The camera's calibration as a message: what a consumer needs to interpret the frames (size,
//! intrinsics, lens distortion, depth factor, rate, where the frames come from).
//!
//! The camera service publishes one [`CameraInfo`] on `camera/info` before its first frame and
//! again whenever the calibration changes; the topic keeps the last sample (iceoryx2 history),
//! so a consumer that subscribes later — a restarted SLAM or depth service — gets it too.

use crate::impl_header;
use iceoryx2::prelude::ZeroCopySend;
use sol_geometry::{CameraError, Distortion, PinholeCamera};

/// Bytes of [`CameraInfo::source`] (a longer source string is cut at a character boundary).
pub const SOURCE_BYTES: usize = 256;

/// Lens model of [`CameraInfo::distortion`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("sol::DistortionModel")]
pub enum DistortionModel {
    /// Ideal pinhole (rectified images): every coefficient is 0.
    #[default]
    None = 0,
    /// Radial-tangential (Brown–Conrady, OpenCV order `k1 k2 p1 p2 k3`).
    RadialTangential = 1,
}

/// What delivers the frames (decides e.g. which trajectory formats the SLAM writes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("sol::SourceKind")]
pub enum SourceKind {
    /// Not said.
    #[default]
    Unknown = 0,
    /// TUM RGB-D folder.
    Tum = 1,
    /// KITTI odometry sequence.
    KittiOdometry = 2,
    /// KITTI raw drive.
    KittiRaw = 3,
    /// A plain folder of images.
    ImageFolder = 4,
    /// ASL / EuRoC folder.
    Euroc = 5,
    /// Raw frames on a pipe (stdin or a FIFO).
    Pipe = 6,
    /// A V4L2 camera.
    V4l2 = 7,
}

/// Calibration of the frames on `camera/frames` (fixed size, 400 bytes).
#[repr(C)]
#[derive(Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("sol::CameraInfo")]
pub struct CameraInfo {
    /// Calibration version of this publisher: 1 for its first sample, incremented when it
    /// publishes a different calibration (with `origin` it names the calibration).
    pub version: u64,
    /// CLOCK_MONOTONIC ns at publish (stamped by the transport).
    pub publish_ns: u64,
    /// Random id of the publisher instance (stamped by the transport).
    pub origin: u64,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Distortion coefficients in OpenCV order `k1 k2 p1 p2 k3` (all 0 for
    /// [`DistortionModel::None`]).
    pub distortion: [f64; 5],
    /// Depth PNG value per metre of the source's sensor depth.
    pub depth_factor: f64,
    /// Nominal frame rate of the source, Hz (before `run.frame_stride`).
    pub rate_hz: f64,
    /// Frames in the source (0 = unbounded, a live source).
    pub frames: u64,
    /// Image width the intrinsics refer to.
    pub width: u32,
    /// Image height the intrinsics refer to.
    pub height: u32,
    /// Lens model of `distortion`.
    pub distortion_model: DistortionModel,
    /// What delivers the frames.
    pub source_kind: SourceKind,
    /// Bytes of `source` in use.
    pub source_len: u32,
    /// Explicit padding, keep 0.
    pub reserved: u32,
    /// Where the frames come from (dataset folder, pipe), UTF-8, `source_len` bytes used.
    pub source: [u8; SOURCE_BYTES],
}
impl_header!(CameraInfo, version);

impl Default for CameraInfo {
    fn default() -> Self {
        Self {
            version: 0,
            publish_ns: 0,
            origin: 0,
            fx: 0.0,
            fy: 0.0,
            cx: 0.0,
            cy: 0.0,
            distortion: [0.0; 5],
            depth_factor: 0.0,
            rate_hz: 0.0,
            frames: 0,
            width: 0,
            height: 0,
            distortion_model: DistortionModel::None,
            source_kind: SourceKind::Unknown,
            source_len: 0,
            reserved: 0,
            source: [0; SOURCE_BYTES],
        }
    }
}

impl core::fmt::Debug for CameraInfo {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("CameraInfo")
            .field("version", &self.version)
            .field("origin", &self.origin)
            .field("size", &(self.width, self.height))
            .field("fx", &self.fx)
            .field("fy", &self.fy)
            .field("cx", &self.cx)
            .field("cy", &self.cy)
            .field("distortion_model", &self.distortion_model)
            .field("distortion", &self.distortion)
            .field("depth_factor", &self.depth_factor)
            .field("rate_hz", &self.rate_hz)
            .field("frames", &self.frames)
            .field("source_kind", &self.source_kind)
            .field("source", &self.source())
            .finish()
    }
}

impl CameraInfo {
    /// The calibration of `camera` (model [`DistortionModel::None`] when its distortion is
    /// zero); the other fields at their defaults.
    pub fn from_camera(camera: &PinholeCamera) -> Self {
        let d = camera.distortion;
        Self {
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
            width: camera.width,
            height: camera.height,
            distortion: [d.k1, d.k2, d.p1, d.p2, d.k3],
            distortion_model: if d.is_zero() {
                DistortionModel::None
            } else {
                DistortionModel::RadialTangential
            },
            ..Self::default()
        }
    }

    /// The camera the message describes, validated as any calibration
    /// ([`PinholeCamera::new`]); distortion applied for [`DistortionModel::RadialTangential`].
    pub fn camera(&self) -> Result<PinholeCamera, CameraError> {
        let cam = PinholeCamera::new(self.fx, self.fy, self.cx, self.cy, self.width, self.height)?;
        if self.distortion_model == DistortionModel::None {
            return Ok(cam);
        }
        let [k1, k2, p1, p2, k3] = self.distortion;
        let d = Distortion { k1, k2, p1, p2, k3 };
        for (field, value) in d.named() {
            if !value.is_finite() {
                return Err(CameraError::DistortionCoefficient { field, value });
            }
        }
        Ok(cam.with_distortion(d))
    }

    /// Stores `source` (cut at the last character boundary within [`SOURCE_BYTES`]).
    pub fn set_source(&mut self, source: &str) {
        let mut n = source.len().min(SOURCE_BYTES);
        while !source.is_char_boundary(n) {
            n -= 1;
        }
        self.source = [0; SOURCE_BYTES];
        self.source[..n].copy_from_slice(&source.as_bytes()[..n]);
        self.source_len = n as u32;
    }

    /// The source string (invalid UTF-8 from a foreign publisher is replaced, not trusted).
    pub fn source(&self) -> String {
        let n = (self.source_len as usize).min(SOURCE_BYTES);
        String::from_utf8_lossy(&self.source[..n]).into_owned()
    }

    /// True when `other` describes the same calibration and source (version, origin and publish
    /// time aside): a restarted camera re-announcing its calibration is no change.
    pub fn same_calibration(&self, other: &CameraInfo) -> bool {
        let strip = |m: &CameraInfo| CameraInfo {
            version: 0,
            publish_ns: 0,
            origin: 0,
            ..*m
        };
        strip(self) == strip(other)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn layout_has_no_implicit_padding() {
        assert_eq!(size_of::<DistortionModel>(), 4);
        assert_eq!(size_of::<SourceKind>(), 4);
        assert_eq!(align_of::<CameraInfo>(), 8);
        assert_eq!(offset_of!(CameraInfo, distortion), 56);
        assert_eq!(offset_of!(CameraInfo, frames), 112);
        assert_eq!(offset_of!(CameraInfo, width), 120);
        assert_eq!(offset_of!(CameraInfo, reserved), 140);
        assert_eq!(offset_of!(CameraInfo, source), 144);
        assert_eq!(size_of::<CameraInfo>(), 144 + SOURCE_BYTES);
    }

    #[test]
    fn camera_round_trips_with_and_without_distortion() {
        let pinhole = PinholeCamera::new(585.0, 585.0, 320.0, 240.0, 640, 480).unwrap();
        let m = CameraInfo::from_camera(&pinhole);
        assert_eq!(m.distortion_model, DistortionModel::None);
        assert_eq!(m.camera().unwrap(), pinhole);
        let lens = PinholeCamera::new(458.654, 457.296, 367.215, 248.375, 752, 480)
            .unwrap()
            .with_distortion(Distortion {
                k1: -0.28340811,
                k2: 0.07395907,
                p1: 0.00019359,
                p2: 1.76187114e-05,
                k3: 0.0,
            });
        let m = CameraInfo::from_camera(&lens);
        assert_eq!(m.distortion_model, DistortionModel::RadialTangential);
        assert_eq!(m.camera().unwrap(), lens);
        // A sample that does not describe a camera is an error, not a camera.
        let bad = CameraInfo { fx: -1.0, ..m };
        assert!(bad.camera().is_err());
        let bad = CameraInfo {
            distortion: [f64::NAN, 0.0, 0.0, 0.0, 0.0],
            ..m
        };
        assert!(matches!(
            bad.camera(),
            Err(CameraError::DistortionCoefficient { field: "k1", .. })
        ));
    }

    #[test]
    fn source_is_cut_at_a_character_boundary() {
        let mut m = CameraInfo::default();
        m.set_source("data/7scenes-redkitchen");
        assert_eq!(m.source(), "data/7scenes-redkitchen");
        let long = "é".repeat(200); // 400 bytes, 2 per character
        m.set_source(&long);
        assert_eq!(m.source_len as usize, SOURCE_BYTES);
        assert_eq!(m.source(), "é".repeat(SOURCE_BYTES / 2));
        m.set_source("ab");
        assert_eq!(m.source(), "ab");
        assert!(m.source[2..].iter().all(|&b| b == 0));
    }

    #[test]
    fn same_calibration_ignores_transport_fields_only() {
        let cam = PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let a = CameraInfo {
            version: 1,
            origin: 7,
            publish_ns: 3,
            ..CameraInfo::from_camera(&cam)
        };
        let b = CameraInfo {
            version: 2,
            origin: 9,
            publish_ns: 5,
            ..a
        };
        assert!(a.same_calibration(&b));
        assert!(!a.same_calibration(&CameraInfo { cx: 321.0, ..a }));
        let mut c = a;
        c.set_source("other");
        assert!(!a.same_calibration(&c));
    }
}
