//! Error type of the crate: every variant names the file and, where relevant, the tensor.

use std::path::PathBuf;

/// Errors raised while loading, running or checkpointing a network.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// A model file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// File that failed.
        path: PathBuf,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// A model file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// File that failed.
        path: PathBuf,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// A file was malformed (JSON, safetensors header, ...).
    #[error("malformed {path}: {message}")]
    Format {
        /// File that failed.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// A tensor the architecture needs is absent from the weights file.
    #[error("{path}: tensor `{tensor}` is missing")]
    MissingTensor {
        /// Weights file.
        path: PathBuf,
        /// Tensor name.
        tensor: String,
    },
    /// A tensor has a different shape or dtype than the architecture expects.
    #[error(
        "{path}: tensor `{tensor}` has shape {found:?} (dtype {dtype}), expected {expected:?} f32"
    )]
    TensorShape {
        /// Weights file.
        path: PathBuf,
        /// Tensor name.
        tensor: String,
        /// Shape found in the file.
        found: Vec<usize>,
        /// Dtype found in the file.
        dtype: String,
        /// Shape the architecture expects.
        expected: Vec<usize>,
    },
    /// `graph.json` does not describe the architecture this crate implements.
    #[error("{path}: op {index}: {message}")]
    Graph {
        /// The graph file.
        path: PathBuf,
        /// Index of the offending op.
        index: usize,
        /// What did not match.
        message: String,
    },
    /// Optimiser state that does not fit the optimiser's variables (names or shapes).
    #[error("optimiser state does not match its variables: {0}")]
    OptimizerMismatch(String),
    /// A refiner checkpoint belongs to another base model, rank or layout.
    #[error("refiner checkpoint {path} does not fit this network: {reason}")]
    CheckpointMismatch {
        /// Checkpoint file.
        path: PathBuf,
        /// Why it was refused.
        reason: String,
    },
    /// An input image or tensor has an unusable size or layout.
    #[error("invalid input: {0}")]
    Input(String),
    /// A configuration value is out of range.
    #[error("invalid network config: {0}")]
    Config(String),
    /// An error from candle while running the network.
    #[error("tensor error: {0}")]
    Candle(#[from] candle_core::Error),
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, NetError>;
