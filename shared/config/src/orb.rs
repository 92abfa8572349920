//! `[slam.orb]` section of the run configuration: ORB extraction and matching.
//!
//! The one definition of these parameters: `sol_slam::features::OrbParams` is this struct.
//! Defaults are ORB-SLAM's values.

use crate::invalid;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Default seed of the BRIEF sampling pattern (the bytes of "sol-ORB1"); a test in `sol-slam`
/// pins the pattern it generates.
pub const DEFAULT_PATTERN_SEED: u64 = 0x736f_6c2d_4f52_4231;

/// Settings of the `[slam.orb]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OrbConfig {
    /// Features kept per frame over all levels.
    pub n_features: usize,
    /// Scale between consecutive pyramid levels.
    pub scale_factor: f32,
    /// Number of pyramid levels.
    pub n_levels: usize,
    /// FAST threshold over the whole level.
    pub fast_threshold: u8,
    /// FAST threshold in cells where `fast_threshold` found too few corners.
    pub fast_min_threshold: u8,
    /// Side (level px) of the cells of the FAST fallback.
    pub fast_cell_size: usize,
    /// A cell with fewer corners than this is searched again with `fast_min_threshold`.
    pub fast_min_cell_corners: usize,
    /// σ of the 7×7 Gaussian smoothing before BRIEF.
    pub blur_sigma: f32,
    /// Seed of the BRIEF sampling-pattern generator (SplitMix64; see `sol_slam::features::pattern`).
    pub pattern_seed: u64,
    /// Orientation bins of the pre-rotated BRIEF pattern.
    pub steer_bins: usize,
    /// Threads extracting the pyramid levels of one frame in parallel (1 = the tracking
    /// thread alone). The features do not depend on it, only the tracking latency does.
    pub threads: usize,
    /// Matching thresholds (`[slam.orb.matching]`).
    pub matching: OrbMatchConfig,
}

impl Default for OrbConfig {
    fn default() -> Self {
        Self {
            n_features: 1000,
            scale_factor: 1.2,
            n_levels: 8,
            fast_threshold: 20,
            fast_min_threshold: 7,
            fast_cell_size: 30,
            fast_min_cell_corners: 1,
            blur_sigma: 2.0,
            pattern_seed: DEFAULT_PATTERN_SEED,
            steer_bins: 30,
            threads: 1,
            matching: OrbMatchConfig::default(),
        }
    }
}

/// `[slam.orb.matching]`: descriptor-matching thresholds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OrbMatchConfig {
    /// Largest Hamming distance for search by projection (ORB-SLAM `TH_HIGH`).
    pub max_distance_high: u32,
    /// Largest Hamming distance for frame-to-frame descriptor matching (`TH_LOW`).
    pub max_distance_low: u32,
    /// Best/second ratio for search by projection.
    pub projection_ratio: f32,
    /// Best/second ratio for brute-force (reference keyframe) matching.
    pub brute_force_ratio: f32,
    /// Bins of the rotation-consistency histogram.
    pub rotation_bins: usize,
    /// Histogram bins kept.
    pub rotation_keep: usize,
    /// Cell side (level-0 px) of the feature grid used by window searches.
    pub grid_cell_px: f32,
}

impl Default for OrbMatchConfig {
    fn default() -> Self {
        Self {
            max_distance_high: 100,
            max_distance_low: 50,
            projection_ratio: 0.8,
            brute_force_ratio: 0.7,
            rotation_bins: 30,
            rotation_keep: 3,
            grid_cell_px: 10.0,
        }
    }
}

impl OrbConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        let k = |n: &str| format!("slam.orb.{n}");
        if self.n_features == 0 || self.n_features > 100_000 {
            return Err(invalid(
                origin,
                &k("n_features"),
                self.n_features,
                "must be in 1..=100000",
            ));
        }
        if !(self.scale_factor > 1.0 && self.scale_factor <= 4.0) {
            return Err(invalid(
                origin,
                &k("scale_factor"),
                self.scale_factor,
                "must be in (1, 4]",
            ));
        }
        if self.n_levels == 0 || self.n_levels > 32 {
            return Err(invalid(
                origin,
                &k("n_levels"),
                self.n_levels,
                "must be in 1..=32",
            ));
        }
        if self.fast_min_threshold == 0 || self.fast_min_threshold > self.fast_threshold {
            return Err(invalid(
                origin,
                &k("fast_min_threshold"),
                self.fast_min_threshold,
                "must be in 1..=fast_threshold",
            ));
        }
        if self.fast_cell_size < 8 {
            return Err(invalid(
                origin,
                &k("fast_cell_size"),
                self.fast_cell_size,
                "must be >= 8",
            ));
        }
        if self.threads == 0 || self.threads > 64 {
            return Err(invalid(
                origin,
                &k("threads"),
                self.threads,
                "must be in 1..=64",
            ));
        }
        if !(self.blur_sigma > 0.0 && self.blur_sigma <= 10.0) {
            return Err(invalid(
                origin,
                &k("blur_sigma"),
                self.blur_sigma,
                "must be in (0, 10]",
            ));
        }
        if self.steer_bins == 0 || self.steer_bins > 360 {
            return Err(invalid(
                origin,
                &k("steer_bins"),
                self.steer_bins,
                "must be in 1..=360",
            ));
        }
        self.matching.validate(origin)
    }
}

impl OrbMatchConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        let k = |n: &str| format!("slam.orb.matching.{n}");
        for (name, v) in [
            ("max_distance_high", self.max_distance_high),
            ("max_distance_low", self.max_distance_low),
        ] {
            if v > 256 {
                return Err(invalid(origin, &k(name), v, "must be <= 256"));
            }
        }
        for (name, r) in [
            ("projection_ratio", self.projection_ratio),
            ("brute_force_ratio", self.brute_force_ratio),
        ] {
            if !(r > 0.0 && r <= 1.0) {
                return Err(invalid(origin, &k(name), r, "must be in (0, 1]"));
            }
        }
        if self.rotation_bins == 0 || self.rotation_bins > 360 {
            return Err(invalid(
                origin,
                &k("rotation_bins"),
                self.rotation_bins,
                "must be in 1..=360",
            ));
        }
        if self.rotation_keep == 0 {
            return Err(invalid(
                origin,
                &k("rotation_keep"),
                self.rotation_keep,
                "must be >= 1",
            ));
        }
        if !(self.grid_cell_px >= 1.0 && self.grid_cell_px.is_finite()) {
            return Err(invalid(
                origin,
                &k("grid_cell_px"),
                self.grid_cell_px,
                "must be >= 1",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orb_section_parses_overrides_and_rejects_bad_values() {
        let p = Path::new("orb.toml");
        let cfg: crate::SolConfig = crate::SolConfig::from_toml_str(
            "[slam.orb]\nn_features = 1500\n[slam.orb.matching]\nmax_distance_low = 40\n",
            p,
        )
        .unwrap();
        assert_eq!(cfg.slam.orb.n_features, 1500);
        assert_eq!(cfg.slam.orb.matching.max_distance_low, 40);
        assert_eq!(cfg.slam.orb.scale_factor, 1.2);
        let err = crate::SolConfig::from_toml_str("[slam.orb]\nfast_min_threshold = 30\n", p)
            .unwrap_err()
            .to_string();
        assert!(err.contains("slam.orb.fast_min_threshold"), "{err}");
        let err = crate::SolConfig::from_toml_str("[slam.orb]\nfast_treshold = 3\n", p)
            .unwrap_err()
            .to_string();
        assert!(err.contains("fast_treshold"), "{err}");
    }
}
