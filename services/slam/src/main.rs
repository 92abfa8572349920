//! sol-slam-service: the pseudo RGB-D SLAM as a process — a thin loop around
//! [`sol_slam::Tracker`].
//!
//! - Subscribes to frames, depth maps (the camera's dataset depth when `camera.publish_depth`,
//!   otherwise the depth service's predictions) and masks (labels of kind `DynamicMask`).
//! - Publishes a `PoseMsg` per frame (a frame without a pose says so: state ≠ Ok and an
//!   all-zero pose) and a keyframe bundle (`KeyframeHeader` + `[FeatureMatch]`) per keyframe.
//! - Writes `<out>/trajectory.tum` (and `trajectory.kitti` for KITTI sources) line by line,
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
mod map_file;
mod params;
mod timing;
mod trajectory;

use anyhow::Context;
use clap::Parser;
use sol_config::run::RunMode;
use sol_datasets::{open_dataset, DatasetKind, FrameSource, OpenOptions};
use sol_ipc::lockstep::Acker;
use sol_ipc::service::{init_tracing, ServiceArgs, ServiceContext};
use sol_ipc::{topics, MsgPublisher, Publisher, Subscriber, TopicOptions};
use sol_messages::{
    DepthHeader, FeatureMatch, FrameHeader, KeyframeHeader, LabelKind, LabelsHeader, PixelFormat,
    PoseMsg, ServiceKind, TrackingState as MsgState,
};
use sol_slam::features::{rgb_to_gray, GrayImageView};
use sol_slam::{KeyframeEvent, TrackCounters, TrackResult, Tracker, TrackingState};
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

/// The published state: a pose from a recovery (relocalisation, bridged map) is `Recovering`.
fn msg_state(r: &TrackResult) -> MsgState {
    if r.pose.is_some() && r.quality.source.is_recovery() {
        return MsgState::Recovering;
    }
    match r.state {
        TrackingState::NotInitialised => MsgState::NotInitialised,
        TrackingState::Ok => MsgState::Ok,
        TrackingState::RecentlyLost => MsgState::RecentlyLost,
        TrackingState::Lost => MsgState::Lost,
    }
}

/// Adds the tracker's new losses / relocalisations / maps since the last call to the stats
/// (summed into report.json's `tracking` section by the supervisor).
fn count_recoveries(ctx: &mut ServiceContext, seen: &mut TrackCounters, now: TrackCounters) {
    ctx.stats.add("tracking_losses", now.losses - seen.losses);
    ctx.stats.add(
        "relocalisations",
        now.relocalisations - seen.relocalisations,
    );
    ctx.stats.add("new_maps", now.new_maps - seen.new_maps);
    ctx.stats
        .add("bridged_maps", now.bridged_maps - seen.bridged_maps);
    ctx.stats
        .add("motion_checks", now.motion_checks - seen.motion_checks);
    *seen = now;
}

fn pose_3x4(p: &nalgebra::Isometry3<f64>) -> [f64; 12] {
    let m = p.to_homogeneous();
    let mut out = [0.0; 12];
    for r in 0..3 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

/// Publishes one keyframe bundle.
fn publish_keyframe(
    publisher: &Publisher<KeyframeHeader, FeatureMatch>,
    ev: &KeyframeEvent,
) -> anyhow::Result<()> {
    let mut loan = publisher.loan(ev.matches.len())?;
    *loan.header_mut() = KeyframeHeader {
        keyframe_seq: ev.keyframe_seq,
        neighbour_seq: ev.neighbour_seq,
        keyframe_time_s: ev.keyframe_time_s,
        neighbour_time_s: ev.neighbour_time_s,
        t_kf_from_neighbour: pose_3x4(&ev.t_kf_from_neighbour),
        publish_ns: 0,
        origin: 0,
        n_matches: ev.matches.len() as u32,
        state: if ev.quality.source.is_recovery() {
            MsgState::Recovering
        } else {
            MsgState::Ok
        },
        inliers: ev.quality.inliers as u32,
        reproj_rmse_px: ev.quality.rmse_px as f32,
    };
    let matches: Vec<FeatureMatch> = ev
        .matches
        .iter()
        .map(|m| FeatureMatch {
            u_kf: m.u_kf,
            v_kf: m.v_kf,
            depth_kf: m.depth_kf,
            u_nb: m.u_nb,
            v_nb: m.v_nb,
            depth_nb: m.depth_nb,
        })
        .collect();
    loan.write_from_slice(&matches);
    loan.send()?;
    Ok(())
}

/// Ports of the service.
struct Ports {
    frames: Subscriber<FrameHeader, u8>,
    depth: Subscriber<DepthHeader, f32>,
    labels: Subscriber<LabelsHeader, u8>,
    pose: MsgPublisher<PoseMsg>,
    keyframes: Publisher<KeyframeHeader, FeatureMatch>,
}

fn run(args: Args) -> anyhow::Result<()> {
    let mut ctx = ServiceContext::start(ServiceKind::Slam, args.service.clone())?;
    let cfg = ctx.config.clone();
    let dataset = cfg.run.dataset_path();
    let src = open_dataset(&dataset, &OpenOptions::default())
        .with_context(|| format!("opening {} for its calibration", dataset.display()))?;
    let cam = src
        .info()
        .camera
        .context("the dataset has no calibration")?;
    let kitti = src.info().kind == DatasetKind::KittiOdometry;
    let timing = timing::FrameTiming::new(&mut ctx, src.info().rate_hz, cfg.run.frame_stride);
    let lockstep = cfg.run.mode == RunMode::Lockstep;
    let mut tracker = Tracker::new(cam, params::tracker_params(&cfg, lockstep))?;

    let topt = TopicOptions::from_config(&cfg);
    let (w, h) = (cam.width as usize, cam.height as usize);
    let depth_topic = if cfg.camera.publish_depth {
        topics::SENSOR_DEPTH
    } else {
        topics::DEPTH
    };
    let mut ports = Ports {
        frames: ctx.node.subscriber(topics::FRAMES, &topt)?,
        depth: ctx.node.subscriber(depth_topic, &topt)?,
        labels: ctx.node.subscriber(topics::LABELS, &topt)?,
        pose: ctx.node.msg_publisher(topics::POSE, &topt)?,
        keyframes: ctx.node.publisher(
            topics::KEYFRAMES,
            &TopicOptions::events(&cfg).with_max_slice_len(4096),
        )?,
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
    let mut map_saver = map_file::MapSaver::start(&out, cfg.slam.map_save_every_keyframes)?;
    let mut writer = trajectory::TrajectoryWriter::open(&out, kitti)?;
    let mut ring = demand::DepthRing::default();
    let on_demand = !lockstep && !cfg.camera.publish_depth && cfg.slam.depth_on_demand;
    let mut demand = if on_demand {
        tracker.set_defer_keyframes(true);
        Some(demand::DepthDemand::new(&ctx)?)
    } else {
        None
    };
    let mut gray = vec![0u8; w * h];
    let mut mask: Vec<u8> = Vec::new();
    let max_age = cfg.slam.max_depth_age_frames;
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
    let mut breaks_seen = 0;
    let mut warned_empty_depth = false;
    let mut counters_seen = TrackCounters::default();
    // Newest frame tracked by this instance. In lockstep the camera re-publishes a frame whose
    // acks are late (`ipc.lockstep_resend_ms`, e.g. while the depth service waits for learning);
    // a frame tracked already is acknowledged again, not tracked (and written) a second time —
    // a duplicate would shift every later pose of an index-associated KITTI trajectory.
    let mut last_tracked: Option<u64> = None;
    while ctx.running() {
        let Some(frame) = ports.frames.recv_timeout(ctx.poll_interval())? else {
            continue;
        };
        let hdr = *frame.header();
        if last_tracked.is_some_and(|last| hdr.seq <= last) {
            drop(frame);
            ctx.stats.add("frames_resent_skipped", 1);
            if let Some(a) = acker.as_mut() {
                a.ack(hdr.seq)?;
            }
            continue;
        }
        let (fw, fh) = (hdr.width as usize, hdr.height as usize);
        let pixels = frame.payload();
        let image = match hdr.format {
            PixelFormat::Gray8 => GrayImageView::with_stride(pixels, fw, fh, hdr.stride as usize)?,
            PixelFormat::Rgb8 => {
                gray.resize(fw * fh, 0);
                rgb_to_gray(pixels, fw, fh, &mut gray)?;
                GrayImageView::new(&gray, fw, fh)?
            }
        };
        // Depth: in lockstep wait for this frame's map; otherwise take what is there.
        ring.drain(&mut ports.depth)?;
        if lockstep && ring.maps.iter().all(|m| m.seq != hdr.seq) {
            let deadline = Instant::now() + depth_timeout;
            while Instant::now() < deadline && ctx.running() {
                if let Some(d) = ports.depth.recv_timeout(ctx.poll_interval())? {
                    let seq = d.header().frame_seq;
                    ring.push(d.header(), d.payload());
                    // Depth comes in frame order: a later frame's map means this frame's was
                    // lost (e.g. its depth service was killed before publishing it), so waiting
                    // longer cannot help.
                    if seq >= hdr.seq {
                        break;
                    }
                }
            }
        }
        // A keyframe waiting for its depth is made before this frame is tracked against it.
        let deferred_event = match demand.as_mut() {
            Some(d) => d.before_track(&mut ctx, &mut tracker, &ring, hdr.seq)?,
            None => None,
        };
        if let Some(ev) = &deferred_event {
            publish_keyframe(&ports.keyframes, ev)?;
            ctx.stats.add("keyframes", 1);
            if let Some(saver) = map_saver.as_mut() {
                saver.on_keyframe(&tracker, &mut ctx.stats)?;
            }
        }
        let age = if lockstep { 0 } else { max_age };
        let depth = match demand.as_ref() {
            Some(d) => d.depth_for(&ring, &tracker, hdr.seq, age),
            None => ring.for_frame(hdr.seq, age),
        }
        .filter(|m| m.view().is_some());
        let depth_exact = depth.is_some_and(|m| m.seq == hdr.seq);
        tracker.set_depth_exact(depth_exact);
        if lockstep && depth.is_none() {
            // Keyframes made from this frame get no depth points; visible in report.json.
            ctx.stats.add("frames_without_depth", 1);
            tracing::warn!(
                seq = hdr.seq,
                "no depth within slam.lockstep_depth_timeout_ms"
            );
        }
        let depth_view = depth.and_then(demand::DepthMap::view);
        // Masks: only the exact frame's dynamic mask at the image size.
        let mut use_mask = false;
        if cfg.slam.use_masks {
            while let Some(l) = ports.labels.try_recv()? {
                let lh = l.header();
                if lh.kind == LabelKind::DynamicMask
                    && lh.frame_seq == hdr.seq
                    && lh.width as usize == fw
                    && lh.height as usize == fh
                {
                    mask.clear();
                    mask.extend_from_slice(l.payload());
                    use_mask = true;
                }
            }
        }
        if tracker.needs_depth() && depth_view.as_ref().is_some_and(|d| !d.has_valid()) {
            // A map without one valid value cannot initialise; report.json's outcome says so.
            ctx.stats.add("frames_depth_empty", 1);
            if !warned_empty_depth {
                warned_empty_depth = true;
                tracing::warn!(
                    seq = hdr.seq,
                    "depth map has no valid value; cannot initialise"
                );
            }
        }
        let track_start = Instant::now();
        let r = tracker.track(
            hdr.seq,
            hdr.dataset_time_s,
            &image,
            depth_view.as_ref(),
            use_mask.then_some(mask.as_slice()),
        )?;
        let tracking_ns = track_start.elapsed().as_nanos() as u64;
        if let Some(d) = demand.as_mut() {
            d.after_track(
                &mut ctx,
                &tracker,
                &ring,
                &hdr,
                frame.payload(),
                r.keyframe_deferred,
            )?;
        }
        drop(frame);
        ctx.stats.add("frames_tracked", 1);
        if r.pose.is_none() {
            ctx.stats.add("frames_without_pose", 1);
        }
        let pose = r.pose.map(|p| pose_3x4(&p)).unwrap_or([0.0; 12]);
        ports.pose.send(PoseMsg {
            frame_seq: hdr.seq,
            dataset_time_s: hdr.dataset_time_s,
            camera_to_world: pose,
            publish_ns: 0,
            origin: 0,
            state: msg_state(&r),
            inliers: r.quality.inliers as u32,
            reproj_rmse_px: r.quality.rmse_px as f32,
            reserved: 0,
        })?;
        timing.record(&mut ctx, hdr.publish_ns, tracking_ns, &r.timings);
        count_recoveries(&mut ctx, &mut counters_seen, tracker.counters());
        writer.write(hdr.seq, hdr.dataset_time_s, r.pose.as_ref())?;
        if let Some(ev) = &r.keyframe_event {
            publish_keyframe(&ports.keyframes, ev)?;
            ctx.stats.add("keyframes", 1);
            let with = if depth_exact {
                "keyframes_with_depth"
            } else {
                "keyframes_without_depth"
            };
            ctx.stats.add(with, 1);
            if let Some(saver) = map_saver.as_mut() {
                saver.on_keyframe(&tracker, &mut ctx.stats)?;
            }
        }
        if tracker.breaks().len() > breaks_seen {
            breaks_seen = tracker.breaks().len();
            ctx.stats.add("trajectory_breaks", 1);
            tracing::warn!(
                seq = hdr.seq,
                "tracking lost; new map started, trajectory continues"
            );
        }
        ctx.set_last_seq(hdr.seq);
        last_tracked = Some(hdr.seq);
        if let Some(a) = acker.as_mut() {
            a.ack(hdr.seq)?;
        }
    }
    tracker.wait_for_mapping()?;
    if let Some(saver) = map_saver {
        saver.finish(&mut ctx.stats);
    }
    tracing::info!(path = %writer.tum_path.display(), "trajectory written");
    ctx.finish()?;
    Ok(())
}
