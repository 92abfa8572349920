//! `sol run`: start the configured services as child processes, watch their heartbeats and
//! progress ([`watchdog`]), restart crashed and stalled ones with exponential backoff, stop everything at end of stream or on
//! SIGINT/SIGTERM, remove the run's shared memory and write `<out>/report.json`.

mod budget;
mod children;
mod fault_effects;
mod faults;
mod keptup;
mod learning;
mod outcome;
mod progress;
mod realtime;
mod report;
mod watchdog;

use anyhow::Context;
use children::{Exit, ServiceProc};
use sol_config::run::RunOverrides;
use sol_config::SolConfig;
use sol_ipc::{topics, IpcNode, MsgPublisher, MsgSubscriber, TopicOptions};
use sol_messages::{CameraInfo, Control, ControlCommand, Heartbeat, ServiceKind, NO_SEQ};
use sol_runtime::service::{
    init_tracing, install_signal_handlers, last_signal, shutdown_requested,
};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Arguments of `sol run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Config file (default `config/7scenes.toml`).
    pub config: Option<PathBuf>,
    /// Dataset, output folder, pacing, frame count and selection, depth saving, adaptation.
    #[command(flatten)]
    pub run: sol_runtime::service::RunOverrideArgs,
    /// Fault schedule, e.g. `kill:depth@10s, stall:slam@12s+800ms, kill:camera@frame:200`
    /// (SIGKILL / SIGSTOP then SIGCONT; times after start or camera frame numbers); each
    /// fault's detection and restart go into `report.json` `faults`.
    #[arg(long, value_parser = faults::parse_arg)]
    pub faults: Option<faults::FaultSchedule>,
    /// Write a Chrome-trace / Perfetto JSON of the whole run to FILE: every service's spans
    /// (decode, publish, inference, segmentation, tracking and its stages, local BA, learning
    /// step, refiner swap) on one monotonic clock, and one flow per frame linking them across
    /// processes. Open it in ui.perfetto.dev or chrome://tracing. Off by default (then a span
    /// costs one branch); the pieces are kept in `<out>/trace/`.
    #[arg(long, value_name = "FILE.json")]
    pub trace: Option<PathBuf>,
}

/// Why the run ended.
#[derive(Debug, Clone, PartialEq)]
enum RunEnd {
    EndOfStream,
    Signal(i32),
    Failed(String),
    BadInput(String),
}

/// The supervisor's ports.
struct Ports {
    heartbeats: MsgSubscriber<Heartbeat>,
    control_sub: MsgSubscriber<Control>,
    control_pub: MsgPublisher<Control>,
    /// The camera's calibration, for the sequence length the progress line shows.
    camera_info: MsgSubscriber<CameraInfo>,
}

impl Ports {
    fn new(node: &IpcNode) -> anyhow::Result<Self> {
        let ctl = TopicOptions::control();
        Ok(Self {
            heartbeats: node.msg_subscriber(topics::HEARTBEAT, &ctl)?,
            control_sub: node.msg_subscriber(topics::CONTROL, &ctl)?,
            control_pub: node.msg_publisher(topics::CONTROL, &ctl)?,
            camera_info: node.msg_subscriber(topics::CAMERA_INFO, &TopicOptions::camera_info())?,
        })
    }

    fn send(&mut self, command: ControlCommand, target: ServiceKind, arg: u64) {
        let msg = Control {
            command,
            target,
            sender: ServiceKind::Supervisor,
            arg,
            ..Default::default()
        };
        if let Err(e) = self.control_pub.send(msg) {
            tracing::warn!(error = %e, "control send failed");
        }
    }
}

/// Runs `sol run`; the exit code is 0 at end of stream, 128+signal when interrupted, 2 for
/// bad input, 1 when a service failed beyond its restart limit, 3 when the run reached the end
/// of its stream but produced nothing useful (no pose at all, e.g. a sequence whose depth is
/// all zero).
pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    init_tracing();
    install_signal_handlers();
    let config_file = args
        .config
        .clone()
        .unwrap_or_else(|| PathBuf::from("config/7scenes.toml"));
    let mut cfg = SolConfig::load(&config_file)?;
    let overrides = args.run.overrides();
    overrides.apply(&mut cfg.run);
    cfg.validate(&config_file)?;
    let cpu_budget = cfg.resolve_budget(&config_file, sol_config::budget::available_cores())?;
    let out_dir = cfg.run.out_dir.clone();
    prepare_out_dir(&out_dir, &cfg)?;
    // `SOL_RUN_ID` fixes the run id (tests, or attaching tools to a run); else a fresh one.
    let run_id = match std::env::var("SOL_RUN_ID") {
        Ok(id) => {
            sol_ipc::validate_run_id(&id)?;
            id
        }
        Err(_) => sol_ipc::new_run_id(),
    };
    for stale in sol_ipc::cleanup::remove_stale_runs(Duration::from_secs(10)) {
        tracing::info!(
            run_id = stale,
            "removed shared memory of a dead earlier run"
        );
    }
    tracing::info!(run_id, config = %config_file.display(), out = %out_dir.display(),
        mode = cfg.run.mode.name(), "sol run");

    let dir = children::bin_dir()?;
    let mut procs = cfg
        .run
        .services
        .iter()
        .map(|s| {
            let kind = ServiceKind::from_name(s).context("unknown service")?;
            let launch = budget::launch_for(kind, &cpu_budget, cfg.depth.threads);
            ServiceProc::new(kind, &dir, launch)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    if cfg.run.record.is_some() {
        let launch = budget::launch_for(ServiceKind::Recorder, &cpu_budget, cfg.depth.threads);
        procs.push(ServiceProc::new(ServiceKind::Recorder, &dir, launch)?);
    }
    let mut child_args = vec![
        "--config".to_string(),
        config_file.display().to_string(),
        "--run-id".to_string(),
        run_id.clone(),
    ];
    child_args.extend(
        RunOverrides {
            out_dir: Some(out_dir.clone()),
            ..overrides
        }
        .to_args(),
    );
    if args.trace.is_some() {
        child_args.push("--trace".to_string());
    }

    let started = Instant::now();
    let started_ns = sol_ipc::clock::monotonic_ns();
    let (end, learning_summary, fault_report) = {
        let node = IpcNode::new(&run_id, "supervisor")?;
        let mut ports = Ports::new(&node)?;
        let mut learning = if cfg.run.adapt {
            Some(learning::Learning::new(&node, &cfg, &out_dir)?)
        } else {
            None
        };
        // Consumers first, the camera last, so no early frame meets an absent subscriber.
        procs.sort_by_key(|p| p.kind == ServiceKind::Camera);
        for p in procs.iter_mut() {
            p.spawn(&child_args)?;
        }
        let mut faults = args
            .faults
            .as_ref()
            .map(|f| faults::FaultRunner::new(f.0.clone(), Instant::now()));
        let mut progress = progress::Progress::new(cfg.run.frame_stride);
        let end = supervise(
            &cfg,
            &mut procs,
            &mut ports,
            learning.as_mut(),
            faults.as_mut(),
            &child_args,
            &mut progress,
        );
        progress.clear();
        tracing::info!(?end, "stopping services");
        let now = Instant::now();
        for p in procs.iter_mut() {
            p.watch.run_ended(now);
        }
        if let Some(f) = faults.as_mut() {
            f.resume_all(&procs);
        }
        let fault_report = faults.map(|f| (f.to_json(), f.seams()));
        ports.send(ControlCommand::Shutdown, ServiceKind::Any, 0);
        children::stop_all(&mut procs, Duration::from_millis(cfg.run.shutdown_grace_ms));
        let regressions = learning.as_ref().map(|l| l.regressions().to_vec());
        (
            end,
            learning.map(|l| l.summary()).unwrap_or_default(),
            fault_report.map(|(json, seams)| (json, seams, regressions)),
        )
    }; // supervisor node and ports dropped here, before the cleanup
    let cleanup = sol_ipc::cleanup::remove_run_resources(&run_id).unwrap_or_else(|e| {
        tracing::warn!(error = %e, "cleanup failed");
        (0, 0)
    });
    if let Some(file) = &args.trace {
        write_trace(&out_dir, file, started_ns);
    }
    let stats = report::read_stats(&out_dir);
    let slam_ran = procs.iter().any(|p| p.kind == ServiceKind::Slam);
    let outcome = outcome::assess(&stats, slam_ran);
    let useless = outcome.as_ref().and_then(|o| o.useless.clone());
    for w in outcome.iter().flat_map(|o| &o.warnings) {
        tracing::warn!("{w}");
    }
    let (reason, detail, code) = match &end {
        RunEnd::EndOfStream => match useless {
            Some(why) => {
                tracing::error!("the run produced nothing useful: {why}");
                ("no_output", why, 3)
            }
            None => ("end_of_stream", String::new(), 0u8),
        },
        RunEnd::Signal(s) => (
            "signal",
            format!("signal {s}"),
            128u8.saturating_add(*s as u8),
        ),
        RunEnd::Failed(d) => ("failed", d.clone(), 1),
        RunEnd::BadInput(d) => ("bad_input", d.clone(), 2),
    };
    let summary = report::RunSummary {
        run_id: &run_id,
        config_file: &config_file,
        config: &cfg,
        exit_reason: reason,
        exit_detail: detail,
        duration_s: started.elapsed().as_secs_f64(),
        procs: &procs,
        cleanup,
        learning: learning_summary,
        budget: &cpu_budget,
    };
    let mut report = report::build(&summary, &stats);
    if let (Some(o), Some(obj)) = (&outcome, report.as_object_mut()) {
        obj.insert("outcome".to_string(), o.to_json());
    }
    if let (Some((mut f, seams, regressions)), Some(obj)) = (fault_report, report.as_object_mut()) {
        fault_effects::annotate(&mut f, &seams, &out_dir, regressions.as_deref());
        obj.insert("faults".to_string(), f);
    }
    if let Some(obj) = report.as_object_mut() {
        obj.insert(
            "watchdog".to_string(),
            watchdog::to_json(&cfg, &procs, started),
        );
    }
    let path = out_dir.join("report.json");
    sol_runtime::service::write_json_atomic(&path, &report)?;
    tracing::info!(report = %path.display(), reason, "run finished");
    println!("{}", keptup::summary_line(&report));
    Ok(ExitCode::from(code))
}

/// What a run leaves in its output folder and a restarted service reads back or appends to.
/// A new run clears them: a trajectory left from an earlier run in the same folder made the
/// SLAM "resume" from that run's last pose and drop every new pose not later than it, and
/// old depth PNGs were scored together with the new ones.
const PREVIOUS_RUN_FILES: [&str; 7] = [
    "trajectory.tum",
    "trajectory.kitti",
    "trajectory.euroc.csv",
    fault_effects::FRAME_LOG,
    "refiners.safetensors",
    "loss.csv",
    "report.json",
];
/// Folders of the same kind (see [`PREVIOUS_RUN_FILES`]).
const PREVIOUS_RUN_DIRS: [&str; 4] = ["stats", "state", "depth", "trace"];

/// `--trace FILE`: merges the services' trace files (`<out>/trace/`) into `file`; a failure
/// is a warning (the run's other outputs stand).
fn write_trace(out_dir: &Path, file: &Path, started_ns: u64) {
    let dir = sol_runtime::service::trace_dir(out_dir);
    let window = (started_ns, sol_ipc::clock::monotonic_ns());
    match sol_trace::merge::write_merged(&dir, file, Some(window)) {
        Ok(s) => tracing::info!(trace = %file.display(), files = s.files, spans = s.spans,
            flows = s.flows, bad_lines = s.bad_lines, "trace written"),
        Err(e) => tracing::warn!(error = %e, "trace not written"),
    }
}

/// Creates the output folder, clears what an earlier run left in it ([`PREVIOUS_RUN_FILES`],
/// [`PREVIOUS_RUN_DIRS`]; other files are kept) and writes the effective configuration to
/// `config.toml`.
fn prepare_out_dir(out_dir: &Path, cfg: &SolConfig) -> anyhow::Result<()> {
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("cannot create output folder {}", out_dir.display()))?;
    let mut cleared = Vec::new();
    for sub in PREVIOUS_RUN_DIRS {
        let d = out_dir.join(sub);
        if d.exists() {
            std::fs::remove_dir_all(&d).with_context(|| format!("cannot clear {}", d.display()))?;
            cleared.push(sub);
        }
    }
    for name in PREVIOUS_RUN_FILES {
        let f = out_dir.join(name);
        if f.exists() {
            std::fs::remove_file(&f).with_context(|| format!("cannot clear {}", f.display()))?;
            cleared.push(name);
        }
    }
    if !cleared.is_empty() {
        tracing::warn!(out = %out_dir.display(), cleared = ?cleared, "output folder held an earlier run; cleared it");
    }
    match toml::to_string(cfg) {
        Ok(text) => std::fs::write(out_dir.join("config.toml"), text)
            .with_context(|| format!("cannot write {}", out_dir.join("config.toml").display()))?,
        Err(e) => tracing::warn!(error = %e, "effective config not serialisable"),
    }
    Ok(())
}

/// Restart delay after `restarts` previous restarts in a row: `base · 2^restarts`, capped.
fn backoff(cfg: &SolConfig, restarts: u32) -> Duration {
    let ms = cfg
        .run
        .restart_backoff_ms
        .saturating_mul(1u64 << restarts.min(20))
        .min(cfg.run.restart_backoff_max_ms);
    Duration::from_millis(ms)
}

/// The supervision loop; returns why the run ends.
fn supervise(
    cfg: &SolConfig,
    procs: &mut [ServiceProc],
    ports: &mut Ports,
    mut learning: Option<&mut learning::Learning>,
    mut faults: Option<&mut faults::FaultRunner>,
    child_args: &[String],
    progress: &mut progress::Progress,
) -> RunEnd {
    let hb_timeout = Duration::from_millis(cfg.run.heartbeat_timeout_ms);
    let thresholds = watchdog::Thresholds::from_config(cfg);
    let mut eos: Option<(u64, Instant)> = None;
    let mut source_frames: Option<u64> = None;
    loop {
        if shutdown_requested() {
            return RunEnd::Signal(last_signal());
        }
        // Block on the heartbeat topic's event (heartbeats arrive every interval).
        match ports.heartbeats.recv_timeout(Duration::from_millis(50)) {
            Ok(Some(hb)) => on_heartbeat(procs, &hb),
            Ok(None) => {}
            Err(e) => tracing::warn!(error = %e, "heartbeat receive failed"),
        }
        while let Ok(Some(hb)) = ports.heartbeats.try_recv() {
            on_heartbeat(procs, &hb);
        }
        while let Ok(Some(m)) = ports.control_sub.try_recv() {
            if m.command == ControlCommand::EndOfStream && eos.is_none() {
                tracing::info!(last_seq = m.arg, "end of stream");
                eos = Some((m.arg, Instant::now()));
            }
        }
        if let Some(l) = learning.as_deref_mut() {
            match l.poll() {
                Ok(Some(step)) => {
                    tracing::info!(step, "stop rule fired: StopLearning");
                    ports.send(ControlCommand::StopLearning, ServiceKind::Depth, step);
                    ports.send(ControlCommand::StopLearning, ServiceKind::Adapt, step);
                }
                Ok(None) => {}
                Err(e) => tracing::warn!(error = %e, "loss report handling failed"),
            }
        }
        while let Ok(Some(info)) = ports.camera_info.try_recv() {
            source_frames = Some(info.frames);
        }
        progress.tick(progress_state(
            cfg,
            procs,
            source_frames,
            learning.as_deref().map(|l| l.last_step().unwrap_or(0)),
        ));
        if let Some(end) = check_children(cfg, procs, child_args, &thresholds, &mut eos) {
            return end;
        }
        if let Some(f) = faults.as_deref_mut() {
            f.poll(procs);
        }
        if let Some((last_seq, at)) = eos {
            let caught_up = procs
                .iter()
                .filter(|p| p.kind != ServiceKind::Camera && p.is_running())
                .all(|p| p.last_seq != NO_SEQ && p.last_seq >= last_seq);
            if caught_up || at.elapsed() > hb_timeout {
                return RunEnd::EndOfStream;
            }
        }
        if procs
            .iter()
            .all(|p| !p.is_running() && p.restart_at.is_none())
        {
            return RunEnd::EndOfStream;
        }
    }
}

/// What the progress line shows now: the services' newest finished frames, the sequence's
/// end (from the camera's `CameraInfo`: its frame count, cut by `run.max_frames`; unknown for
/// a live source) and the learning steps.
fn progress_state(
    cfg: &SolConfig,
    procs: &[ServiceProc],
    source_frames: Option<u64>,
    steps: Option<u64>,
) -> progress::ProgressState {
    let seq_of = |kind: ServiceKind| {
        procs
            .iter()
            .find(|p| p.kind == kind)
            .map(|p| p.last_seq)
            .filter(|&s| s != NO_SEQ)
    };
    let stride = cfg.run.frame_stride.max(1);
    let end = source_frames
        .filter(|&n| n > 0)
        .map(|n| match cfg.run.max_frames {
            0 => n,
            m => n.min(
                m.saturating_mul(stride)
                    .saturating_add(cfg.run.frame_stride_offset),
            ),
        });
    progress::ProgressState {
        camera_seq: seq_of(ServiceKind::Camera),
        end,
        fps: 0.0,
        slam_seq: seq_of(ServiceKind::Slam),
        depth_seq: seq_of(ServiceKind::Depth),
        steps,
        restarts: procs.iter().map(|p| p.restarts).sum(),
    }
}

fn on_heartbeat(procs: &mut [ServiceProc], hb: &Heartbeat) {
    if let Some(p) = procs
        .iter_mut()
        .find(|p| p.kind == hb.service && p.pid == hb.pid && p.is_running())
    {
        // When it was sent (CLOCK_MONOTONIC, like `Instant`): a supervisor slow to drain the
        // topic must not turn its own delay into the service's silence.
        let age = sol_ipc::clock::monotonic_ns().saturating_sub(hb.time_ns);
        let now = Instant::now();
        let sent = now.checked_sub(Duration::from_nanos(age)).unwrap_or(now);
        p.last_heartbeat = Some(sent);
        p.last_seq = hb.last_seq;
        p.watch.on_heartbeat(hb, sent);
    }
}

/// Reaps exited children, kills stalled ones ([`watchdog`]), schedules and performs restarts.
fn check_children(
    cfg: &SolConfig,
    procs: &mut [ServiceProc],
    child_args: &[String],
    thresholds: &watchdog::Thresholds,
    eos: &mut Option<(u64, Instant)>,
) -> Option<RunEnd> {
    let camera_seq = procs
        .iter()
        .find(|p| p.kind == ServiceKind::Camera)
        .map_or(NO_SEQ, |p| p.last_seq);
    // One instant for every check, taken right after the heartbeats were drained: a kill
    // below that takes a while (reaping a large process) must not make the others look silent.
    let now = Instant::now();
    for p in procs.iter_mut() {
        if p.is_running() {
            let exit = p.poll_exit();
            let verdict = if exit.is_none() {
                let waiting = watchdog::input_waiting(p, camera_seq);
                let inst = watchdog::Instance::of(p);
                let mut sample = || watchdog::sample_work(inst.pid);
                p.watch.check(thresholds, &inst, waiting, now, &mut sample)
            } else {
                watchdog::Verdict::Fine
            };
            if let watchdog::Verdict::Restart(why) = verdict {
                tracing::warn!(
                    service = p.kind.name(),
                    pid = p.pid,
                    why,
                    "watchdog: killing (SIGKILL) and restarting"
                );
                p.kill_and_reap();
                schedule_restart(cfg, p);
            } else if let Some(exit) = exit {
                match exit {
                    Exit::Finished => {
                        tracing::info!(service = p.kind.name(), "finished");
                        if p.kind == ServiceKind::Camera && eos.is_none() {
                            *eos = Some((p.last_seq, Instant::now()));
                        }
                        p.done = Some(Exit::Finished);
                    }
                    Exit::BadInput => {
                        p.done = Some(Exit::BadInput);
                        return Some(RunEnd::BadInput(format!(
                            "{} rejected its input (exit code 2)",
                            p.kind.name()
                        )));
                    }
                    Exit::Crashed(why) => {
                        tracing::warn!(service = p.kind.name(), pid = p.pid, why, "crashed");
                        schedule_restart(cfg, p);
                    }
                }
            }
        }
        if let Some(at) = p.restart_at {
            if p.crash_streak >= cfg.run.max_restarts {
                p.restart_at = None;
                p.done = Some(Exit::Crashed("restart limit".into()));
                return Some(RunEnd::Failed(format!(
                    "{} crashed {} times in a row (limit {})",
                    p.kind.name(),
                    p.crash_streak + 1,
                    cfg.run.max_restarts
                )));
            }
            if Instant::now() >= at {
                p.restarts += 1;
                p.crash_streak += 1;
                tracing::info!(service = p.kind.name(), restart = p.restarts, "restarting");
                if let Err(e) = p.spawn(child_args) {
                    return Some(RunEnd::Failed(format!("{e:#}")));
                }
            }
        }
    }
    None
}

/// Whether an instance that lived `lived` ends a crash loop (`run.restart_backoff_reset_ms`).
fn ends_crash_loop(cfg: &SolConfig, lived: Duration) -> bool {
    let reset = cfg.run.restart_backoff_reset_ms;
    reset > 0 && lived >= Duration::from_millis(reset)
}

fn schedule_restart(cfg: &SolConfig, p: &mut ServiceProc) {
    if ends_crash_loop(cfg, p.spawned_at.elapsed()) {
        p.crash_streak = 0;
    }
    let delay = backoff(cfg, p.crash_streak);
    tracing::info!(service = p.kind.name(), ?delay, "restart scheduled");
    p.restart_at = Some(Instant::now() + delay);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_and_caps() {
        let cfg = SolConfig::default();
        assert_eq!(backoff(&cfg, 0), Duration::from_millis(100));
        assert_eq!(backoff(&cfg, 1), Duration::from_millis(200));
        assert_eq!(backoff(&cfg, 3), Duration::from_millis(800));
        assert_eq!(backoff(&cfg, 30), Duration::from_millis(5000));
    }

    #[test]
    fn a_long_lived_instance_ends_the_crash_loop() {
        let mut cfg = SolConfig::default();
        assert!(!ends_crash_loop(&cfg, Duration::from_millis(9_999)));
        assert!(ends_crash_loop(&cfg, Duration::from_secs(16)));
        cfg.run.restart_backoff_reset_ms = 0;
        assert!(!ends_crash_loop(&cfg, Duration::from_secs(3600)));
    }

    /// A new run in a used folder starts from nothing: the earlier run's trajectory, state,
    /// checkpoint and depth maps are gone; a file that is not a run output is kept.
    #[test]
    fn a_new_run_clears_what_an_earlier_run_left() {
        let tmp = std::env::temp_dir().join(format!("sol-prepare-{}", std::process::id()));
        std::fs::create_dir_all(tmp.join("state")).unwrap();
        std::fs::create_dir_all(tmp.join("depth")).unwrap();
        std::fs::write(tmp.join("state/slam-map.bin"), b"old").unwrap();
        std::fs::write(tmp.join("depth/1.png"), b"old").unwrap();
        for f in PREVIOUS_RUN_FILES {
            std::fs::write(tmp.join(f), b"old").unwrap();
        }
        std::fs::write(tmp.join("notes.txt"), b"mine").unwrap();
        prepare_out_dir(&tmp, &SolConfig::default()).unwrap();
        for f in PREVIOUS_RUN_FILES {
            assert!(!tmp.join(f).exists(), "{f} left over");
        }
        for d in PREVIOUS_RUN_DIRS {
            assert!(!tmp.join(d).exists(), "{d} left over");
        }
        assert!(tmp.join("notes.txt").exists());
        assert!(tmp.join("config.toml").exists());
        std::fs::remove_dir_all(&tmp).unwrap();
    }
}
