//! Tracker parameters: the ORB front end's (`[slam.orb]`), tracking and local mapping's
//! (`[slam.tracker]`) and the run mode.
//!
//! Both sections have their one definition, with documented defaults (ORB-SLAM2 RGB-D's where
//! they exist) and range checks, in `sol_config` (`orb`, `tracker`).

use std::path::Path;

use crate::error::SlamError;
use crate::features::OrbParams;

pub use sol_config::tracker::TrackerConfig;

/// Everything tracking and local mapping are configured with.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerParams {
    /// ORB extraction and matching parameters (`[slam.orb]`).
    pub orb: OrbParams,
    /// Tracking and local-mapping tunables (`[slam.tracker]`).
    pub tracker: TrackerConfig,
    /// Wait for local mapping to finish each keyframe before the next frame (bit-exact runs;
    /// set from the run mode, lockstep).
    pub lockstep: bool,
    /// The depth maps are a network's prediction (pseudo RGB-D), not a sensor's: "close"
    /// then also means close relative to the frame's own depths
    /// (`slam.tracker.predicted_close_fraction`). Set from the depth source, not a setting.
    pub predicted_depth: bool,
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            orb: OrbParams::default(),
            tracker: TrackerConfig::default(),
            lockstep: true,
            predicted_depth: false,
        }
    }
}

impl TrackerParams {
    /// Rejects tracker values that would make tracking meaningless, naming the configuration
    /// key (the ORB extractor checks `orb` when it is built).
    pub fn validate(&self) -> Result<(), SlamError> {
        self.tracker
            .validate(Path::new("tracker parameters"))
            .map_err(|e| {
                let (name, value, reason) = e.into_key_value_reason("slam.tracker");
                SlamError::Param {
                    name,
                    value,
                    reason,
                }
            })
    }
}
