//! sol-slam: the pseudo RGB-D SLAM (ORB front end, tracking, local map, local BA).
//!
//! Module ownership while the issue is in progress: `features/` (ORB extraction and matching)
//! is one work stream, everything else (tracking, map, optimisation) another.

pub mod features;
