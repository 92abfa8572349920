//! `[slam]` section of the run configuration.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Settings of the `[slam]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SlamConfig {
    /// ORB extraction and matching parameters.
    pub orb: crate::orb::OrbConfig,
}

impl SlamConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        self.orb.validate(origin)?;
        Ok(())
    }
}
