//! Errors of the ORB front end.

/// What can go wrong when building an extractor or extracting features.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    /// A parameter is out of its valid range.
    #[error("invalid ORB parameter {name} = {value}: {reason}")]
    InvalidParam {
        /// The parameter's configuration key (`slam.orb.…`).
        name: String,
        /// The offending value, rendered.
        value: String,
        /// Why it is invalid.
        reason: String,
    },
    /// The pixel buffer does not match the stated size.
    #[error("image buffer of {len} bytes too small for {width}x{height} with stride {stride}")]
    ImageBuffer {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Row stride in bytes.
        stride: usize,
        /// Actual buffer length.
        len: usize,
    },
    /// The image is too small for the requested pyramid.
    #[error("image {width}x{height} too small: pyramid level {level} would be {level_width}x{level_height}, need at least {min}x{min}")]
    ImageTooSmall {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// First level that is too small.
        level: usize,
        /// That level's width.
        level_width: usize,
        /// That level's height.
        level_height: usize,
        /// Minimum side length.
        min: usize,
    },
    /// The mask does not have one byte per image pixel.
    #[error("mask has {len} bytes, expected {expected} ({width}x{height})")]
    MaskSize {
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
        /// Expected length (width × height).
        expected: usize,
        /// Actual length.
        len: usize,
    },
    /// The worker threads of a parallel extractor could not be started.
    #[error("could not start {threads} ORB extraction threads: {reason}")]
    ThreadPool {
        /// Threads asked for (`[slam.orb] threads`).
        threads: usize,
        /// The operating system's answer.
        reason: String,
    },
}
