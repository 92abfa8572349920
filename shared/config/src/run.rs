//! `[run]` section: what one `sol run` does and where it reads and writes.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Settings of the `[run]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Folder holding `data/` and `models/` (default `$SOL_SHARED` or `../shared`).
    pub shared_dir: PathBuf,
    /// Dataset folder; relative paths are taken inside `shared_dir`.
    pub dataset: PathBuf,
    /// Output folder for trajectory, report and depth maps.
    pub out_dir: PathBuf,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            shared_dir: crate::default_shared_dir(),
            dataset: PathBuf::from("data/7scenes-redkitchen"),
            out_dir: PathBuf::from("out/run"),
        }
    }
}

impl RunConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, _origin: &Path) -> Result<(), crate::ConfigError> {
        Ok(())
    }

    /// The dataset folder, resolved against `shared_dir` when relative.
    pub fn dataset_path(&self) -> PathBuf {
        if self.dataset.is_absolute() {
            self.dataset.clone()
        } else {
            self.shared_dir.join(&self.dataset)
        }
    }
}
