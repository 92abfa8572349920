//! sol-slam: the pseudo RGB-D SLAM (ORB front end, tracking, local map, local BA).
//!
//! Modules: `features/` (ORB extraction and matching), `tracking/` (the per-frame cascade,
//! relocalisation, keyframe decisions), `map/` (keyframes, points, covisibility, persistence),
//! `mapping/` (the local-mapping thread: triangulation, fusion, culling, local BA) and
//! `optim/` (pose and bundle adjustment, PnP).
//!
//! The optimisation core ([`optim`]) uses only the plain 2-D reprojection residual of the
//! paper, so a wrong global depth scale cancels.
#![warn(missing_docs)]

pub mod depth;
pub mod error;
pub mod features;
pub mod map;
pub mod mapping;
pub mod optim;
mod rng;
pub mod tracking;

pub use depth::DepthView;
pub use error::SlamError;
pub use tracking::{
    FrameReference, KeyframeEvent, KeyframeMatch, PoseSource, RestoredMap, TrackBreak,
    TrackCounters, TrackQuality, TrackResult, TrackTimings, Tracker, TrackerConfig, TrackerParams,
    TrackingState,
};
