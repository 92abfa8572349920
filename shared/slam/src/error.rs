//! Errors of the SLAM library.

use crate::features::FeatureError;

/// Errors raised by the tracker for bad input (never for a tracking failure, which is a state).
#[derive(Debug, thiserror::Error)]
pub enum SlamError {
    /// ORB extraction rejected the image or mask.
    #[error("feature extraction failed on frame {seq}: {source}")]
    Features {
        /// Frame sequence number.
        seq: u64,
        /// Underlying error.
        source: FeatureError,
    },
    /// The image size differs from the camera the tracker was built for.
    #[error("frame {seq} is {width}x{height}, the camera is {cam_width}x{cam_height}")]
    ImageSize {
        /// Frame sequence number.
        seq: u64,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
        /// Camera width.
        cam_width: u32,
        /// Camera height.
        cam_height: u32,
    },
    /// A depth map's buffer does not match its stated size.
    #[error("depth map is {width}x{height} but holds {len} values")]
    DepthSize {
        /// Stated width.
        width: usize,
        /// Stated height.
        height: usize,
        /// Buffer length.
        len: usize,
    },
    /// A parameter is out of range.
    #[error("invalid tracker parameter {name} = {value}: {reason}")]
    Param {
        /// The parameter's configuration key (`slam.tracker.…`).
        name: String,
        /// Its value, rendered.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// The camera's lens model cannot serve the tracker (its distortion does not invert over
    /// the image).
    #[error("camera calibration unusable for tracking: {0}")]
    Camera(#[from] sol_geometry::CameraError),
    /// A restored map cannot be used (see [`crate::Tracker::restore_map`]).
    #[error("cannot restore the map: {0}")]
    Restore(String),
    /// The local-mapping thread is gone (it panicked or was shut down).
    #[error("local mapping thread stopped")]
    MapperGone,
}
