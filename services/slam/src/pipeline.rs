//! One frame through the SLAM service: depth lookup, masks, the tracker, and everything a
//! tracked frame produces (pose message, keyframe bundle, trajectory line, timing, stats).
//! The receive loop in `main.rs` decides *when* a frame is processed (at once, or after it was
//! held for its depth, see [`crate::held`]); this module decides nothing about order.

use crate::demand::{DepthDemand, DepthMap, DepthRing};
use crate::frame_log::FrameLog;
use crate::map_file::MapSaver;
use crate::map_size::MapSize;
use crate::timing::FrameTiming;
use crate::trajectory::TrajectoryWriter;
use sol_ipc::{MsgPublisher, Publisher, Subscriber};
use sol_messages::{
    DepthHeader, FeatureMatch, FrameHeader, KeyframeHeader, LabelKind, LabelsHeader, PixelFormat,
    PoseMsg, TrackingState as MsgState,
};
use sol_runtime::service::ServiceContext;
use sol_slam::features::{rgb_to_gray, GrayImageView};
use sol_slam::{KeyframeEvent, TrackCounters, TrackResult, Tracker, TrackingState};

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
/// Publishes a keyframe made after its frame was tracked (its depth came later).
fn publish_deferred(
    ctx: &mut ServiceContext,
    ports: &Ports,
    map_saver: Option<&mut MapSaver>,
    tracker: &Tracker,
    ev: &KeyframeEvent,
) -> anyhow::Result<()> {
    publish_keyframe(&ports.keyframes, ev)?;
    ctx.stats.add("keyframes", 1);
    if let Some(saver) = map_saver {
        saver.on_keyframe(tracker, &mut ctx.stats)?;
    }
    Ok(())
}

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

/// Publishes one keyframe bundle.
fn publish_keyframe(
    publisher: &Publisher<KeyframeHeader, FeatureMatch>,
    ev: &KeyframeEvent,
) -> anyhow::Result<()> {
    let span = sol_trace::span("publish keyframe", ev.keyframe_seq);
    span.flow(ev.keyframe_seq);
    let mut loan = publisher.loan(ev.matches.len())?;
    *loan.header_mut() = KeyframeHeader {
        keyframe_seq: ev.keyframe_seq,
        neighbour_seq: ev.neighbour_seq,
        keyframe_time_s: ev.keyframe_time_s,
        neighbour_time_s: ev.neighbour_time_s,
        t_kf_from_neighbour: sol_geometry::isometry_to_3x4(&ev.t_kf_from_neighbour),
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
    // Written straight into the loaned slice (its length is the number of matches): no
    // per-keyframe copy.
    loan.write_from_fn(|i| {
        let m = &ev.matches[i];
        FeatureMatch {
            u_kf: m.u_kf,
            v_kf: m.v_kf,
            depth_kf: m.depth_kf,
            u_nb: m.u_nb,
            v_nb: m.v_nb,
            depth_nb: m.depth_nb,
        }
    });
    loan.send()?;
    Ok(())
}

/// Ports of the service.
pub struct Ports {
    pub frames: Subscriber<FrameHeader, u8>,
    pub depth: Subscriber<DepthHeader, f32>,
    pub labels: Subscriber<LabelsHeader, u8>,
    pub pose: MsgPublisher<PoseMsg>,
    pub keyframes: Publisher<KeyframeHeader, FeatureMatch>,
}

/// Which depth a frame may be tracked with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthUse {
    /// Its own map, else (realtime) the newest one at most `slam.max_depth_age_frames` old.
    Normal,
    /// None: a held frame older than the one the map starts from.
    Withheld,
}

/// The SLAM service's per-frame state: tracker, ports, depth maps, outputs, counters.
pub struct Pipeline {
    /// The tracker.
    pub tracker: Tracker,
    /// Topics.
    pub ports: Ports,
    /// Depth on demand (realtime, predicted depth), if on.
    pub demand: Option<DepthDemand>,
    /// Depth maps received so far.
    pub ring: DepthRing,
    /// `trajectory.tum` (and `.kitti`).
    pub writer: TrajectoryWriter,
    /// `frames.csv`: what became of every tracked frame.
    pub frame_log: FrameLog,
    /// Timing histograms.
    pub timing: FrameTiming,
    /// Periodic map saving, if on.
    pub map_saver: Option<MapSaver>,
    /// Local-map sizes per frame (run report).
    pub map_size: MapSize,
    /// Lockstep run (exact depth only).
    pub lockstep: bool,
    /// `slam.use_masks`.
    pub use_masks: bool,
    /// `slam.max_depth_age_frames`.
    pub max_age: u64,
    gray: Vec<u8>,
    mask: Vec<u8>,
    breaks_seen: usize,
    warned_empty_depth: bool,
    counters_seen: TrackCounters,
    /// The newest frame tracked.
    last_tracked: u64,
}

impl Pipeline {
    /// A pipeline around its parts; the scratch buffers start empty.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        tracker: Tracker,
        ports: Ports,
        demand: Option<DepthDemand>,
        writer: TrajectoryWriter,
        frame_log: FrameLog,
        timing: FrameTiming,
        map_saver: Option<MapSaver>,
        lockstep: bool,
        use_masks: bool,
        max_age: u64,
    ) -> Self {
        Self {
            tracker,
            ports,
            demand,
            ring: DepthRing::default(),
            writer,
            frame_log,
            timing,
            map_saver,
            map_size: MapSize::default(),
            lockstep,
            use_masks,
            max_age,
            gray: Vec::new(),
            mask: Vec::new(),
            breaks_seen: 0,
            warned_empty_depth: false,
            counters_seen: TrackCounters::default(),
            last_tracked: 0,
        }
    }

    /// True while a keyframe candidate waits for its depth map (realtime, depth on demand).
    pub fn keyframe_pending(&self) -> bool {
        self.demand.is_some() && self.tracker.pending_keyframe().is_some()
    }

    /// Between frames: takes the depth maps that came and makes the waiting keyframe if its
    /// own map is among them ([`DepthDemand::complete_ready`]), publishing its event, so local
    /// mapping has it before the next frame is tracked.
    pub fn complete_pending_keyframe(&mut self, ctx: &mut ServiceContext) -> anyhow::Result<()> {
        if !self.keyframe_pending() {
            return Ok(());
        }
        self.ring.drain(&mut self.ports.depth)?;
        let Some(d) = self.demand.as_mut() else {
            return Ok(());
        };
        if let Some(ev) = d.complete_ready(ctx, &mut self.tracker, &self.ring, self.last_tracked)? {
            ctx.stats.add("keyframes_completed_between_frames", 1);
            publish_deferred(
                ctx,
                &self.ports,
                self.map_saver.as_mut(),
                &self.tracker,
                &ev,
            )?;
        }
        Ok(())
    }

    /// Tracks one frame (`hdr` and its payload) and publishes what it produced.
    pub fn process(
        &mut self,
        ctx: &mut ServiceContext,
        hdr: &FrameHeader,
        pixels: &[u8],
        depth_use: DepthUse,
    ) -> anyhow::Result<()> {
        let (fw, fh) = (hdr.width as usize, hdr.height as usize);
        let image = match hdr.format {
            PixelFormat::Gray8 => GrayImageView::with_stride(pixels, fw, fh, hdr.stride as usize)?,
            PixelFormat::Rgb8 => {
                self.gray.resize(fw * fh, 0);
                rgb_to_gray(pixels, fw, fh, &mut self.gray)?;
                GrayImageView::new(&self.gray, fw, fh)?
            }
        };
        // A keyframe waiting for its depth is made before this frame is tracked against it.
        let deferred_event = match self.demand.as_mut() {
            Some(d) => d.before_track(ctx, &mut self.tracker, &self.ring, hdr.seq)?,
            None => None,
        };
        if let Some(ev) = &deferred_event {
            publish_deferred(ctx, &self.ports, self.map_saver.as_mut(), &self.tracker, ev)?;
        }
        let age = if self.lockstep { 0 } else { self.max_age };
        let depth = match depth_use {
            DepthUse::Normal => self.ring.for_frame(hdr.seq, age),
            DepthUse::Withheld => None,
        }
        .filter(|m| m.view().is_some());
        let depth_exact = depth.is_some_and(|m| m.seq == hdr.seq);
        self.tracker.set_depth_exact(depth_exact);
        if self.lockstep && depth.is_none() {
            // Keyframes made from this frame get no depth points; visible in report.json.
            ctx.stats.add("frames_without_depth", 1);
            tracing::warn!(
                seq = hdr.seq,
                "no depth within slam.lockstep_depth_timeout_ms"
            );
        }
        let depth_view = depth.and_then(DepthMap::view);
        // Masks: only the exact frame's dynamic mask at the image size.
        let mut use_mask = false;
        if self.use_masks {
            while let Some(l) = self.ports.labels.try_recv()? {
                let lh = l.header();
                if lh.kind == LabelKind::DynamicMask
                    && lh.frame_seq == hdr.seq
                    && lh.width as usize == fw
                    && lh.height as usize == fh
                {
                    self.mask.clear();
                    self.mask.extend_from_slice(l.payload());
                    use_mask = true;
                }
            }
        }
        if self.tracker.needs_depth() && depth_view.as_ref().is_some_and(|d| !d.has_valid()) {
            // A map without one valid value cannot initialise; report.json's outcome says so.
            ctx.stats.add("frames_depth_empty", 1);
            if !self.warned_empty_depth {
                self.warned_empty_depth = true;
                tracing::warn!(
                    seq = hdr.seq,
                    "depth map has no valid value; cannot initialise"
                );
            }
        }
        let trace_start = sol_trace::now_ns();
        let r = self.tracker.track(
            hdr.seq,
            hdr.dataset_time_s,
            &image,
            depth_view.as_ref(),
            use_mask.then_some(self.mask.as_slice()),
        )?;
        if let Some(d) = self.demand.as_mut() {
            d.after_track(ctx, hdr, pixels, r.keyframe_deferred)?;
        }
        ctx.stats.add("frames_tracked", 1);
        self.last_tracked = self.last_tracked.max(hdr.seq);
        self.map_size.record(r.local_map_points);
        if r.pose.is_none() {
            ctx.stats.add("frames_without_pose", 1);
        }
        let pose = r
            .pose
            .map(|p| sol_geometry::isometry_to_3x4(&p))
            .unwrap_or([0.0; 12]);
        let state = msg_state(&r);
        let publish_span = sol_trace::span("publish pose", hdr.seq);
        self.ports.pose.send(PoseMsg {
            frame_seq: hdr.seq,
            dataset_time_s: hdr.dataset_time_s,
            camera_to_world: pose,
            publish_ns: 0,
            origin: 0,
            state,
            inliers: r.quality.inliers as u32,
            reproj_rmse_px: r.quality.rmse_px as f32,
            reserved: 0,
        })?;
        drop(publish_span);
        let traced = crate::timing::Traced {
            seq: hdr.seq,
            start_ns: trace_start,
            keyframe: r.keyframe_event.is_some(),
        };
        // The tracker's own time, and apart from it the lockstep wait for local mapping (the
        // glass-to-pose latency recorded here includes both: the pose was published after).
        let times = crate::timing::TrackTimes::of(&r, self.lockstep);
        self.timing
            .record(ctx, hdr.publish_ns, times, &r.timings, traced);
        count_recoveries(ctx, &mut self.counters_seen, self.tracker.counters());
        self.writer
            .write(hdr.seq, hdr.dataset_time_s, r.pose.as_ref())?;
        self.frame_log.write(hdr.seq, hdr.dataset_time_s, state)?;
        if let Some(ev) = &r.keyframe_event {
            publish_keyframe(&self.ports.keyframes, ev)?;
            ctx.stats.add("keyframes", 1);
            let with = if depth_exact {
                "keyframes_with_depth"
            } else {
                "keyframes_without_depth"
            };
            ctx.stats.add(with, 1);
            if let Some(saver) = self.map_saver.as_mut() {
                saver.on_keyframe(&self.tracker, &mut ctx.stats)?;
            }
        }
        if self.tracker.breaks().len() > self.breaks_seen {
            self.breaks_seen = self.tracker.breaks().len();
            ctx.stats.add("trajectory_breaks", 1);
            tracing::warn!(
                seq = hdr.seq,
                "tracking lost; new map started, trajectory continues"
            );
        }
        ctx.set_last_seq(hdr.seq);
        Ok(())
    }
}
