//! Parameters of ORB extraction and matching, mirroring `sol_config::orb::OrbConfig` field by
//! field (converted with `From<&OrbConfig>` below).

use super::FeatureError;

/// ORB extraction parameters; `Default` holds the documented defaults (ORB-SLAM's values).
#[derive(Debug, Clone, PartialEq)]
pub struct OrbParams {
    /// Features kept per frame, over all levels (1000).
    pub n_features: usize,
    /// Scale between consecutive pyramid levels (1.2).
    pub scale_factor: f32,
    /// Number of pyramid levels (8).
    pub n_levels: usize,
    /// FAST threshold over the whole level (20).
    pub fast_threshold: u8,
    /// FAST threshold in cells where `fast_threshold` found too few corners (7).
    pub fast_min_threshold: u8,
    /// Side of the FAST fallback cells in level pixels (30).
    pub fast_cell_size: usize,
    /// A cell with fewer corners than this is searched again at `fast_min_threshold` (1, i.e.
    /// only empty cells, as ORB-SLAM).
    pub fast_min_cell_corners: usize,
    /// σ of the 7×7 Gaussian smoothing before BRIEF (2.0).
    pub blur_sigma: f32,
    /// Seed of the BRIEF sampling pattern generator (see [`super::pattern`]).
    pub pattern_seed: u64,
    /// Orientation bins of the pre-rotated BRIEF pattern (30, i.e. 12° each).
    pub steer_bins: usize,
    /// Threads that extract the pyramid levels of one frame in parallel (1 = the caller's
    /// thread only). The features are the same for every value; only the latency changes.
    pub threads: usize,
    /// Matching defaults.
    pub matching: MatchParams,
}

impl Default for OrbParams {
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
            pattern_seed: super::pattern::DEFAULT_SEED,
            steer_bins: 30,
            threads: 1,
            matching: MatchParams::default(),
        }
    }
}

/// Matching parameters (ORB-SLAM's `TH_HIGH`, `TH_LOW`, ratios, histogram).
#[derive(Debug, Clone, PartialEq)]
pub struct MatchParams {
    /// Largest Hamming distance accepted by search by projection (100).
    pub max_distance_high: u32,
    /// Largest Hamming distance accepted by frame-to-frame descriptor matching (50).
    pub max_distance_low: u32,
    /// Best/second ratio for search by projection (0.8).
    pub projection_ratio: f32,
    /// Best/second ratio for brute-force matching (0.7).
    pub brute_force_ratio: f32,
    /// Bins of the rotation-consistency histogram (30).
    pub rotation_bins: usize,
    /// Histogram bins kept (3).
    pub rotation_keep: usize,
    /// Cell side of the [`super::FeatureGrid`] in level-0 pixels (10).
    pub grid_cell_px: f32,
}

impl Default for MatchParams {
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

fn bad(name: &'static str, value: impl ToString, reason: &'static str) -> FeatureError {
    FeatureError::InvalidParam {
        name,
        value: value.to_string(),
        reason,
    }
}

impl OrbParams {
    /// Checks value ranges.
    pub fn validate(&self) -> Result<(), FeatureError> {
        if self.n_features == 0 || self.n_features > 100_000 {
            return Err(bad("n_features", self.n_features, "must be in 1..=100000"));
        }
        if !(self.scale_factor > 1.0 && self.scale_factor <= 4.0) {
            return Err(bad("scale_factor", self.scale_factor, "must be in (1, 4]"));
        }
        if self.n_levels == 0 || self.n_levels > 32 {
            return Err(bad("n_levels", self.n_levels, "must be in 1..=32"));
        }
        if self.fast_min_threshold == 0 || self.fast_min_threshold > self.fast_threshold {
            return Err(bad(
                "fast_min_threshold",
                self.fast_min_threshold,
                "must be in 1..=fast_threshold",
            ));
        }
        if self.fast_cell_size < 8 {
            return Err(bad("fast_cell_size", self.fast_cell_size, "must be >= 8"));
        }
        if !(self.blur_sigma > 0.0 && self.blur_sigma <= 10.0) {
            return Err(bad("blur_sigma", self.blur_sigma, "must be in (0, 10]"));
        }
        if self.steer_bins == 0 || self.steer_bins > 360 {
            return Err(bad("steer_bins", self.steer_bins, "must be in 1..=360"));
        }
        if self.threads == 0 || self.threads > 64 {
            return Err(bad("threads", self.threads, "must be in 1..=64"));
        }
        self.matching.validate()
    }
}

impl MatchParams {
    /// Checks value ranges.
    pub fn validate(&self) -> Result<(), FeatureError> {
        if self.max_distance_high > 256 || self.max_distance_low > 256 {
            return Err(bad(
                "max_distance_high/low",
                format!("{}/{}", self.max_distance_high, self.max_distance_low),
                "must be <= 256",
            ));
        }
        for (name, r) in [
            ("projection_ratio", self.projection_ratio),
            ("brute_force_ratio", self.brute_force_ratio),
        ] {
            if !(r > 0.0 && r <= 1.0) {
                return Err(bad(name, r, "must be in (0, 1]"));
            }
        }
        if self.rotation_bins == 0 || self.rotation_bins > 360 {
            return Err(bad(
                "rotation_bins",
                self.rotation_bins,
                "must be in 1..=360",
            ));
        }
        if self.rotation_keep == 0 {
            return Err(bad("rotation_keep", self.rotation_keep, "must be >= 1"));
        }
        if !(self.grid_cell_px >= 1.0 && self.grid_cell_px.is_finite()) {
            return Err(bad("grid_cell_px", self.grid_cell_px, "must be >= 1"));
        }
        Ok(())
    }
}

/// The `[slam.orb]` config section as extractor parameters; the two structs mirror each other
/// field by field, so this is the one place that maps them.
impl From<&sol_config::orb::OrbConfig> for OrbParams {
    fn from(c: &sol_config::orb::OrbConfig) -> Self {
        let m = &c.matching;
        OrbParams {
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
            threads: c.threads,
            matching: MatchParams {
                max_distance_high: m.max_distance_high,
                max_distance_low: m.max_distance_low,
                projection_ratio: m.projection_ratio,
                brute_force_ratio: m.brute_force_ratio,
                rotation_bins: m.rotation_bins,
                rotation_keep: m.rotation_keep,
                grid_cell_px: m.grid_cell_px,
            },
        }
    }
}

#[cfg(test)]
mod config_tests {
    use super::OrbParams;

    #[test]
    fn config_defaults_map_to_extractor_defaults() {
        let from_config = OrbParams::from(&sol_config::orb::OrbConfig::default());
        assert_eq!(from_config, OrbParams::default());
    }
}
