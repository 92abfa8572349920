//! Config → tracker parameters.

use sol_config::SolConfig;
use sol_slam::features::OrbParams;
use sol_slam::TrackerParams;

/// Tracker parameters from the `[slam]` and `[run]` sections.
pub fn tracker_params(cfg: &SolConfig, lockstep: bool) -> TrackerParams {
    TrackerParams {
        orb: OrbParams::from(&cfg.slam.orb),
        lockstep,
        keyframe_ratio: cfg.slam.keyframe_ratio,
        local_ba_keyframes: cfg.slam.local_ba_keyframes,
        depth_scale_align: cfg.slam.depth_scale_align,
        sdd_neighbour_min_parallax_deg: cfg.slam.sdd_neighbour_min_parallax_deg,
        ..Default::default()
    }
}
