//! sol-runtime: what every sol service binary runs on, above the transport (`sol-ipc`).
//!
//! - [`service`]: command-line arguments ([`service::ServiceArgs`]), logging, the control
//!   topic, the stats file and persisted state ([`service::ServiceContext`]);
//! - [`heartbeat`]: heartbeats from a thread of their own, carrying the main loop's progress;
//! - [`options`]: topic options from the run configuration;
//! - [`camera_info`]: the camera's calibration as a message, which late subscribers
//!   (restarted services) get from the topic's history;
//! - [`lockstep`]: acknowledgements for lockstep pacing;
//! - [`sched`], [`procfs`], [`alloc`]: the CPU budget (threads, affinity, scheduling class),
//!   per-thread CPU time from `/proc`, and allocator settings.
#![warn(missing_docs)]

pub mod alloc;
pub mod camera_info;
pub mod heartbeat;
pub mod lockstep;
pub mod options;
pub mod procfs;
pub mod sched;
pub mod service;
