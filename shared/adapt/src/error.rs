//! Typed errors of the adaptation crate.

/// Errors raised by SDD, DCE, the losses and the learning loop.
#[derive(Debug, thiserror::Error)]
pub enum AdaptError {
    /// A buffer's length does not match the image size it should describe.
    #[error("buffer `{name}` has {got} elements, expected {expected} ({width}x{height})")]
    BufferSize {
        /// Which buffer.
        name: &'static str,
        /// Its length.
        got: usize,
        /// The length the image size implies.
        expected: usize,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
    /// A parameter is out of range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParam {
        /// Parameter name.
        name: &'static str,
        /// Its value, rendered.
        value: String,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// A KD-tree could not be built over a class's sparse points.
    #[error("KD-tree over {points} sparse points of class {class} failed: {message}")]
    KdTree {
        /// Semantic class.
        class: u8,
        /// Number of points.
        points: usize,
        /// kiddo's message.
        message: String,
    },
    /// A tensor operation failed.
    #[error("tensor operation `{op}` failed: {source}")]
    Tensor {
        /// What was being computed.
        op: &'static str,
        /// candle's error.
        source: candle_core::Error,
    },
    /// The optimiser failed or refused a state (e.g. a checkpoint's moments that do not fit).
    #[error("optimiser: {0}")]
    Optimizer(#[source] Box<sol_networks::NetError>),
}

impl From<sol_networks::NetError> for AdaptError {
    fn from(e: sol_networks::NetError) -> Self {
        // Boxed: the network's error is large and this one travels on every Result.
        Self::Optimizer(Box::new(e))
    }
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, AdaptError>;

/// Checks that `len == width·height·channels`.
pub(crate) fn check_len(
    name: &'static str,
    len: usize,
    width: u32,
    height: u32,
    channels: usize,
) -> Result<()> {
    let expected = width as usize * height as usize * channels;
    if len == expected {
        Ok(())
    } else {
        Err(AdaptError::BufferSize {
            name,
            got: len,
            expected,
            width,
            height,
        })
    }
}
