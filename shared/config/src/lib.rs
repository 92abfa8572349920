//! sol-config: the run configuration, parsed once from TOML into typed sections.
//!
//! Every parameter of the paper has its documented default here, in one place: a section's
//! `Default` impl is the reference value. Unknown keys are an error naming the key and the file
//! (`#[serde(deny_unknown_fields)]` on every section).
//!
//! Each section lives in its own module, owned by the crate that consumes it:
//! [`run`] (supervisor), [`camera`], [`ipc`], [`depth`] (networks + inference), [`slam`], [`adapt`],
//! [`budget`] (the CPU budget the supervisor applies).
//!
//! ```no_run
//! let cfg = sol_config::SolConfig::load(std::path::Path::new("config/7scenes.toml")).unwrap();
//! println!("{}", cfg.run.shared_dir.display());
//! ```
#![warn(missing_docs)]

pub mod adapt;
pub mod budget;
pub mod camera;
pub mod depth;
pub mod ipc;
pub mod orb;
pub mod run;
pub mod slam;
pub mod tracker;

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Errors raised while loading or validating a configuration file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// File that failed.
        path: PathBuf,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// The TOML was malformed, had an unknown key or a value of the wrong type.
    #[error("invalid config file {path}: {message}")]
    Parse {
        /// File that failed.
        path: PathBuf,
        /// The parser's message (names the key and line).
        message: String,
    },
    /// A value parsed but is out of its valid range.
    #[error("invalid value in {path}: {key} = {value}: {reason}")]
    Invalid {
        /// File that held the value.
        path: PathBuf,
        /// Dotted key, e.g. `adapt.stop.window`.
        key: String,
        /// The offending value, rendered.
        value: String,
        /// Why it is invalid.
        reason: String,
    },
}

/// The whole configuration of one `sol run`.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SolConfig {
    /// Run-level settings: dataset, output, mode, which services.
    pub run: run::RunConfig,
    /// Camera-reader service.
    pub camera: camera::CameraConfig,
    /// Shared-memory transport.
    pub ipc: ipc::IpcConfig,
    /// Depth / segmentation networks and the inference service.
    pub depth: depth::DepthConfig,
    /// Pseudo RGB-D SLAM.
    pub slam: slam::SlamConfig,
    /// Online adaptation (SDD, DCE, losses, stop rule).
    pub adapt: adapt::AdaptConfig,
    /// CPU budget: threads per pool, scheduling classes, affinity.
    pub budget: budget::BudgetConfig,
}

impl SolConfig {
    /// Reads and validates a config file; relative paths inside it stay as written
    /// (they are resolved against the working directory by the consumer).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses a config from TOML text; `origin` names the file in error messages.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        let cfg: SolConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// Checks the CPU budget against `available` cores (see [`budget::BudgetConfig::resolve`]);
    /// the supervisor calls it once, with the machine's cores.
    pub fn resolve_budget(
        &self,
        origin: &Path,
        available: usize,
    ) -> Result<budget::Budget, ConfigError> {
        self.budget.resolve(
            origin,
            self.depth.threads,
            self.slam.orb.threads,
            self.run.mode == run::RunMode::Realtime,
            available,
        )
    }

    /// Checks value ranges of every section.
    pub fn validate(&self, origin: &Path) -> Result<(), ConfigError> {
        self.run.validate(origin)?;
        self.camera.validate(origin)?;
        self.ipc.validate(origin)?;
        self.depth.validate(origin)?;
        self.slam.validate(origin)?;
        self.adapt.validate(origin)?;
        self.budget.validate(origin)?;
        Ok(())
    }
}

/// Builds a [`ConfigError::Invalid`]; used by the sections' `validate`.
pub fn invalid(origin: &Path, key: &str, value: impl ToString, reason: &str) -> ConfigError {
    ConfigError::Invalid {
        path: origin.to_path_buf(),
        key: key.to_string(),
        value: value.to_string(),
        reason: reason.to_string(),
    }
}

impl ConfigError {
    /// The offending key, value and reason: those of [`ConfigError::Invalid`], else `section`,
    /// an empty value and the error's message. For libraries that check these structs when
    /// they are built in code and report it in an error type of their own.
    pub fn into_key_value_reason(self, section: &str) -> (String, String, String) {
        match self {
            ConfigError::Invalid {
                key, value, reason, ..
            } => (key, value, reason),
            other => (section.to_string(), String::new(), other.to_string()),
        }
    }
}

/// The data/models folder beside the checkout: `$SOL_SHARED` if set, else `../shared`.
pub fn default_shared_dir() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../shared"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_key_is_an_error_naming_key_and_file() {
        let err = SolConfig::from_toml_str("[slam]\nbogus_key = 1\n", Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("bogus_key"), "{err}");
        assert!(err.contains("x.toml"), "{err}");
    }

    #[test]
    fn shipped_configs_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                SolConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 3, "expected the shipped configs in {}", dir.display());
    }

    #[test]
    fn empty_file_gives_defaults() {
        let cfg = SolConfig::from_toml_str("", Path::new("empty.toml")).unwrap();
        assert_eq!(cfg, SolConfig::default());
    }
}
