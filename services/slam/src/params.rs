//! Config → tracker parameters.

use sol_config::SolConfig;
use sol_slam::features::{MatchParams, OrbParams};
use sol_slam::TrackerParams;

/// Tracker parameters from the `[slam]` and `[run]` sections.
pub fn tracker_params(cfg: &SolConfig, lockstep: bool) -> TrackerParams {
    let c = &cfg.slam.orb;
    let m = &c.matching;
    TrackerParams {
        orb: OrbParams {
            n_features: c.n_features,
            scale_factor: c.scale_factor,
            n_levels: c.n_levels,
            fast_threshold: c.fast_threshold,
            fast_min_threshold: c.fast_min_threshold,
            fast_cell_size: c.fast_cell_size,
            fast_min_cell_corners: c.fast_min_cell_corners,
            blur_sigma: c.blur_sigma,
            pattern_seed: c.pattern_seed,
            steer_bins: c.steer_bins,
            matching: MatchParams {
                max_distance_high: m.max_distance_high,
                max_distance_low: m.max_distance_low,
                projection_ratio: m.projection_ratio,
                brute_force_ratio: m.brute_force_ratio,
                rotation_bins: m.rotation_bins,
                rotation_keep: m.rotation_keep,
                grid_cell_px: m.grid_cell_px,
            },
        },
        lockstep,
        keyframe_ratio: cfg.slam.keyframe_ratio,
        local_ba_keyframes: cfg.slam.local_ba_keyframes,
        ..Default::default()
    }
}
