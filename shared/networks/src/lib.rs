//! sol-networks: the networks of sol in candle on the CPU — R-DepthNet (FastDepth with
//! low-rank refiners) and the DeepLab segmenters — with fast custom kernels.
//!
//! See the README section at the end of this doc for the public API.
#![warn(missing_docs)]

pub mod adam;
pub mod checkpoint;
pub mod error;
pub mod fastdepth;
pub mod graph;
pub mod instances;
pub mod kernels;
pub mod layers;
pub mod ops;
pub mod preprocess;
pub mod refined_ops;
pub mod refiner;
pub mod segmenter;
pub mod weights;

pub use adam::{Adam, AdamParams};
pub use checkpoint::RefinerState;
pub use error::{NetError, Result};
pub use fastdepth::{DepthMap, DepthNet};
pub use instances::Instance;
pub use preprocess::{ImageRef, PixelLayout};
pub use refiner::RefinerInit;
pub use segmenter::{Segmentation, Segmenter};
