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
    /// Keyframe when tracked points fall below this fraction of the reference keyframe's.
    pub keyframe_ratio: f32,
    /// Covisible keyframes optimised with a new keyframe by local BA.
    pub local_ba_keyframes: usize,
    /// How far a new keyframe's depth is rescaled to the map before points are made from it
    /// (1 = fully: pseudo depth whose scale varies between frames; 0 = depth as given).
    pub depth_scale_align: f32,
    /// Use dynamic masks (labels topic, kind DynamicMask) to exclude features.
    pub use_masks: bool,
    /// Which covisible keyframe a keyframe event pairs the keyframe with (the pair SDD
    /// triangulates and the losses warp). 0 (default) = the one sharing the most map points;
    /// a positive value = the one sharing the most points seen at a parallax of at least this
    /// many degrees (set it to `adapt.sdd.min_parallax_deg`: those are the points SDD keeps).
    /// Not a paper constant (the paper does not say which neighbour): under slow forward
    /// motion (KITTI-07's start) the most-shared neighbour is the previous keyframe, too close
    /// for triangulation, so few pairs are usable and learning starts late.
    pub sdd_neighbour_min_parallax_deg: f32,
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
            keyframe_ratio: 0.9,
            local_ba_keyframes: 4,
            depth_scale_align: 1.0,
            use_masks: true,
            sdd_neighbour_min_parallax_deg: 0.0,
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
        if !(self.keyframe_ratio > 0.0 && self.keyframe_ratio <= 1.0) {
            return Err(crate::invalid(
                origin,
                "slam.keyframe_ratio",
                self.keyframe_ratio,
                "must be in (0, 1]",
            ));
        }
        if !(0.0..=1.0).contains(&self.depth_scale_align) {
            return Err(crate::invalid(
                origin,
                "slam.depth_scale_align",
                self.depth_scale_align,
                "must be in [0, 1]",
            ));
        }
        let p = self.sdd_neighbour_min_parallax_deg;
        if !(p.is_finite() && (0.0..90.0).contains(&p)) {
            return Err(crate::invalid(
                origin,
                "slam.sdd_neighbour_min_parallax_deg",
                p,
                "must be in [0, 90)",
            ));
        }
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
