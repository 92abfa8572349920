//! sol-geometry: rigid and similarity transforms, the pinhole camera, and trajectory alignment.
//!
//! Poses are `nalgebra::Isometry3<f64>` (camera-to-world unless a name says otherwise); this crate
//! adds the Lie-algebra maps SLAM needs ([`se3`]), the similarity type for scale-free evaluation
//! ([`sim3`]), a pinhole camera whose intrinsics follow image resizes ([`camera`]), and its
//! radial-tangential lens model ([`distortion`]): undistortion of pixels, the undistorted image
//! bounds, and precomputed remap tables that undistort whole images ([`remap`]).
//!
//! ```
//! use sol_geometry::camera::PinholeCamera;
//! let cam = PinholeCamera::new(585.0, 585.0, 320.0, 240.0, 640, 480).unwrap();
//! let net = cam.resized(224, 224);
//! assert!((net.fx - 585.0 * 224.0 / 640.0).abs() < 1e-12);
//! ```
#![warn(missing_docs)]

pub mod align;
pub mod camera;
pub mod distortion;
pub mod matrix3x4;
pub mod remap;
pub mod se3;
pub mod sim3;

pub use align::{umeyama, AlignError};
pub use camera::{CameraError, ImageBounds, PinholeCamera};
pub use distortion::Distortion;
pub use matrix3x4::{isometry_from_3x4, isometry_to_3x4, PoseBlockError};
pub use nalgebra::{Isometry3, Matrix3, Matrix4, Point2, Point3, UnitQuaternion, Vector3};
pub use remap::{RemapError, RemapTable};
pub use sim3::Sim3;
