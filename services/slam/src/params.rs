//! Config → tracker parameters.

use sol_config::SolConfig;
use sol_slam::TrackerParams;

/// Tracker parameters from the `[slam.orb]` and `[slam.tracker]` sections and the run mode.
pub fn tracker_params(cfg: &SolConfig, lockstep: bool) -> TrackerParams {
    TrackerParams {
        orb: cfg.slam.orb.clone(),
        tracker: cfg.slam.tracker.clone(),
        lockstep,
    }
}
