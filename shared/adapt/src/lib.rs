//! sol-adapt: online adaptation of the depth network (paper §III-C–E, §IV-A).
//!
//! The SLAM's keyframes and poses supervise the refiners of R-DepthNet:
//! - [`adapter`]: the learning loop (buffer, batch 4, Adam on the refiners, lr schedule).
//! - [`monitor`]: the supervisor's stop-rule application and `loss.csv` writer.
//! - [`sample`]: one keyframe pair → SDD + DCE → a buffered training sample.
//! - [`gate`]: which keyframe pairs may supervise (tracking quality, parallax, recoveries).
//! - [`guard`]: the regression guard (held-out pairs score candidate, accepted and frozen
//!   refiners; only a better candidate is published, else the learner rolls back).
//! - [`dce`]: dynamic consistency enhancement — W_s, M_sc, M_gc and M.
//! - [`loss`]: the differentiable loss W_s·L_p + λ1·L_s + M·(λ2·L_g + λ3·L_d) with bilinear warping.
//! - [`sdd`]: sparse depth from two-view triangulation, densified per grid cell and class.
//! - [`labels`]: segmentation labels of a pair, made on the learner's thread.
//! - [`worker`]: the learning thread of the depth service (jobs in; losses and weights out).
//! - [`phases`]: CPU, run-queue and wall time of the learner per phase of its loop.
//! - [`stop`]: the stop-learning rule (EMA of the loss, variance over a window).
//! - [`wire`]: a keyframe job as versioned bytes, for a learner in another process or host.
//!
//! Everything here runs in one process; the depth service wraps it in a thread.
#![warn(missing_docs)]

pub mod adapter;
pub mod dce;
pub mod error;
pub mod gate;
pub mod guard;
pub mod labels;
pub mod loss;
pub mod monitor;
pub mod phases;
pub mod refined_net;
pub mod sample;
pub mod sdd;
pub mod stop;
#[cfg(test)]
mod test_util;
pub mod wire;
pub mod worker;

pub use adapter::{Adapter, AdapterParams, LossTerms, StepReport, TrainableDepth};
pub use error::{AdaptError, Result};
pub use gate::{GateCounts, GateParams, GateReason, PoseQuality, PoseTrust, SupervisionGate};
pub use guard::{GuardDecision, GuardParams, GuardReport, GuardScore, RegressionGuard};
pub use labels::{FrameLabeller, FrameLabels, FullFrame, LabelCache};
pub use monitor::{LearningMonitor, LossRow, LOSS_CSV_HEADER};
pub use sample::{sparse_rel_error, PairInputs, Sample, SampleBuilder, SampleOptions, SparseDepth};

pub use stop::{StopDecision, StopParams, StopRule};
pub use worker::{AdaptEvent, AdaptJob, AdaptWorker, SnapshotDepth, WorkerParams};
