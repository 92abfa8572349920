//! sol-ipc: the zero-copy shared-memory transport of sol, on iceoryx2 0.10.
//!
//! - [`IpcNode::new`]`(run_id, node_name)`: every resource of a run carries the run id — service
//!   names are `sol/<run_id>/<topic>` ([`topics`]) and every shared-memory / iceoryx2 file has the
//!   prefix `sol_<run_id>_`, so two runs on one machine never see each other and a run's
//!   leftovers can be found and removed ([`cleanup`]).
//! - [`DeliveryMode`]: `Latest` (safe overflow, buffer 1, history 1 — realtime) or
//!   `Lossless { buffer }` (no overflow, the publisher waits — lockstep), `Queue` for control.
//! - [`Publisher`]: loan an uninitialised slice in shared memory, fill it in place, send; the
//!   transport stamps `origin` and `publish_ns` and notifies the paired event service.
//! - [`Subscriber::recv_timeout`] blocks on that event (no polling), records publish→receive
//!   latency ([`stats::LatencyHistogram`]) and detects a restarted publisher by `origin`.
//! - Pitfalls handled (each has a test in `tests/`): a subscriber that appears after a sample was
//!   sent only gets the history once the publisher updates its connections
//!   ([`Publisher::update_connections`], [`Publisher::wait_for_subscribers`]); a lossless
//!   publisher blocked on a subscriber killed with a full buffer removes dead nodes while
//!   waiting and goes on; restarted publishers are recognised by origin.
//! - [`liveness`] and [`signals`]: the process-wide progress counter and shutdown flag that
//!   blocking waits honour.
//!
//! The transport knows nothing of the run configuration, command lines or logging: the service
//! runtime (`sol-runtime`: arguments, heartbeats, control, stats and state files, scheduling,
//! topic options from the config) is built on it.
//!
//! ```no_run
//! use sol_ipc::{IpcNode, TopicOptions, DeliveryMode, topics};
//! use sol_messages::{FrameHeader, PixelFormat};
//! use std::time::Duration;
//! let opts = TopicOptions::new(DeliveryMode::Latest);
//! let cam = IpcNode::new("r1", "camera").unwrap();
//! let publisher = cam.publisher::<FrameHeader, u8>(topics::FRAMES, &opts).unwrap();
//! let slam = IpcNode::new("r1", "slam").unwrap();
//! let mut sub = slam.subscriber::<FrameHeader, u8>(topics::FRAMES, &opts).unwrap();
//! let mut loan = publisher.loan(640 * 480).unwrap();
//! *loan.header_mut() = FrameHeader { seq: 0, width: 640, height: 480, stride: 640,
//!     format: PixelFormat::Gray8, ..Default::default() };
//! loan.payload_filled(0).fill(128);
//! loan.send().unwrap();
//! if let Some(frame) = sub.recv_timeout(Duration::from_millis(100)).unwrap() {
//!     assert_eq!(frame.payload().len(), 640 * 480);
//! }
//! ```
#![warn(missing_docs)]

pub mod cleanup;
pub mod clock;
mod error;
mod fixed;
pub mod liveness;
mod node;
mod options;
mod ports;
mod publisher;
pub mod signals;
pub mod stats;
mod subscriber;
pub mod topics;

pub use error::IpcError;
pub use fixed::{MsgPublisher, MsgSubscriber};
pub use node::{new_run_id, run_config, run_prefix, service_name, validate_run_id, IpcNode};
pub use options::{DeliveryMode, TopicOptions};
pub use publisher::{Loan, Publisher};
pub use subscriber::{Observation, OriginTracker, Received, Subscriber};
