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
mod params;
mod pipeline;
mod timing;
mod trajectory;

use anyhow::Context;
use clap::Parser;
use pipeline::{DepthUse, Pipeline, Ports};
use sol_config::run::RunMode;
use sol_ipc::topics;
use sol_messages::ServiceKind;
use sol_runtime::camera_info::CameraInfoWatch;
use sol_runtime::lockstep::Acker;
use sol_runtime::service::{init_tracing, ServiceArgs, ServiceContext};
use sol_slam::{Tracker, TrackingState};
use std::process::ExitCode;
use std::time::{Duration, Instant};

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
    let mut acker = if lockstep {
        Some(Acker::new(&ctx.node, ServiceKind::Slam)?)
    } else {
        None
    };

    // Resume: keep the trajectory written so far; relocalise against the map the previous
    // instance saved, or (no usable map) start a new map at the trajectory's last pose.
    let out = ctx.out_dir.clone();
    let tum_path = out.join("trajectory.tum");
    let last = trajectory::last_pose(&tum_path);
    if let Some((_, pose)) = last {
        tracker.set_initial_pose(0, pose);
        ctx.stats.info.insert("resumed".into(), "true".into());
    }
    let restored = match map_file::load(&out, &mut ctx.stats) {
        Some(map) => tracker.restore_map(map, last.map(|(_, p)| p))?,
        None => None,
    };
    match (restored, last) {
        (Some(m), _) => {
            tracing::warn!(
                keyframes = m.keyframes,
                points = m.points,
                "resuming: saved map restored, relocalising against it"
            );
            ctx.stats.add("map_restored_keyframes", m.keyframes as u64);
        }
        (None, Some((t, _))) => tracing::warn!(
            last_time = t,
            "resuming: no saved map, trajectory continues from its last pose"
        ),
        (None, None) => {}
    }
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
    // Realtime: frames that come before the first map are held for their own depth.
    let mut held = (!lockstep)
        .then(|| held::HeldFrames::new(cfg.slam.keyframe_depth_wait_frames.max(1) as usize));
    // Learner-paced runs hold a frame's depth back while a keyframe's learning steps run:
    // wait longer than the depth service waits for them, so the run does not depend on load.
    let depth_timeout_ms = if cfg.adapt.learner_paced(lockstep, cfg.run.adapt) {
        cfg.slam
            .lockstep_depth_timeout_ms
            .max(sol_config::adapt::LEARNER_PACED_WAIT_MS + 30_000)
    } else {
        cfg.slam.lockstep_depth_timeout_ms
    };
    let depth_timeout = Duration::from_millis(depth_timeout_ms);
    // Newest frame tracked by this instance. In lockstep the camera re-publishes a frame whose
    // acks are late (`ipc.lockstep_resend_ms`, e.g. while the depth service waits for learning);
    // a frame tracked already is acknowledged again, not tracked (and written) a second time —
    // a duplicate would shift every later pose of an index-associated KITTI trajectory.
    let mut last_tracked: Option<u64> = None;
    while ctx.running() {
        let Some(frame) = p.ports.frames.recv_timeout(ctx.poll_interval())? else {
            continue;
        };
        let hdr = *frame.header();
        if let Some(changed) = camera_info.poll_change()? {
            tracing::warn!(
                ?changed,
                tracking = ?camera_info.info(),
                "the camera's calibration changed mid-run; tracking keeps the one it started \
                 with (restart the run to use the new one)"
            );
            ctx.stats.add("camera_info_changes", 1);
        }
        if last_tracked.is_some_and(|last| hdr.seq <= last) {
            drop(frame);
            ctx.stats.add("frames_resent_skipped", 1);
            if let Some(a) = acker.as_mut() {
                a.ack(hdr.seq)?;
            }
            continue;
        }
        last_tracked = Some(hdr.seq);
        // Depth: in lockstep wait for this frame's map; otherwise take what is there.
        p.ring.drain(&mut p.ports.depth)?;
        if lockstep && p.ring.maps.iter().all(|m| m.seq != hdr.seq) {
            let deadline = Instant::now() + depth_timeout;
            while Instant::now() < deadline && ctx.running() {
                if let Some(d) = p.ports.depth.recv_timeout(ctx.poll_interval())? {
                    let seq = d.header().frame_seq;
                    p.ring.push(d.header(), d.payload());
                    // Depth comes in frame order: a later frame's map means this frame's was
                    // lost (e.g. its depth service was killed before publishing it), so waiting
                    // longer cannot help.
                    if seq >= hdr.seq {
                        break;
                    }
                }
            }
        }
        let Some(h) = held.as_mut() else {
            p.process(&mut ctx, &hdr, frame.payload(), DepthUse::Normal)?;
            drop(frame);
            if let Some(a) = acker.as_mut() {
                a.ack(hdr.seq)?;
            }
            continue;
        };
        let needs_map = matches!(
            p.tracker.state(),
            TrackingState::NotInitialised | TrackingState::Lost
        );
        if h.is_empty() && !needs_map {
            p.process(&mut ctx, &hdr, frame.payload(), DepthUse::Normal)?;
            continue;
        }
        // No map (never had one, or the lost one was dropped): hold the frame and ask for its
        // depth; once a held frame has its own depth, the map starts there and every held
        // frame is tracked in order.
        if let Some(given_up) = h.hold(hdr, frame.payload()) {
            ctx.stats.add("frames_held_given_up", 1);
            p.process(
                &mut ctx,
                &given_up.header,
                &given_up.pixels,
                DepthUse::Withheld,
            )?;
            h.recycle(given_up);
        }
        ctx.stats.add("frames_held", 1);
        if let Some(d) = p.demand.as_mut() {
            d.request_init(&mut ctx, &p.ring, h, &hdr, frame.payload())?;
        }
        drop(frame);
        release_held(&mut ctx, &mut p, h)?;
    }
    if let Some(h) = held.as_mut() {
        // End of the run: frames still held are tracked with what depth there is.
        p.ring.drain(&mut p.ports.depth)?;
        release_held(&mut ctx, &mut p, h)?;
        while let Some(f) = h.pop() {
            p.process(&mut ctx, &f.header, &f.pixels, DepthUse::Normal)?;
            h.recycle(f);
        }
    }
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

/// Tracks the held frames once one has its own depth: the older ones without depth (no
/// pose), that one (it starts the map) and the newer ones in order.
fn release_held(
    ctx: &mut ServiceContext,
    p: &mut Pipeline,
    held: &mut held::HeldFrames,
) -> anyhow::Result<()> {
    let Some(first) = held.first_with_depth(&p.ring) else {
        return Ok(());
    };
    for i in 0.. {
        let Some(f) = held.pop() else {
            break;
        };
        let depth_use = if i < first {
            DepthUse::Withheld
        } else {
            DepthUse::Normal
        };
        p.process(ctx, &f.header, &f.pixels, depth_use)?;
        held.recycle(f);
    }
    Ok(())
}
