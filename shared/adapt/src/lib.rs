//! sol-adapt: online adaptation of the depth network (paper §III-C–E, §IV-A).
//!
//! The SLAM's keyframes and poses supervise the refiners of R-DepthNet:
//! - [`stop`]: the stop-learning rule (EMA of the loss, variance over a window).
//!
//! Everything here runs in one process; the depth service wraps it in a thread.
#![warn(missing_docs)]

pub mod stop;

pub use stop::{StopDecision, StopParams, StopRule};
