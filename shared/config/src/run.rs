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
    /// Stop after this many frames *published* by the camera (after `frame_stride` and
    /// `drop_fraction` thinned the sequence, corrupt frames not counted); 0 = the whole
    /// sequence (default 0).
    pub max_frames: u64,
    /// Publish every Nth frame of the dataset: frames 0, N, 2N, … (default 1 = every frame).
    /// Frames keep their dataset sequence numbers and timestamps; realtime pacing follows
    /// dataset time, so the published rate drops by N. KITTI trajectory files still hold one
    /// row per dataset frame (the skipped frames' rows are all `nan`, like any frame without a
    /// pose), so `sol eval traj --format kitti` pairs each pose with its own frame.
    pub frame_stride: u64,
    /// First dataset frame of the stride grid, in [0, `frame_stride`): the camera publishes
    /// frames `offset`, `offset + N`, `offset + 2N`, … (default 0). A strided run is one sample
    /// of a motion; evaluating it at every offset tells a mechanism from a lucky start frame.
    pub frame_stride_offset: u64,
    /// Fraction of the (strided) frames the camera drops at random, simulating a lossy camera,
    /// in [0, 1) (default 0). Which frames are dropped depends only on `drop_seed` and the frame
    /// index ([`crate::run::frame_dropped`]), so a restarted camera and the peers of
    /// `tools/stress_bench.sh` drop the same frames.
    pub drop_fraction: f64,
    /// Seed of the random frame drops (default 0).
    pub drop_seed: u64,
    /// Write predicted depth maps to `<out_dir>/depth/` (default false).
    pub save_depth: bool,
    /// Run online adaptation (default true; `--no-adapt` sets false).
    pub adapt: bool,
    /// Services the supervisor starts, in start order (default camera, depth, slam).
    pub services: Vec<String>,
    /// Heartbeat period of every service, ms (default 200). Heartbeats come from a thread of
    /// their own, so a busy main loop does not delay them; they carry the main loop's progress.
    pub heartbeat_interval_ms: u64,
    /// Start-up allowance, ms (default 15000; model loading on a loaded 2-core machine): a
    /// new instance that sends no first heartbeat, or does not begin its main loop, within
    /// this long is killed and restarted. Also the longest a main loop may compute without a
    /// turn (an endless loop), and how long the end of the stream waits for the consumers
    /// to finish the last frame.
    pub heartbeat_timeout_ms: u64,
    /// The watchdog reports a service as stalled — a warning in the log, `report.json`'s
    /// `watchdog` section and, for an injected fault, `faults` `detected_after_ms` — once its
    /// heartbeats have been silent (process stopped, frozen or dead), or its main loop has not
    /// turned while a frame waits for it and none of its threads (the learner aside) ran or
    /// used CPU over the last half of that (hung main loop; a long item under load keeps a
    /// thread working and is not a stall), for this long, ms (default 600 = three heartbeat
    /// periods: a hang is visible within 600 ms + the supervisor's 50 ms poll < 1 s; the
    /// longest heartbeat gap seen in realtime 7-Scenes runs at load 10 was 268 ms).
    /// Deliberate waits (lockstep acknowledgements, a learner-paced wait for learning, a
    /// publish held back by a full subscriber) turn the loop, so they never count. At least
    /// twice `heartbeat_interval_ms`.
    pub stall_detect_ms: u64,
    /// A stall that lasts this long (from the last heartbeat, or the last main-loop turn) gets
    /// the service killed (SIGKILL) and restarted, ms (default 1200); a shorter stall is
    /// reported and the service keeps its state (a SIGSTOP of 800 ms resumes, a restart costs
    /// start-up, map reload and relocalisation). Greater than `stall_detect_ms`.
    pub stall_restart_ms: u64,
    /// Restarts in a row allowed per service before the run is aborted (default 5): a crash
    /// loop. A restart counts towards it only when the instance it replaces lived less than
    /// `restart_backoff_reset_ms`, so a robot whose service dies once an hour keeps running.
    pub max_restarts: u32,
    /// First restart delay, ms; doubles with every restart in a row of the same service
    /// (default 100).
    pub restart_backoff_ms: u64,
    /// Upper bound of the restart delay, ms (default 5000).
    pub restart_backoff_max_ms: u64,
    /// An instance that ran at least this long before it died ends the crash loop: its
    /// restart gets the first delay again and the `max_restarts` count starts over (default
    /// 10 000 ms, systemd's `StartLimitIntervalSec`; 0 = never, every restart counts). Without
    /// it a second, unrelated fault minutes later waited twice as long (a depth-service stall
    /// at 24 s after a kill at 8 s: 200 instead of 100 ms more before the restart).
    pub restart_backoff_reset_ms: u64,
    /// Grace period between the Shutdown request / SIGTERM and SIGKILL, ms (default 3000).
    pub shutdown_grace_ms: u64,
    /// Record the run into this MCAP file (`--record PATH.mcap`): the supervisor then starts
    /// the recorder service, which writes frames, depth, masks, poses, keyframes, loss rows
    /// and latency with Foxglove's schemas (default none: no recorder).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record: Option<PathBuf>,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            shared_dir: crate::default_shared_dir(),
            dataset: PathBuf::from("data/7scenes-redkitchen"),
            out_dir: PathBuf::from("out/run"),
            mode: RunMode::Realtime,
            max_frames: 0,
            frame_stride: 1,
            frame_stride_offset: 0,
            drop_fraction: 0.0,
            drop_seed: 0,
            save_depth: false,
            adapt: true,
            services: vec!["camera".into(), "depth".into(), "slam".into()],
            heartbeat_interval_ms: 200,
            heartbeat_timeout_ms: 15_000,
            stall_detect_ms: 600,
            stall_restart_ms: 1_200,
            max_restarts: 5,
            restart_backoff_ms: 100,
            restart_backoff_max_ms: 5_000,
            restart_backoff_reset_ms: 10_000,
            shutdown_grace_ms: 3_000,
            record: None,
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
    /// `--stride N`.
    pub frame_stride: Option<u64>,
    /// `--stride-offset K`.
    pub frame_stride_offset: Option<u64>,
    /// `--drop-fraction F`.
    pub drop_fraction: Option<f64>,
    /// `--save-depth`.
    pub save_depth: bool,
    /// `--no-adapt`.
    pub no_adapt: bool,
    /// `--record PATH.mcap`.
    pub record: Option<PathBuf>,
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
        if let Some(n) = self.frame_stride {
            run.frame_stride = n;
        }
        if let Some(k) = self.frame_stride_offset {
            run.frame_stride_offset = k;
        }
        if let Some(f) = self.drop_fraction {
            run.drop_fraction = f;
        }
        if self.save_depth {
            run.save_depth = true;
        }
        if self.no_adapt {
            run.adapt = false;
        }
        if let Some(r) = &self.record {
            run.record = Some(r.clone());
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
        if let Some(n) = self.frame_stride {
            a.extend(["--stride".to_string(), n.to_string()]);
        }
        if let Some(k) = self.frame_stride_offset {
            a.extend(["--stride-offset".to_string(), k.to_string()]);
        }
        if let Some(f) = self.drop_fraction {
            a.extend(["--drop-fraction".to_string(), f.to_string()]);
        }
        if self.save_depth {
            a.push("--save-depth".into());
        }
        if self.no_adapt {
            a.push("--no-adapt".into());
        }
        if let Some(r) = &self.record {
            a.extend(["--record".to_string(), r.display().to_string()]);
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
        if let Some(r) = &self.record {
            if r.file_name().is_none() {
                return Err(crate::invalid(
                    origin,
                    "run.record",
                    r.display(),
                    "must name a file, e.g. run.mcap",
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
        if self.stall_detect_ms < 2 * self.heartbeat_interval_ms {
            return Err(crate::invalid(
                origin,
                "run.stall_detect_ms",
                self.stall_detect_ms,
                "must be at least twice run.heartbeat_interval_ms",
            ));
        }
        if self.stall_restart_ms <= self.stall_detect_ms {
            return Err(crate::invalid(
                origin,
                "run.stall_restart_ms",
                self.stall_restart_ms,
                "must be greater than run.stall_detect_ms",
            ));
        }
        if self.frame_stride == 0 {
            return Err(crate::invalid(
                origin,
                "run.frame_stride",
                0,
                "must be >= 1 (1 = every frame)",
            ));
        }
        if self.frame_stride_offset >= self.frame_stride {
            return Err(crate::invalid(
                origin,
                "run.frame_stride_offset",
                self.frame_stride_offset,
                "must be < run.frame_stride (0 = start at the first frame)",
            ));
        }
        if !(self.drop_fraction.is_finite() && (0.0..1.0).contains(&self.drop_fraction)) {
            return Err(crate::invalid(
                origin,
                "run.drop_fraction",
                self.drop_fraction,
                "must be in [0, 1)",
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

    /// Whether the camera publishes dataset frame `index`: on the stride grid (which starts at
    /// `frame_stride_offset`) and not dropped.
    pub fn publishes(&self, index: u64) -> bool {
        self.on_stride_grid(index) && !frame_dropped(self.drop_seed, self.drop_fraction, index)
    }

    /// Whether dataset frame `index` lies on the stride grid `offset + k·stride`, k ≥ 0.
    pub fn on_stride_grid(&self, index: u64) -> bool {
        index
            .checked_sub(self.frame_stride_offset)
            .is_some_and(|i| i.is_multiple_of(self.frame_stride.max(1)))
    }

    /// The first stride-grid frame at or after dataset index `from`.
    pub fn stride_grid_from(&self, from: u64) -> u64 {
        let stride = self.frame_stride.max(1);
        let offset = self.frame_stride_offset;
        if from <= offset {
            return offset;
        }
        (from - offset)
            .div_ceil(stride)
            .saturating_mul(stride)
            .saturating_add(offset)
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

/// SplitMix64 of `seed` and `index`: a well-mixed 64-bit value that depends on nothing else.
fn mix(seed: u64, index: u64) -> u64 {
    let mut z = seed
        .wrapping_add(index.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Whether the random frame drops of `run.drop_fraction` drop dataset frame `index`:
/// `mix(seed, index) / 2^64 < fraction`, with `mix` SplitMix64 of
/// `seed + (index + 1) · 0x9E3779B97F4A7C15` (mod 2^64). A pure function of its arguments, so a
/// restarted camera and an external peer (`tools/peers/opencv_pnp.py` reimplements it) drop
/// exactly the same frames.
pub fn frame_dropped(seed: u64, fraction: f64, index: u64) -> bool {
    if fraction <= 0.0 {
        return false;
    }
    // 53 random bits as a uniform number in [0, 1).
    let u = (mix(seed, index) >> 11) as f64 / (1u64 << 53) as f64;
    u < fraction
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
            frame_stride: Some(3),
            frame_stride_offset: Some(2),
            drop_fraction: Some(0.05),
            save_depth: true,
            no_adapt: true,
            record: Some("r.mcap".into()),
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
        assert_eq!(r.record, Some(PathBuf::from("r.mcap")));
        assert!(args
            .windows(2)
            .any(|w| w[0] == "--record" && w[1] == "r.mcap"));
        assert_eq!(r.frame_stride, 3);
        assert_eq!(r.drop_fraction, 0.05);
        assert!(args.windows(2).any(|w| w[0] == "--stride" && w[1] == "3"));
        assert_eq!(r.frame_stride_offset, 2);
        assert!(args
            .windows(2)
            .any(|w| w[0] == "--stride-offset" && w[1] == "2"));
        assert!(args
            .windows(2)
            .any(|w| w[0] == "--drop-fraction" && w[1] == "0.05"));
    }

    #[test]
    fn stride_and_drops_parse_validate_and_select_frames() {
        let p = Path::new("s.toml");
        let cfg = crate::SolConfig::from_toml_str(
            "[run]\nframe_stride = 3\ndrop_fraction = 0.05\ndrop_seed = 7\n",
            p,
        )
        .unwrap();
        assert_eq!(cfg.run.frame_stride, 3);
        assert_eq!(RunConfig::default().frame_stride, 1);
        for bad in [
            "frame_stride = 0",
            "frame_stride_offset = 3",
            "drop_fraction = 1.0",
            "drop_fraction = -0.1",
        ] {
            let e = crate::SolConfig::from_toml_str(&format!("[run]\n{bad}\n"), p)
                .unwrap_err()
                .to_string();
            let key = bad.split(' ').next().unwrap();
            assert!(
                e.contains(&format!("run.{key}")) && e.contains("s.toml"),
                "{e}"
            );
        }
        // Stride only: 0, 3, 6, …
        let r = RunConfig {
            frame_stride: 3,
            ..Default::default()
        };
        let on: Vec<u64> = (0..10).filter(|&i| r.publishes(i)).collect();
        assert_eq!(on, vec![0, 3, 6, 9]);
        // Drops: about the asked fraction, deterministic, and never off the grid.
        let r = RunConfig {
            drop_fraction: 0.05,
            drop_seed: 1,
            ..Default::default()
        };
        let dropped = (0..10_000).filter(|&i| !r.publishes(i)).count();
        assert!((400..600).contains(&dropped), "{dropped}");
        let again: Vec<u64> = (0..200).filter(|&i| !r.publishes(i)).collect();
        assert_eq!(
            again,
            (0..200).filter(|&i| !r.publishes(i)).collect::<Vec<_>>()
        );
        assert!(!frame_dropped(1, 0.0, 5));
    }

    #[test]
    fn drop_function_matches_the_documented_reference_values() {
        // `tools/peers/opencv_pnp.py --self-test` prints the same drops (it reimplements this).
        assert_eq!(mix(0, 0), 0xE220_A839_7B1D_CDAF);
        let dropped: Vec<u64> = (0..100).filter(|&i| frame_dropped(0, 0.05, i)).collect();
        assert_eq!(dropped, vec![2, 32, 33, 42, 53, 94]);
    }

    #[test]
    fn stall_thresholds_validate() {
        let p = Path::new("w.toml");
        let d = RunConfig::default();
        assert_eq!((d.stall_detect_ms, d.stall_restart_ms), (600, 1_200));
        assert!(d.stall_detect_ms >= 2 * d.heartbeat_interval_ms);
        let ok = crate::SolConfig::from_toml_str(
            "[run]\nstall_detect_ms = 500\nstall_restart_ms = 3000\n",
            p,
        )
        .unwrap();
        assert_eq!(ok.run.stall_restart_ms, 3_000);
        for (bad, key) in [
            ("stall_detect_ms = 300", "run.stall_detect_ms"),
            ("stall_restart_ms = 600", "run.stall_restart_ms"),
            (
                "heartbeat_interval_ms = 400\nstall_restart_ms = 2000",
                "run.stall_detect_ms",
            ),
        ] {
            let e = crate::SolConfig::from_toml_str(&format!("[run]\n{bad}\n"), p)
                .unwrap_err()
                .to_string();
            assert!(e.contains(key) && e.contains("w.toml"), "{bad}: {e}");
        }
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
