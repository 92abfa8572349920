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
    params.validate(Path::new("ORB parameters")).map_err(|e| {
        let (name, value, reason) = e.into_key_value_reason("slam.orb");
        FeatureError::InvalidParam {
            name,
            value,
            reason,
        }
    })
}
