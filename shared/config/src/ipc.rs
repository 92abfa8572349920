//! `[ipc]` section of the run configuration.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Settings of the `[ipc]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {}

impl IpcConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, _origin: &Path) -> Result<(), crate::ConfigError> {
        Ok(())
    }
}
