//! Service-side runtime shared by every service binary, so each `main` stays thin:
//! command-line arguments, tracing init, heartbeats (from their own thread, with the main
//! loop's progress: [`crate::heartbeat`]), control handling (Shutdown, StopLearning),
//! the per-service stats file the supervisor merges into `report.json`, and persisted state
//! (e.g. the camera's progress, so a restarted camera resumes after its last frame).
//!
//! ```no_run
//! use clap::Parser;
//! use sol_runtime::service::{ServiceArgs, ServiceContext};
//! use sol_messages::ServiceKind;
//! let mut ctx = ServiceContext::start(ServiceKind::Depth, ServiceArgs::parse()).unwrap();
//! while ctx.running() {
//!     // receive with a timeout of at most ~heartbeat interval, work, ctx.set_last_seq(seq)
//! }
//! ctx.finish().unwrap();
//! ```

use crate::heartbeat::{self, HeartbeatThread};
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use sol_config::run::{RunMode, RunOverrides};
use sol_config::SolConfig;
use sol_ipc::stats::{HistogramSnapshot, LatencyHistogram};
use sol_ipc::topics;
use sol_ipc::IpcError;
use sol_ipc::IpcNode;
use sol_ipc::TopicOptions;
use sol_ipc::{MsgPublisher, MsgSubscriber};
use sol_messages::{Control, ControlCommand, ServiceKind, ServicePhase};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

pub use sol_ipc::signals::{
    install_signal_handlers, last_signal, request_shutdown, shutdown_requested,
};

/// Errors of the service runtime.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The config file could not be loaded.
    #[error(transparent)]
    Config(#[from] sol_config::ConfigError),
    /// Transport error.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A stats or state file could not be written or read.
    #[error("cannot access {path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// The run overrides of the command line, one definition for `sol run` and every service
/// binary: `sol run` parses them and hands them to each service it starts
/// ([`RunOverrides::to_args`]), which parses them again here.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RunOverrideArgs {
    /// Dataset folder (overrides `run.dataset`).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Output folder (overrides `run.out_dir`).
    #[arg(long = "out")]
    pub out_dir: Option<PathBuf>,
    /// Pacing: realtime | lockstep.
    #[arg(long, value_parser = parse_mode)]
    pub mode: Option<RunMode>,
    /// Stop after N frames published by the camera (counted after `--stride` and drops).
    #[arg(long)]
    pub max_frames: Option<u64>,
    /// Publish every Nth dataset frame (overrides `run.frame_stride`; timestamps stay the
    /// dataset's).
    #[arg(long = "stride")]
    pub frame_stride: Option<u64>,
    /// Start the stride grid at dataset frame K, 0 ≤ K < stride (overrides
    /// `run.frame_stride_offset`).
    #[arg(long = "stride-offset")]
    pub frame_stride_offset: Option<u64>,
    /// Drop this fraction of the (strided) frames at random, seeded by `run.drop_seed`
    /// (overrides `run.drop_fraction`).
    #[arg(long)]
    pub drop_fraction: Option<f64>,
    /// Write predicted depth maps to `<out>/depth/`.
    #[arg(long)]
    pub save_depth: bool,
    /// Disable online adaptation.
    #[arg(long)]
    pub no_adapt: bool,
    /// Record the run into an MCAP file (frames as JPEG, depth, masks, poses, keyframes, loss
    /// and latency, Foxglove schemas) written by the recorder service off the critical path;
    /// open it in Foxglove (overrides `run.record`).
    #[arg(long, value_name = "PATH.mcap")]
    pub record: Option<PathBuf>,
}

impl RunOverrideArgs {
    /// The overrides as a [`RunOverrides`].
    pub fn overrides(&self) -> RunOverrides {
        RunOverrides {
            dataset: self.dataset.clone(),
            out_dir: self.out_dir.clone(),
            mode: self.mode,
            max_frames: self.max_frames,
            frame_stride: self.frame_stride,
            frame_stride_offset: self.frame_stride_offset,
            drop_fraction: self.drop_fraction,
            save_depth: self.save_depth,
            no_adapt: self.no_adapt,
            record: self.record.clone(),
        }
    }
}

/// Arguments every service binary takes (the supervisor passes them).
#[derive(Debug, Clone, clap::Parser)]
pub struct ServiceArgs {
    /// Config file (TOML).
    #[arg(long)]
    pub config: PathBuf,
    /// Run id (scopes all topics and shared memory of the run).
    #[arg(long)]
    pub run_id: String,
    /// The run overrides `sol run` was given.
    #[command(flatten)]
    pub run: RunOverrideArgs,
    /// Record trace spans into `<out>/trace/<service>-<pid>.jsonl` (`sol run --trace`).
    #[arg(long)]
    pub trace: bool,
}

/// Parses `realtime` / `lockstep` for clap.
pub fn parse_mode(s: &str) -> Result<RunMode, String> {
    RunMode::parse(s).ok_or_else(|| format!("unknown mode {s:?} (realtime|lockstep)"))
}

impl ServiceArgs {
    /// Loads the config file and applies the overrides.
    pub fn load_config(&self) -> Result<SolConfig, sol_config::ConfigError> {
        let mut cfg = SolConfig::load(&self.config)?;
        self.run.overrides().apply(&mut cfg.run);
        cfg.validate(&self.config)?;
        Ok(cfg)
    }
}

/// Initialises `tracing` to stderr with `RUST_LOG` (default `info`) and quiets iceoryx2's own
/// logger to warnings (`IOX2_LOG_LEVEL` overrides). Safe to call twice.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
}

/// What a service reports to the supervisor in `<out>/stats/<service>-<pid>.json`.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct ServiceStats {
    /// Service name.
    pub service: String,
    /// Process id.
    pub pid: u32,
    /// Counters, e.g. `frames_read`, `frames_published`, `frames_skipped`: this instance's
    /// counts, summed over instances by the supervisor.
    pub counters: BTreeMap<String, u64>,
    /// Run-wide totals a service keeps exactly across its restarts (restored from its persisted
    /// state): the supervisor takes the largest instance's value for the counter of the same
    /// name instead of the sum. A SIGKILLed instance's counters are those of its last stats
    /// write, up to a second old, so a sum undercounts after a kill; a total does not.
    #[serde(default)]
    pub totals: BTreeMap<String, u64>,
    /// Free-form facts, e.g. `calibration_source`.
    pub info: BTreeMap<String, String>,
    /// publish→receive latency per received topic (short topic name), and the named
    /// histograms of [`sol_ipc::stats::histogram`]; a topic's `count` is the samples received.
    pub latency: BTreeMap<String, HistogramSnapshot>,
    /// Samples sent per published topic (short topic name).
    #[serde(default)]
    pub sent: BTreeMap<String, u64>,
    /// True once the service exited cleanly.
    pub finished: bool,
}

impl ServiceStats {
    /// Adds `n` to counter `name`.
    pub fn add(&mut self, name: &str, n: u64) {
        *self.counters.entry(name.to_string()).or_insert(0) += n;
    }

    /// Sets the run-wide total of counter `name` (see [`Self::totals`]).
    pub fn set_total(&mut self, name: &str, n: u64) {
        self.totals.insert(name.to_string(), n);
    }

    /// Stores the latency histogram of a received topic.
    pub fn set_latency(&mut self, topic: &str, h: &LatencyHistogram) {
        self.latency.insert(topic.to_string(), h.snapshot());
    }
}

/// Writes `value` as JSON to `path` atomically (temp file + rename), creating the folder.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<(), ServiceError> {
    let err = |message: String| ServiceError::File {
        path: path.to_path_buf(),
        message,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    let text = serde_json::to_string_pretty(value).map_err(|e| err(e.to_string()))?;
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, text).map_err(|e| err(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))
}

/// Reads JSON from `path`; `Ok(None)` if the file does not exist.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<Option<T>, ServiceError> {
    match std::fs::read_to_string(path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| ServiceError::File {
                path: path.to_path_buf(),
                message: e.to_string(),
            }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(ServiceError::File {
            path: path.to_path_buf(),
            message: e.to_string(),
        }),
    }
}

/// Path of a service's persisted state: `<out>/state/<service>.json`.
pub fn state_path(out_dir: &Path, kind: ServiceKind) -> PathBuf {
    out_dir.join("state").join(format!("{}.json", kind.name()))
}

/// Folder of the run's per-process trace files: `<out>/trace/`.
pub fn trace_dir(out_dir: &Path) -> PathBuf {
    out_dir.join("trace")
}

/// Path of a service instance's stats file: `<out>/stats/<service>-<pid>.json`.
pub fn stats_path(out_dir: &Path, kind: ServiceKind, pid: u32) -> PathBuf {
    out_dir
        .join("stats")
        .join(format!("{}-{pid}.json", kind.name()))
}

/// The running context of one service process.
pub struct ServiceContext {
    /// Which service this is.
    pub kind: ServiceKind,
    /// Parsed arguments.
    pub args: ServiceArgs,
    /// Effective configuration (file + overrides).
    pub config: SolConfig,
    /// Output folder of the run.
    pub out_dir: PathBuf,
    /// The iceoryx2 node of this process; create the service's ports from it.
    pub node: IpcNode,
    /// Stats reported to the supervisor.
    pub stats: ServiceStats,
    control_pub: MsgPublisher<Control>,
    control_sub: MsgSubscriber<Control>,
    hb_interval: Duration,
    last_stats: Instant,
    stop_learning: bool,
    // Last field: dropped (stopped and joined) after everything else.
    _heartbeat: HeartbeatThread,
}

impl ServiceContext {
    /// Loads the config, installs signal handlers, creates the node and the control ports,
    /// starts the heartbeat thread ([`HeartbeatThread`]: one heartbeat every
    /// `run.heartbeat_interval_ms`, whatever the main loop does) and announces `Ready` to the
    /// supervisor.
    pub fn start(kind: ServiceKind, args: ServiceArgs) -> Result<Self, ServiceError> {
        init_tracing();
        install_signal_handlers();
        let config = args.load_config()?;
        let out_dir = args
            .run
            .out_dir
            .clone()
            .unwrap_or(config.run.out_dir.clone());
        if args.trace {
            sol_trace::start(&trace_dir(&out_dir), kind.name()).map_err(|e| {
                ServiceError::File {
                    path: trace_dir(&out_dir),
                    message: e.to_string(),
                }
            })?;
        }
        let node = IpcNode::new(&args.run_id, kind.name())?;
        let ctl = TopicOptions::control();
        let control_pub = node.msg_publisher(topics::CONTROL, &ctl)?;
        let control_sub = node.msg_subscriber(topics::CONTROL, &ctl)?;
        let pid = std::process::id();
        let hb_interval = Duration::from_millis(config.run.heartbeat_interval_ms);
        heartbeat::set_phase(ServicePhase::Starting);
        let heartbeat = HeartbeatThread::start(node.run_id(), kind, hb_interval)?;
        let mut ctx = Self {
            kind,
            hb_interval,
            args,
            config,
            out_dir,
            node,
            stats: ServiceStats {
                service: kind.name().to_string(),
                pid,
                ..Default::default()
            },
            control_pub,
            control_sub,
            last_stats: Instant::now(),
            stop_learning: false,
            _heartbeat: heartbeat,
        };
        ctx.send_control(ControlCommand::Ready, ServiceKind::Supervisor, pid as u64)?;
        tracing::info!(
            service = kind.name(),
            run_id = ctx.node.run_id(),
            pid,
            "service started"
        );
        Ok(ctx)
    }

    /// Call once per loop iteration (at least every heartbeat interval, also from inside
    /// deliberate waits): counts a main-loop turn (the progress the supervisor's watchdog
    /// follows), handles control messages, rewrites the stats file every second. Returns false
    /// once the service should stop (signal, or `Shutdown` addressed to it); from then on the
    /// heartbeats say [`ServicePhase::Stopping`] and the progress is no longer watched.
    pub fn running(&mut self) -> bool {
        heartbeat::mark_progress();
        if heartbeat::phase() == ServicePhase::Starting {
            heartbeat::set_phase(ServicePhase::Running);
        }
        loop {
            match self.control_sub.try_recv() {
                Ok(Some(m)) => self.on_control(m),
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = %e, "control receive failed");
                    break;
                }
            }
        }
        if self.last_stats.elapsed() >= Duration::from_secs(1) {
            self.last_stats = Instant::now();
            if let Err(e) = self.write_stats() {
                tracing::warn!(error = %e, "stats write failed");
            }
            if let Err(e) = sol_trace::flush() {
                tracing::warn!(error = %e, "trace flush failed");
            }
        }
        if shutdown_requested() {
            heartbeat::set_phase(ServicePhase::Stopping);
            return false;
        }
        true
    }

    /// Counts one unit of work inside a long step of the main loop (e.g. each queued keyframe
    /// the depth service segments), so a step made of many bounded units does not look like
    /// a hang to the supervisor's progress watchdog.
    pub fn mark_progress(&self) {
        heartbeat::mark_progress();
    }

    /// Declares the main loop over (e.g. the camera reached the end of its stream): the
    /// heartbeats go on, but the supervisor no longer expects progress.
    pub fn stopping(&self) {
        heartbeat::set_phase(ServicePhase::Stopping);
    }

    fn on_control(&mut self, m: Control) {
        if !self.kind.is_addressed_by(m.target) || m.sender == self.kind {
            return;
        }
        match m.command {
            ControlCommand::Shutdown => {
                tracing::info!(
                    service = self.kind.name(),
                    "shutdown requested by {:?}",
                    m.sender
                );
                request_shutdown();
            }
            ControlCommand::StopLearning => {
                tracing::info!(service = self.kind.name(), step = m.arg, "stop learning");
                self.stop_learning = true;
            }
            _ => {}
        }
    }

    /// Whether the supervisor's stop rule asked to freeze learning.
    pub fn stop_learning_requested(&self) -> bool {
        self.stop_learning
    }

    /// Records the last finished sequence number (reported in heartbeats).
    pub fn set_last_seq(&mut self, seq: u64) {
        heartbeat::set_last_seq(seq);
    }

    /// Sends a control message from this service.
    pub fn send_control(
        &mut self,
        command: ControlCommand,
        target: ServiceKind,
        arg: u64,
    ) -> Result<(), IpcError> {
        self.control_pub
            .send(Control {
                command,
                target,
                sender: self.kind,
                arg,
                ..Default::default()
            })
            .map(|_| ())
    }

    /// The wait used for receives inside the loop: the heartbeat interval, so control messages
    /// are never delayed, and main-loop turns never spaced, by more than one interval.
    pub fn poll_interval(&self) -> Duration {
        self.hb_interval
    }

    /// Writes `<out>/stats/<service>-<pid>.json`, with the publish→receive latency of every
    /// topic this process subscribes to (collected automatically from its subscribers).
    pub fn write_stats(&self) -> Result<(), ServiceError> {
        let mut stats = self.stats.clone();
        for (topic, h) in sol_ipc::stats::registry::snapshot() {
            stats.latency.entry(topic).or_insert_with(|| h.snapshot());
        }
        for (topic, n) in sol_ipc::stats::registry::sent() {
            *stats.sent.entry(topic).or_insert(0) += n;
        }
        write_json_atomic(
            &stats_path(&self.out_dir, self.kind, self.stats.pid),
            &stats,
        )
    }

    /// Persists this service's state (`<out>/state/<service>.json`, atomic).
    pub fn save_state<T: Serialize>(&self, state: &T) -> Result<(), ServiceError> {
        write_json_atomic(&state_path(&self.out_dir, self.kind), state)
    }

    /// Loads this service's persisted state from a previous instance of the same run.
    pub fn load_state<T: DeserializeOwned>(&self) -> Result<Option<T>, ServiceError> {
        read_json(&state_path(&self.out_dir, self.kind))
    }

    /// Marks the stats finished and writes them; call before returning from `main`.
    pub fn finish(mut self) -> Result<(), ServiceError> {
        heartbeat::set_phase(ServicePhase::Stopping);
        self.stats.finished = true;
        if sol_trace::enabled() {
            if let Err(e) = sol_trace::flush() {
                tracing::warn!(error = %e, "trace flush failed");
            }
            self.stats.add("trace_spans_dropped", sol_trace::dropped());
        }
        self.write_stats()?;
        tracing::info!(service = self.kind.name(), "service finished");
        Ok(())
    }
}
