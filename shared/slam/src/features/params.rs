//! Parameters of ORB extraction and matching.
//!
//! They have one definition, the `[slam.orb]` section of the run configuration
//! ([`sol_config::orb`]): its fields, documented defaults (ORB-SLAM's values) and range checks.
//! The front end uses it under the names it has always had.

use std::path::Path;

use super::FeatureError;

pub use sol_config::orb::{OrbConfig as OrbParams, OrbMatchConfig as MatchParams};

/// Checks `params` as [`OrbParams::validate`] does for a config file, as a [`FeatureError`]
/// naming the `[slam.orb]` key (the parameters may come from code, not from a file).
pub fn check(params: &OrbParams) -> Result<(), FeatureError> {
    params
        .validate(Path::new("ORB parameters"))
        .map_err(|e| match e {
            sol_config::ConfigError::Invalid {
                key, value, reason, ..
            } => FeatureError::InvalidParam {
                name: key,
                value,
                reason,
            },
            other => FeatureError::InvalidParam {
                name: "slam.orb".into(),
                value: String::new(),
                reason: other.to_string(),
            },
        })
}
