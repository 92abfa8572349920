//! Config → tracker parameters.

use sol_config::SolConfig;
use sol_slam::TrackerParams;

/// Tracker parameters from the `[slam.orb]` and `[slam.tracker]` sections, the run mode and
/// the depth source (the depth service's prediction unless the camera publishes dataset
/// depth).
pub fn tracker_params(cfg: &SolConfig, lockstep: bool) -> TrackerParams {
    TrackerParams {
        orb: cfg.slam.orb.clone(),
        tracker: cfg.slam.tracker.clone(),
        lockstep,
        predicted_depth: !cfg.camera.publish_depth,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The depth is predicted unless the camera publishes the dataset's own depth.
    #[test]
    fn depth_source_sets_predicted_depth() {
        let mut cfg = SolConfig::default();
        cfg.camera.publish_depth = false;
        assert!(tracker_params(&cfg, true).predicted_depth);
        cfg.camera.publish_depth = true;
        assert!(!tracker_params(&cfg, true).predicted_depth);
    }
}
