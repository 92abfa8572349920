//! Depth where it is needed: the depth maps the SLAM service keeps, and its requests to the
//! depth service (`slam/depth_requests`).
//!
//! In realtime mode with predicted depth (`slam.depth_on_demand`), the service asks for a
//! frame's depth by publishing the frame itself (header + pixels) when
//! - the tracker chose it as a keyframe: the keyframe waits in the tracker
//!   ([`Tracker::complete_keyframe`]) until that frame's own map arrives, at most
//!   `slam.keyframe_depth_wait_frames` frames, and is given up otherwise (the tracker decides
//!   again later and the new candidate asks again) — unless no depth map at all came in that
//!   time (a depth outage) and tracking is weak ([`Tracker::tracking_weak`]): then it is made
//!   without depth
//!   ([`Tracker::complete_keyframe_without_depth`]), so the map keeps following the camera;
//! - the tracker has no map yet: the frames are held until one has its own depth
//!   ([`crate::held`]), and the service asks for a held frame's depth (one request at a time).
//!
//! Counters (`report.json`'s `depth_demand`): `depth_requests_keyframe`,
//! `depth_requests_init`, `keyframes_deferred`, `keyframe_depth_waited_frames` (sum over the
//! completed ones), `keyframe_requests_expired`, `depth_requests_late` (the map came after the
//! candidate was given up), `keyframes_with_depth` / `keyframes_without_depth` (a keyframe made
//! from its own frame's map, or not), `keyframes_depth_outage` (candidates that met an outage).

use crate::held::HeldFrames;
use anyhow::Context;
use sol_ipc::{topics, Publisher, Subscriber};
use sol_messages::{DepthHeader, FrameHeader};
use sol_runtime::service::ServiceContext;
use sol_slam::{DepthView, KeyframeEvent, Tracker};
use std::collections::VecDeque;

/// Depth maps kept for late frames.
const DEPTH_RING: usize = 8;
/// Given-up requests remembered to count late answers.
const EXPIRED_KEPT: usize = 8;

/// A depth map copied out of shared memory.
pub struct DepthMap {
    /// Frame it belongs to.
    pub seq: u64,
    /// Map width.
    pub width: usize,
    /// Map height.
    pub height: usize,
    /// Metres, row-major.
    pub data: Vec<f32>,
}

impl DepthMap {
    /// A view for the tracker; None when the map is malformed.
    pub fn view(&self) -> Option<DepthView<'_>> {
        if self.width == 0 || self.height == 0 || self.data.len() != self.width * self.height {
            return None;
        }
        DepthView::new(&self.data, self.width, self.height).ok()
    }
}

/// Depth maps received so far (newest last); buffers are reused.
#[derive(Default)]
pub struct DepthRing {
    /// The maps, oldest first.
    pub maps: VecDeque<DepthMap>,
}

impl DepthRing {
    /// Copies every waiting map out of the subscriber.
    pub fn drain(&mut self, sub: &mut Subscriber<DepthHeader, f32>) -> anyhow::Result<()> {
        while let Some(d) = sub.try_recv()? {
            self.push(d.header(), d.payload());
        }
        Ok(())
    }

    /// Keeps one map, evicting the oldest when full.
    pub fn push(&mut self, h: &DepthHeader, payload: &[f32]) {
        let mut m = if self.maps.len() >= DEPTH_RING {
            self.maps.pop_front().unwrap_or_else(empty_map)
        } else {
            empty_map()
        };
        m.seq = h.frame_seq;
        m.width = h.width as usize;
        m.height = h.height as usize;
        m.data.clear();
        m.data.extend_from_slice(payload);
        self.maps.push_back(m);
    }

    /// The exact frame's map.
    pub fn exact(&self, seq: u64) -> Option<&DepthMap> {
        self.maps.iter().find(|m| m.seq == seq)
    }

    /// The exact frame's map, or the newest one at most `max_age` frames older.
    pub fn for_frame(&self, seq: u64, max_age: u64) -> Option<&DepthMap> {
        if let Some(m) = self.exact(seq) {
            return Some(m);
        }
        self.maps
            .iter()
            .filter(|m| m.seq <= seq && seq - m.seq <= max_age)
            .max_by_key(|m| m.seq)
    }
}

/// Makes the waiting keyframe from its frame's map in `ring` (the caller checked it is
/// there); `seq` is the newest frame seen, for the frames-waited counter.
fn complete_with_depth(
    ctx: &mut ServiceContext,
    tracker: &mut Tracker,
    ring: &DepthRing,
    seq: u64,
) -> anyhow::Result<Option<KeyframeEvent>> {
    let Some(p) = tracker.pending_keyframe() else {
        return Ok(None);
    };
    let Some(view) = ring.exact(p).and_then(DepthMap::view) else {
        return Ok(None);
    };
    ctx.stats
        .add("keyframe_depth_waited_frames", seq.saturating_sub(p));
    let ev = tracker.complete_keyframe(&view)?;
    if ev.is_some() {
        ctx.stats.add("keyframes_with_depth", 1);
    }
    Ok(ev)
}

fn empty_map() -> DepthMap {
    DepthMap {
        seq: 0,
        width: 0,
        height: 0,
        data: Vec::new(),
    }
}

/// The SLAM side of depth on demand.
pub struct DepthDemand {
    requests: Publisher<FrameHeader, u8>,
    wait_frames: u64,
    /// The outstanding initialisation request.
    init_request: Option<u64>,
    expired: VecDeque<u64>,
}

impl DepthDemand {
    /// Opens the request topic.
    pub fn new(ctx: &ServiceContext) -> anyhow::Result<Self> {
        let opts = sol_runtime::options::requests(&ctx.config);
        Ok(Self {
            requests: ctx
                .node
                .publisher(topics::DEPTH_REQUESTS, &opts)
                .context("opening the depth-request topic")?,
            wait_frames: ctx.config.slam.keyframe_depth_wait_frames,
            init_request: None,
            expired: VecDeque::with_capacity(EXPIRED_KEPT),
        })
    }

    /// Before frame `seq` is tracked: makes the waiting keyframe if its map has come (the
    /// event to publish), gives it up when it waited too long, and counts late answers.
    pub fn before_track(
        &mut self,
        ctx: &mut ServiceContext,
        tracker: &mut Tracker,
        ring: &DepthRing,
        seq: u64,
    ) -> anyhow::Result<Option<KeyframeEvent>> {
        self.expired.retain(|&s| {
            let late = ring.exact(s).is_some();
            if late {
                ctx.stats.add("depth_requests_late", 1);
            }
            !late && seq.saturating_sub(s) <= 4 * DEPTH_RING as u64
        });
        let Some(p) = tracker.pending_keyframe() else {
            return Ok(None);
        };
        if ring.exact(p).is_some() {
            return complete_with_depth(ctx, tracker, ring, seq);
        }
        if seq.saturating_sub(p) > self.wait_frames {
            if tracker.tracking_weak() && !ring.maps.iter().any(|m| m.seq >= p) {
                // No depth map at all since the candidate (the depth service is down, stalled
                // or far behind) and tracking runs out of map points: the keyframe is made
                // without depth (tracked points, new ones by triangulation) so the map follows
                // the camera. While tracking holds, the candidate is given up as before, so a
                // slow depth service under load does not cost the learner its keyframes.
                ctx.stats.add("keyframes_depth_outage", 1);
                let ev = tracker.complete_keyframe_without_depth()?;
                if ev.is_some() {
                    ctx.stats.add("keyframes_without_depth", 1);
                }
                tracing::info!(
                    seq = p,
                    "no depth since the keyframe candidate: made without depth"
                );
                return Ok(ev);
            }
            tracker.cancel_keyframe();
            ctx.stats.add("keyframe_requests_expired", 1);
            if self.expired.len() == EXPIRED_KEPT {
                self.expired.pop_front();
            }
            self.expired.push_back(p);
            tracing::debug!(seq = p, "keyframe candidate gave up waiting for its depth");
        }
        Ok(None)
    }

    /// Between frames: makes the waiting keyframe as soon as its frame's own map is in `ring`
    /// (the event to publish; `None` when nothing waits or its map has not come), `last_seq`
    /// being the newest frame tracked. Without it the keyframe would be made only when the
    /// next frame arrives, just before that frame is tracked: local mapping would then still
    /// be busy with it at that frame's keyframe decision (ORB-SLAM's "mapping idle"
    /// condition fails), so at 10 Hz and below every other keyframe was lost, and each came a
    /// whole frame period late (KITTI-07 at `--stride 3`: tracking lost at the first turn).
    pub fn complete_ready(
        &mut self,
        ctx: &mut ServiceContext,
        tracker: &mut Tracker,
        ring: &DepthRing,
        last_seq: u64,
    ) -> anyhow::Result<Option<KeyframeEvent>> {
        match tracker.pending_keyframe() {
            Some(p) if ring.exact(p).is_some() => complete_with_depth(ctx, tracker, ring, last_seq),
            _ => Ok(None),
        }
    }

    /// After frame `hdr` was tracked (its pixels still at hand): asks for its depth when the
    /// tracker keeps it as a keyframe candidate.
    pub fn after_track(
        &mut self,
        ctx: &mut ServiceContext,
        hdr: &FrameHeader,
        pixels: &[u8],
        keyframe_deferred: bool,
    ) -> anyhow::Result<()> {
        if keyframe_deferred {
            ctx.stats.add("keyframes_deferred", 1);
            ctx.stats.add("depth_requests_keyframe", 1);
            return self.send(hdr, pixels);
        }
        Ok(())
    }

    /// Frame `hdr` was held to start the map from ([`crate::held`]): asks for its depth unless
    /// a request for a frame still held is outstanding (one request at a time; a request whose
    /// frame was given up, or answered with a map that cannot start one, is not outstanding).
    pub fn request_init(
        &mut self,
        ctx: &mut ServiceContext,
        ring: &DepthRing,
        held: &HeldFrames,
        hdr: &FrameHeader,
        pixels: &[u8],
    ) -> anyhow::Result<()> {
        let outstanding = self
            .init_request
            .is_some_and(|r| held.contains(r) && ring.exact(r).is_none());
        if !outstanding {
            self.init_request = Some(hdr.seq);
            ctx.stats.add("depth_requests_init", 1);
            self.send(hdr, pixels)?;
        }
        Ok(())
    }

    fn send(&mut self, hdr: &FrameHeader, pixels: &[u8]) -> anyhow::Result<()> {
        self.requests
            .publish_copy(*hdr, pixels)
            .context("sending a depth request")?;
        Ok(())
    }
}
