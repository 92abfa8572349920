//! sol-camera-service: reads a dataset through a [`sol_datasets::FrameSource`] and publishes its
//! frames (and, in RGB-D mode, the dataset's depth) on the run's shared-memory topics.
//!
//! - Pacing: *realtime* (dataset timestamps × `camera.speed`) or *lockstep* (the next frame only
//!   after every expected consumer acknowledged the last one; a missing acknowledgement for
//!   `ipc.lockstep_resend_ms` re-publishes the frame, e.g. for a restarted consumer).
//! - Frame selection: every `run.frame_stride`-th dataset frame, minus the seeded random drops
//!   of `run.drop_fraction`; frames keep their dataset sequence numbers and timestamps (so
//!   realtime pacing follows dataset time and the rate drops). `run.max_frames` counts
//!   *published* frames.
//! - Resume: the last published sequence number (and the number of frames published) is
//!   persisted atomically in `<out>/state/camera.json` (scoped by run id); a restarted camera
//!   continues with the next selected frame after it. In lockstep a frame is recorded only
//!   once every consumer acknowledged it, so a frame the camera died waiting for is published
//!   again. `--resume-from N` overrides the position.
//! - Bad input: a missing folder or index file exits with code 2 and a message naming the path
//!   (the supervisor should not restart it); a corrupt image is skipped with a warning and
//!   counted (`frames_skipped`).
//! - Calibration: the source's camera (its calibration file, else `[camera.intrinsics]`) goes
//!   out as a `CameraInfo` on `camera/info` before the first frame; the topic keeps the last
//!   sample and every wait of the camera hands it to consumers that subscribed since (a
//!   restarted SLAM or depth service), so no other service opens the dataset. A source without
//!   a calibration is bad input when the SLAM or the learning runs.
//! - Live source: `camera.source = "pipe:WxH@FPS:rgb24|gray8[:PATH]"` reads raw frames from
//!   stdin or a FIFO ([`sol_datasets::pipe`]), realtime only, published as they arrive; a
//!   stall is a warned, counted gap (`stream_gaps`), the writer closing the pipe the end of
//!   the stream.
//! - End of stream: `Control { EndOfStream, arg = last seq }` to the supervisor, then the camera
//!   stays up (heartbeating) until `Shutdown`, at most [`LINGER`].

mod pacing;
mod select;
mod source;
mod state;

use anyhow::Context;
use clap::Parser;
use sol_config::run::RunMode;
use sol_datasets::pipe::{is_pipe, PipeSource, PipeSpec};
use sol_datasets::v4l2::{is_v4l2, V4l2Source, V4l2Spec};
use sol_datasets::{open_dataset, DatasetError, Frame, FrameSource};
use sol_ipc::{clock, topics, Publisher};
use sol_messages::{ControlCommand, DepthHeader, FrameHeader, PixelFormat, ServiceKind};
use sol_runtime::camera_info::CameraInfoPublisher;
use sol_runtime::lockstep::{GateResult, LockstepGate};
use sol_runtime::service::{init_tracing, ServiceArgs, ServiceContext};
use state::CameraState;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Exit code for bad input (missing dataset / index / calibration): restarting cannot help.
const EXIT_BAD_INPUT: u8 = 2;
/// How long the camera stays up after the end of the stream waiting for `Shutdown`.
const LINGER: Duration = Duration::from_secs(60);
/// How long to wait for the expected consumers to subscribe before the first frame.
const SUBSCRIBE_WAIT: Duration = Duration::from_secs(120);

/// Command line: the common service arguments plus the resume override.
#[derive(Parser, Debug)]
#[command(name = "sol-camera-service")]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Start at this frame instead of the persisted progress.
    #[arg(long)]
    resume_from: Option<u64>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    init_tracing();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("camera: {e:#}");
            if e.downcast_ref::<DatasetError>().is_some()
                || e.downcast_ref::<sol_geometry::CameraError>().is_some()
            {
                ExitCode::from(EXIT_BAD_INPUT)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Publishing side of the camera.
struct Ports {
    frames: Publisher<FrameHeader, u8>,
    depth: Option<Publisher<DepthHeader, f32>>,
    info: CameraInfoPublisher,
    camera_id: u32,
}

impl Ports {
    /// Hands the calibration to consumers that subscribed since the last call (iceoryx2
    /// delivers a topic's history only when its publisher updates its connections).
    fn refresh_info(&self) {
        if let Err(e) = self.info.refresh() {
            tracing::debug!(error = %e, "camera info refresh failed");
        }
    }

    fn publish(&self, f: &Frame, capture_ns: u64) -> anyhow::Result<()> {
        // The frame's flow starts at its decode and goes on here (see sol_trace).
        let span = sol_trace::span("publish", f.seq);
        span.flow(f.seq);
        self.refresh_info();
        let mut loan = self.frames.loan(f.pixels.len())?;
        *loan.header_mut() = FrameHeader {
            seq: f.seq,
            dataset_time_s: f.timestamp,
            capture_ns,
            width: f.width,
            height: f.height,
            stride: f.stride() as u32,
            format: match f.format {
                sol_datasets::PixelFormat::Gray8 => PixelFormat::Gray8,
                sol_datasets::PixelFormat::Rgb8 => PixelFormat::Rgb8,
            },
            camera_id: self.camera_id,
            ..Default::default()
        };
        loan.write_from_slice(&f.pixels);
        loan.send()?;
        if let Some(depth) = &self.depth {
            // One depth map per frame; all zeros (= no depth) when the dataset has none for it.
            let n = f.width as usize * f.height as usize;
            let mut loan = depth.loan(n)?;
            *loan.header_mut() = DepthHeader {
                frame_seq: f.seq,
                dataset_time_s: f.timestamp,
                width: f.width,
                height: f.height,
                model_version: 0,
                ..Default::default()
            };
            loan.write_from_slice(&f.depth);
            loan.send()?;
        }
        Ok(())
    }
}

/// Sleeps until `deadline` in heartbeat-sized steps; false if the service must stop.
fn sleep_until(ctx: &mut ServiceContext, ports: &Ports, deadline: Instant) -> bool {
    loop {
        if !ctx.running() {
            return false;
        }
        ports.refresh_info();
        let now = Instant::now();
        if now >= deadline {
            return true;
        }
        std::thread::sleep((deadline - now).min(ctx.poll_interval()));
    }
}

/// Waits (heartbeating) until `n` subscribers are attached to `frames`, up to [`SUBSCRIBE_WAIT`].
fn wait_for_consumers(ctx: &mut ServiceContext, ports: &Ports, n: usize) -> bool {
    let frames = &ports.frames;
    let start = Instant::now();
    while frames.subscriber_count() < n {
        if !ctx.running() {
            return false;
        }
        // The consumers take their camera from the calibration before they subscribe.
        ports.refresh_info();
        if start.elapsed() > SUBSCRIBE_WAIT {
            tracing::warn!(
                expected = n,
                attached = frames.subscriber_count(),
                "starting without all consumers"
            );
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    if let Err(e) = frames.update_connections() {
        tracing::warn!(error = %e, "update_connections failed");
    }
    true
}

/// Lockstep: waits for every acknowledgement of `frame`, re-publishing it when one is missing
/// for the resend period. False if the service must stop.
fn await_acks(
    ctx: &mut ServiceContext,
    gate: &mut LockstepGate,
    ports: &Ports,
    frame: &Frame,
    resend: Duration,
) -> anyhow::Result<bool> {
    let mut since = Instant::now();
    loop {
        if !ctx.running() {
            return Ok(false);
        }
        // A consumer restarted while the camera waits for it needs the calibration first.
        ports.refresh_info();
        match gate.wait(frame.seq, ctx.poll_interval())? {
            GateResult::Complete => return Ok(true),
            GateResult::Shutdown => return Ok(false),
            GateResult::TimedOut { missing } => {
                if since.elapsed() >= resend {
                    tracing::warn!(
                        seq = frame.seq,
                        ?missing,
                        "acknowledgement missing, re-publishing frame"
                    );
                    ports.publish(frame, clock::monotonic_ns())?;
                    ctx.stats.add("frames_republished", 1);
                    since = Instant::now();
                }
            }
        }
    }
}

/// Whether a service of the run takes its camera from the calibration: the SLAM, and the
/// depth service when it learns.
fn needs_calibration(cfg: &sol_config::SolConfig) -> bool {
    let runs = |s: &str| cfg.run.services.iter().any(|x| x == s);
    runs("slam") || (runs("depth") && cfg.run.adapt)
}

fn run(args: Args) -> anyhow::Result<()> {
    let mut ctx = ServiceContext::start(ServiceKind::Camera, args.service.clone())?;
    let cfg = ctx.config.clone();
    let live = is_pipe(&cfg.camera.source) || is_v4l2(&cfg.camera.source);
    let (dataset, mut src): (PathBuf, Box<dyn FrameSource>) = if live {
        if cfg.run.mode == RunMode::Lockstep {
            return Err(DatasetError::PipeSpec {
                spec: cfg.camera.source.clone(),
                reason: "a live source runs in realtime mode only (--mode realtime)".into(),
            }
            .into());
        }
        let stall = Duration::from_millis(cfg.camera.pipe_stall_ms);
        let opts = source::open_options(&cfg.camera)?;
        let src: Box<dyn FrameSource> = if is_v4l2(&cfg.camera.source) {
            let spec = V4l2Spec::parse(&cfg.camera.source)?;
            Box::new(
                V4l2Source::open(spec, &opts, stall)?
                    .with_wait_hook(sol_runtime::heartbeat::mark_progress),
            )
        } else {
            let spec = PipeSpec::parse(&cfg.camera.source)?;
            Box::new(
                PipeSource::open(spec, &opts, stall)?
                    .with_wait_hook(sol_runtime::heartbeat::mark_progress),
            )
        };
        (PathBuf::from(&cfg.camera.source), src)
    } else {
        let dataset = cfg.run.dataset_path();
        let src = open_dataset(&dataset, &source::open_options(&cfg.camera)?)?;
        (dataset, Box::new(src))
    };
    let info = src.info().clone();
    ctx.stats.info.extend(source::describe(&info));
    tracing::info!(dataset = %dataset.display(), frames = info.frames, calibration = ?info.calibration, "dataset opened");
    let mut info_pub = CameraInfoPublisher::new(&ctx.node)?;
    match source::camera_info(&info) {
        Some(msg) => {
            info_pub.publish(msg)?;
        }
        None if needs_calibration(&cfg) => {
            return Err(DatasetError::Missing {
                what: "calibration (a camera.toml in the dataset, or [camera.intrinsics] in the \
                       config) that the SLAM and the learning need",
                path: dataset,
            }
            .into())
        }
        None => tracing::warn!("the source has no calibration: no camera info published"),
    }

    let run_id = ctx.node.run_id().to_string();
    let persisted: Option<CameraState> = ctx.load_state()?;
    let start = state::resume_point(args.resume_from, persisted.as_ref(), &run_id).min(info.frames);
    src.seek(start)?;
    if start > 0 {
        tracing::info!(seq = start, "resuming");
        ctx.stats
            .info
            .insert("resumed_from".into(), start.to_string());
    }
    ctx.stats
        .info
        .insert("frame_stride".into(), cfg.run.frame_stride.to_string());
    if cfg.run.drop_fraction > 0.0 {
        ctx.stats.info.insert(
            "drop_fraction".into(),
            format!("{} (seed {})", cfg.run.drop_fraction, cfg.run.drop_seed),
        );
    }
    let mut published = state::published_before(persisted.as_ref(), &run_id);

    // Size the topics from the calibration, or from the first readable frame.
    let (w, h) = match &info.camera {
        Some(c) => (c.width as usize, c.height as usize),
        None => (640, 480),
    };
    let mut topt = sol_runtime::options::data(&cfg);
    if cfg.run.mode == RunMode::Lockstep {
        // A lockstep consumer whose buffer stays full is busy (learning, waiting for depth)
        // with copies of the current frame queued already: drop the new copy for it rather
        // than block, or the camera's main loop (stuck in the publish, no control messages,
        // no acknowledgements read) and a busy consumer wait for each other. A dropped frame is
        // re-published after `ipc.lockstep_resend_ms`, so nothing is lost. (The retries of a
        // held-back publish count as progress for the watchdog: a wait for that consumer.)
        topt.max_block = Some(Duration::from_millis(cfg.ipc.lockstep_resend_ms / 2));
    }
    let frames = ctx
        .node
        .publisher::<FrameHeader, u8>(topics::FRAMES, &topt.with_max_slice_len(w * h * 3))?;
    let depth =
        if cfg.camera.publish_depth {
            Some(ctx.node.publisher::<DepthHeader, f32>(
                topics::SENSOR_DEPTH,
                &topt.with_max_slice_len(w * h),
            )?)
        } else {
            None
        };
    let ports = Ports {
        frames,
        depth,
        info: info_pub,
        camera_id: cfg.camera.camera_id,
    };
    let expected: Vec<ServiceKind> = if cfg.camera.lockstep_consumers.is_empty() {
        LockstepGate::expected_from_config(&cfg)
    } else {
        cfg.camera
            .lockstep_consumers
            .iter()
            .filter_map(|s| ServiceKind::from_name(s))
            .collect()
    };
    let lockstep = cfg.run.mode == RunMode::Lockstep;
    let mut gate = if lockstep {
        Some(LockstepGate::new(&ctx.node, expected.clone())?)
    } else {
        None
    };
    let resend = Duration::from_millis(cfg.ipc.lockstep_resend_ms);
    ctx.stats
        .info
        .insert("pacing".into(), cfg.run.mode.name().to_string());

    let mut clock_rt = pacing::RealtimeClock::new(cfg.camera.speed);
    let mut frame = Frame::default();
    let mut last_published = persisted
        .filter(|s| s.run_id == run_id)
        .map(|s| s.last_published_seq);
    // The recorder (`run.record`) subscribes to the frames too, without acknowledging them:
    // wait for it as well, so a lockstep recording starts with the first frame.
    let subscribers = expected.len() + usize::from(cfg.run.record.is_some());
    let mut stopped = !wait_for_consumers(&mut ctx, &ports, subscribers);
    let mut next = select::next_frame(&cfg.run, start, info.frames);
    while !stopped && !select::limit_reached(&cfg.run, published) {
        ctx.stats.add("frames_dropped", next.dropped);
        let Some(index) = next.index else {
            break;
        };
        next = select::next_frame(&cfg.run, index + 1, info.frames);
        if !ctx.running() {
            stopped = true;
            break;
        }
        if src.position() != index {
            src.seek(index)?;
        }
        let decode_start = sol_trace::now_ns();
        match src.read_next(&mut frame) {
            Ok(true) => {
                ctx.stats.add("frames_read", 1);
                let dur = sol_trace::now_ns().saturating_sub(decode_start);
                sol_trace::record_with_flow("decode", frame.seq, decode_start, dur, frame.seq);
            }
            Ok(false) => break,
            Err(e @ DatasetError::StreamGap { .. }) => {
                tracing::warn!("gap in the stream: {e}");
                ctx.stats.add("stream_gaps", 1);
                continue;
            }
            Err(e) if e.is_frame_error() => {
                tracing::warn!("skipping frame: {e}");
                ctx.stats.add("frames_skipped", 1);
                continue;
            }
            Err(e) => return Err(e).context("reading the dataset"),
        }
        // A live source is paced by its writer: a frame goes out when it arrives.
        if !lockstep && !live && !sleep_until(&mut ctx, &ports, clock_rt.due(frame.timestamp)) {
            stopped = true;
            break;
        }
        ports.publish(&frame, clock::monotonic_ns())?;
        ctx.stats.add("frames_published", 1);
        if cfg.camera.publish_depth {
            ctx.stats.add("depth_published", 1);
        }
        published += 1;
        // Exact over restarts (`published` comes back from the state file, written per frame).
        ctx.stats.set_total("frames_published", published);
        last_published = Some(frame.seq);
        ctx.set_last_seq(frame.seq);
        if let Some(gate) = gate.as_mut() {
            if !await_acks(&mut ctx, gate, &ports, &frame, resend)? {
                stopped = true;
                break;
            }
        }
        // Lockstep: the frame counts as done only once every consumer acknowledged it, so a
        // camera killed while waiting re-publishes it after its restart instead of skipping
        // it (a consumer that has it already acknowledges the copy without redoing it).
        ctx.save_state(&CameraState {
            run_id: run_id.clone(),
            last_published_seq: frame.seq,
            finished: false,
            published,
        })?;
    }
    // The stream is over: the heartbeats go on, the supervisor stops expecting progress.
    ctx.stopping();
    if !stopped {
        let last = last_published.unwrap_or(sol_messages::NO_SEQ);
        if let Some(seq) = last_published {
            ctx.save_state(&CameraState {
                run_id: run_id.clone(),
                last_published_seq: seq,
                finished: true,
                published,
            })?;
        }
        ctx.send_control(ControlCommand::EndOfStream, ServiceKind::Supervisor, last)?;
        tracing::info!(last_seq = last, "end of stream");
        ctx.stats.info.insert("end_of_stream".into(), "true".into());
        ctx.write_stats()?;
        let _ = sleep_until(&mut ctx, &ports, Instant::now() + LINGER);
    }
    ctx.finish()?;
    Ok(())
}
