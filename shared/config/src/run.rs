//! `[run]` section: what one `sol run` does, where it reads and writes, and how the supervisor
//! watches and restarts its services.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Pacing of a run.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum RunMode {
    /// Frames paced by dataset timestamps; topics use *latest* delivery (slow consumers skip).
    #[default]
    Realtime,
    /// Next frame only after every consumer acknowledged the last; *lossless* delivery.
    Lockstep,
}

impl RunMode {
    /// Parses `realtime` / `lockstep`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "realtime" => Some(RunMode::Realtime),
            "lockstep" => Some(RunMode::Lockstep),
            _ => None,
        }
    }

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            RunMode::Realtime => "realtime",
            RunMode::Lockstep => "lockstep",
        }
    }
}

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
    /// Pacing: `realtime` (default) or `lockstep`.
    pub mode: RunMode,
    /// Stop after this many frames; 0 = the whole sequence (default 0).
    pub max_frames: u64,
    /// Write predicted depth maps to `<out_dir>/depth/` (default false).
    pub save_depth: bool,
    /// Run online adaptation (default true; `--no-adapt` sets false).
    pub adapt: bool,
    /// Services the supervisor starts, in start order (default camera, depth, slam).
    pub services: Vec<String>,
    /// Heartbeat period of every service, ms (default 200).
    pub heartbeat_interval_ms: u64,
    /// A service silent for this long is killed and restarted, ms (default 15000; long enough
    /// for a slow network step on 2 cores).
    pub heartbeat_timeout_ms: u64,
    /// Restarts allowed per service before the run is aborted (default 5).
    pub max_restarts: u32,
    /// First restart delay, ms; doubles with every restart of the same service (default 100).
    pub restart_backoff_ms: u64,
    /// Upper bound of the restart delay, ms (default 5000).
    pub restart_backoff_max_ms: u64,
    /// Grace period between the Shutdown request / SIGTERM and SIGKILL, ms (default 3000).
    pub shutdown_grace_ms: u64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            shared_dir: crate::default_shared_dir(),
            dataset: PathBuf::from("data/7scenes-redkitchen"),
            out_dir: PathBuf::from("out/run"),
            mode: RunMode::Realtime,
            max_frames: 0,
            save_depth: false,
            adapt: true,
            services: vec!["camera".into(), "depth".into(), "slam".into()],
            heartbeat_interval_ms: 200,
            heartbeat_timeout_ms: 15_000,
            max_restarts: 5,
            restart_backoff_ms: 100,
            restart_backoff_max_ms: 5_000,
            shutdown_grace_ms: 3_000,
        }
    }
}

/// Command-line overrides shared by `sol run` and every service binary, applied on top of the
/// file so that the supervisor and its children see the same effective configuration.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOverrides {
    /// `--dataset PATH`.
    pub dataset: Option<PathBuf>,
    /// `--out DIR`.
    pub out_dir: Option<PathBuf>,
    /// `--mode realtime|lockstep`.
    pub mode: Option<RunMode>,
    /// `--max-frames N`.
    pub max_frames: Option<u64>,
    /// `--save-depth`.
    pub save_depth: bool,
    /// `--no-adapt`.
    pub no_adapt: bool,
}

impl RunOverrides {
    /// Applies the overrides to `run`.
    pub fn apply(&self, run: &mut RunConfig) {
        if let Some(d) = &self.dataset {
            run.dataset = d.clone();
        }
        if let Some(o) = &self.out_dir {
            run.out_dir = o.clone();
        }
        if let Some(m) = self.mode {
            run.mode = m;
        }
        if let Some(n) = self.max_frames {
            run.max_frames = n;
        }
        if self.save_depth {
            run.save_depth = true;
        }
        if self.no_adapt {
            run.adapt = false;
        }
    }

    /// The overrides as command-line arguments (for passing to child processes).
    pub fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if let Some(d) = &self.dataset {
            a.extend(["--dataset".to_string(), d.display().to_string()]);
        }
        if let Some(o) = &self.out_dir {
            a.extend(["--out".to_string(), o.display().to_string()]);
        }
        if let Some(m) = self.mode {
            a.extend(["--mode".to_string(), m.name().to_string()]);
        }
        if let Some(n) = self.max_frames {
            a.extend(["--max-frames".to_string(), n.to_string()]);
        }
        if self.save_depth {
            a.push("--save-depth".into());
        }
        if self.no_adapt {
            a.push("--no-adapt".into());
        }
        a
    }
}

impl RunConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        const KNOWN: [&str; 4] = ["camera", "depth", "slam", "adapt"];
        for s in &self.services {
            if !KNOWN.contains(&s.as_str()) {
                return Err(crate::invalid(
                    origin,
                    "run.services",
                    s,
                    "unknown service (known: camera, depth, slam, adapt)",
                ));
            }
        }
        if self.heartbeat_interval_ms == 0 {
            return Err(crate::invalid(
                origin,
                "run.heartbeat_interval_ms",
                0,
                "must be > 0",
            ));
        }
        if self.heartbeat_timeout_ms < 2 * self.heartbeat_interval_ms {
            return Err(crate::invalid(
                origin,
                "run.heartbeat_timeout_ms",
                self.heartbeat_timeout_ms,
                "must be at least twice run.heartbeat_interval_ms",
            ));
        }
        if self.restart_backoff_max_ms < self.restart_backoff_ms {
            return Err(crate::invalid(
                origin,
                "run.restart_backoff_max_ms",
                self.restart_backoff_max_ms,
                "must be >= run.restart_backoff_ms",
            ));
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_apply_and_round_trip_to_args() {
        let o = RunOverrides {
            dataset: Some("/d".into()),
            out_dir: Some("o".into()),
            mode: Some(RunMode::Lockstep),
            max_frames: Some(5),
            save_depth: true,
            no_adapt: true,
        };
        let mut r = RunConfig::default();
        o.apply(&mut r);
        assert_eq!(r.dataset, PathBuf::from("/d"));
        assert_eq!(r.mode, RunMode::Lockstep);
        assert_eq!(r.max_frames, 5);
        assert!(r.save_depth && !r.adapt);
        let args = o.to_args();
        assert!(args
            .windows(2)
            .any(|w| w[0] == "--mode" && w[1] == "lockstep"));
        assert!(args.contains(&"--no-adapt".to_string()));
    }

    #[test]
    fn unknown_service_is_rejected() {
        let r = RunConfig {
            services: vec!["camera".into(), "bogus".into()],
            ..Default::default()
        };
        let e = r.validate(Path::new("f.toml")).unwrap_err().to_string();
        assert!(e.contains("bogus") && e.contains("run.services"), "{e}");
    }
}
