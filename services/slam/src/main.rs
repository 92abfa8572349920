//! sol-slam-service: the pseudo RGB-D SLAM as a process — a thin loop around
//! [`sol_slam::Tracker`].
//!
//! - Takes its camera only from the camera service's calibration (`camera/info`, waited for
//!   `ipc.camera_info_timeout_ms` at start-up, also after a restart); a calibration that
//!   changes mid-run is reported (log, `camera_info_changes`) but the tracker keeps its own.
//! - Subscribes to frames, depth maps (the camera's dataset depth when `camera.publish_depth`,
//!   otherwise the depth service's predictions) and masks (labels of kind `DynamicMask`).
//! - Publishes a `PoseMsg` per frame (a frame without a pose says so: state ≠ Ok and an
//!   all-zero pose) and a keyframe bundle (`KeyframeHeader` + `[FeatureMatch]`) per keyframe.
//! - Writes `<out>/trajectory.tum` (and `trajectory.kitti` for KITTI sources,
//!   `trajectory.euroc.csv` for EuRoC sources) line by line,
//!   flushed; only posed frames are written.
//! - Depth: tracking never waits for depth it does not need. Realtime mode uses the newest depth
//!   map at most `slam.max_depth_age_frames` frames old (depth is only used to initialise and
//!   for new keyframes). Lockstep mode waits (up to `slam.lockstep_depth_timeout_ms`; in a
//!   learner-paced run at least 30 s longer than the depth service waits for learning) for the
//!   exact frame's depth, then acknowledges the frame.
//! - Depth on demand (realtime, predicted depth, `slam.depth_on_demand`): the service asks the
//!   depth service for the frames it needs — keyframe candidates, which wait for their own
//!   depth map while tracking goes on, and a frame to start a map from ([`demand`]).
//! - Resume after restart: the trajectory written so far is kept, and the map saved every
//!   `slam.map_save_every_keyframes` keyframes ([`map_file`]) is reloaded; the next frames
//!   relocalise against it, so the trajectory continues in the same world frame. Without a
//!   usable map the new map starts from the next frame with depth, placed at the last written
//!   pose (a possible jump is recorded in the log and the stats).

mod demand;
mod frame_log;
mod held;
mod map_file;
mod map_size;
mod order;
mod params;
mod pipeline;
mod resume;
mod timing;
mod trajectory;

use anyhow::Context;
use clap::Parser;
use pipeline::{Pipeline, Ports};
use sol_config::run::RunMode;
use sol_ipc::topics;
use sol_messages::ServiceKind;
use sol_runtime::camera_info::CameraInfoWatch;
use sol_runtime::lockstep::Acker;
use sol_runtime::service::{init_tracing, ServiceArgs, ServiceContext};
use sol_slam::Tracker;

/// How often the loop looks for the depth of a waiting keyframe candidate between frames.
const KEYFRAME_DEPTH_POLL: Duration = Duration::from_millis(3);
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "sol-slam-service")]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    init_tracing();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("slam: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    let mut ctx = ServiceContext::start(ServiceKind::Slam, args.service.clone())?;
    let cfg = ctx.config.clone();
    let timeout = Duration::from_millis(cfg.ipc.camera_info_timeout_ms);
    let Some(mut camera_info) =
        CameraInfoWatch::wait(&mut ctx, timeout).context("waiting for the camera's calibration")?
    else {
        ctx.finish()?;
        return Ok(());
    };
    let info = *camera_info.info();
    let cam = info
        .camera()
        .with_context(|| format!("the camera's calibration is not a camera: {info:?}"))?;
    let formats = trajectory::TrajectoryFormats::for_source(info.source_kind);
    let timing = timing::FrameTiming::new(&mut ctx, info.rate_hz, cfg.run.frame_stride);
    let lockstep = cfg.run.mode == RunMode::Lockstep;
    let mut tracker = Tracker::new(cam, params::tracker_params(&cfg, lockstep))?;

    let topt = sol_runtime::options::data(&cfg);
    let depth_topic = if cfg.camera.publish_depth {
        topics::SENSOR_DEPTH
    } else {
        topics::DEPTH
    };
    let acker = if lockstep {
        Some(Acker::new(&ctx.node, ServiceKind::Slam)?)
    } else {
        None
    };

    resume::resume(&mut ctx, &mut tracker)?;
    let out = ctx.out_dir.clone();
    let map_saver = map_file::MapSaver::start(&out, cfg.slam.map_save_every_keyframes)?;
    let writer = trajectory::TrajectoryWriter::open(&out, formats)?;
    let on_demand = !lockstep && !cfg.camera.publish_depth && cfg.slam.depth_on_demand;
    let demand = if on_demand {
        tracker.set_defer_keyframes(true);
        Some(demand::DepthDemand::new(&ctx)?)
    } else {
        None
    };
    // The ports last, the frame subscription last among them, right before the loop: a
    // realtime camera starts once its consumers have subscribed, and every frame that comes
    // while this service is still setting up replaces the one before it.
    let ports = Ports {
        depth: ctx.node.subscriber(depth_topic, &topt)?,
        labels: ctx.node.subscriber(topics::LABELS, &topt)?,
        pose: ctx.node.msg_publisher(topics::POSE, &topt)?,
        keyframes: ctx.node.publisher(
            topics::KEYFRAMES,
            &sol_runtime::options::events(&cfg).with_max_slice_len(4096),
        )?,
        frames: ctx.node.subscriber(topics::FRAMES, &topt)?,
    };
    let mut p = Pipeline::new(
        tracker,
        ports,
        demand,
        writer,
        frame_log::FrameLog::open(&out)?,
        timing,
        map_saver,
        lockstep,
        cfg.slam.use_masks,
        cfg.slam.max_depth_age_frames,
    );
    // Learner-paced runs hold a frame's depth back while a keyframe's learning steps run:
    // wait longer than the depth service waits for them, so the run does not depend on load.
    let depth_timeout_ms = if cfg.adapt.learner_paced(lockstep, cfg.run.adapt) {
        cfg.slam
            .lockstep_depth_timeout_ms
            .max(sol_config::adapt::LEARNER_PACED_WAIT_MS + 30_000)
    } else {
        cfg.slam.lockstep_depth_timeout_ms
    };
    // Realtime: frames that come before the first map are held for their own depth.
    let mut order = order::FrameOrder::new(
        acker,
        cfg.slam.keyframe_depth_wait_frames.max(1) as usize,
        Duration::from_millis(depth_timeout_ms),
    );
    while ctx.running() {
        // A keyframe waiting for its depth is made as soon as the depth comes, between frames.
        let wait = match p.keyframe_pending() {
            true => KEYFRAME_DEPTH_POLL.min(ctx.poll_interval()),
            false => ctx.poll_interval(),
        };
        let Some(frame) = p.ports.frames.recv_timeout(wait)? else {
            p.complete_pending_keyframe(&mut ctx)?;
            continue;
        };
        if let Some(changed) = camera_info.poll_change()? {
            tracing::warn!(
                ?changed,
                tracking = ?camera_info.info(),
                "the camera's calibration changed mid-run; tracking keeps the one it started \
                 with (restart the run to use the new one)"
            );
            ctx.stats.add("camera_info_changes", 1);
        }
        order.on_frame(&mut ctx, &mut p, *frame.header(), frame.payload())?;
    }
    order.finish(&mut ctx, &mut p)?;
    let Pipeline {
        tracker,
        map_saver,
        writer,
        map_size,
        ..
    } = p;
    tracker.wait_for_mapping()?;
    map_size.finish(&mut ctx, &tracker);
    if let Some(saver) = map_saver {
        saver.finish(&mut ctx.stats);
    }
    tracing::info!(path = %writer.tum_path.display(), "trajectory written");
    ctx.finish()?;
    Ok(())
}
