//! `[slam]` section of the run configuration.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Settings of the `[slam]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SlamConfig {
    /// ORB extraction and matching parameters.
    pub orb: crate::orb::OrbConfig,
    /// Newest depth map accepted for a frame, in frames behind it (realtime mode; tracking never
    /// waits for depth it does not need — only initialisation and keyframes use depth).
    pub max_depth_age_frames: u64,
    /// Lockstep mode: how long to wait for the exact frame's depth map before going on without.
    pub lockstep_depth_timeout_ms: u64,
    /// Tracking and local-mapping parameters (`[slam.tracker]`).
    pub tracker: crate::tracker::TrackerConfig,
    /// Use dynamic masks (labels topic, kind DynamicMask) to exclude features.
    pub use_masks: bool,
    /// Save the map (`<out>/state/slam-map.bin`, atomic, written off the tracking thread)
    /// after every this many keyframes (and at least a tenth of the map's keyframe count, so a
    /// growing map is not re-encoded too often), so a restarted SLAM service relocalises
    /// against it and continues in the same world frame instead of starting a new map.
    /// 0 = never.
    pub map_save_every_keyframes: u32,
    /// Realtime mode with predicted depth: the SLAM asks the depth service for the frames it
    /// needs (`slam/depth_requests`, the frame's pixels attached) — a keyframe candidate, and
    /// a frame while it has no map and no depth — and makes a keyframe only from a frame with
    /// its own depth map: the keyframe waits (tracking goes on) until that map arrives.
    /// false = keyframes use the newest depth at most `max_depth_age_frames` old, as in
    /// lockstep-less runs before. Ignored in lockstep (every frame has its own depth) and with
    /// the camera's dataset depth.
    pub depth_on_demand: bool,
    /// How many frames a keyframe candidate waits for its depth before it is given up (the
    /// tracker then decides again on a later frame, which asks again).
    pub keyframe_depth_wait_frames: u64,
}

impl Default for SlamConfig {
    fn default() -> Self {
        Self {
            orb: Default::default(),
            max_depth_age_frames: 3,
            lockstep_depth_timeout_ms: 5000,
            tracker: Default::default(),
            use_masks: true,
            map_save_every_keyframes: 5,
            depth_on_demand: true,
            keyframe_depth_wait_frames: 30,
        }
    }
}

impl SlamConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        self.orb.validate(origin)?;
        self.tracker.validate(origin)?;
        if self.lockstep_depth_timeout_ms == 0 {
            return Err(crate::invalid(
                origin,
                "slam.lockstep_depth_timeout_ms",
                0,
                "must be positive",
            ));
        }
        if self.keyframe_depth_wait_frames == 0 {
            return Err(crate::invalid(
                origin,
                "slam.keyframe_depth_wait_frames",
                0,
                "must be positive",
            ));
        }
        Ok(())
    }
}
