//! Keyframes that wait for their frame's own depth map (depth on demand).
//!
//! In real time the depth network cannot keep up with every frame, so the depth map at hand
//! when a frame is tracked is usually an older frame's. With deferral on
//! ([`Tracker::set_defer_keyframes`]), a keyframe decided on such a frame is not made at once:
//! the frame (keypoints, descriptors, associations, pose) is kept, [`TrackResult::keyframe_deferred`]
//! tells the caller to ask for that frame's depth, and tracking goes on against the current
//! reference keyframe. When the depth arrives, [`Tracker::complete_keyframe`] samples it at the
//! kept keypoints and makes the keyframe exactly as [`Tracker::track`] would have; no new
//! decision is taken while one waits. [`Tracker::cancel_keyframe`] gives it up (the next
//! decision asks again). A map lost or restarted meanwhile drops the waiting keyframe.
//!
//! [`TrackResult::keyframe_deferred`]: super::TrackResult::keyframe_deferred

use super::{Frame, KeyframeEvent, TrackQuality, TrackResult, Tracker, TrackingState};
use crate::depth::DepthView;
use crate::error::SlamError;
use crate::map::Map;

/// The waiting keyframe candidate (buffers reused from one candidate to the next).
#[derive(Debug, Clone)]
pub(crate) struct Deferred {
    /// Deferral on (realtime with on-demand depth).
    pub(crate) enabled: bool,
    /// The depth map given to the next `track` call is that frame's own.
    pub(crate) depth_exact: bool,
    /// A candidate waits.
    pub(crate) active: bool,
    /// The candidate frame (its `depth` is refilled from its own map on completion).
    pub(crate) frame: Frame,
    /// Its pose quality (copied into the event).
    pub(crate) quality: TrackQuality,
    /// `counters.new_maps` when it was kept: a different value means the map it refers to is gone.
    pub(crate) map_epoch: u64,
}

impl Default for Deferred {
    fn default() -> Self {
        Self {
            enabled: false,
            depth_exact: true,
            active: false,
            frame: Frame::new(0, 0, 1.0),
            quality: TrackQuality::default(),
            map_epoch: 0,
        }
    }
}

impl Tracker {
    /// Turns deferral on or off (off by default: every keyframe is made on the frame that
    /// decided it, with whatever depth that frame was given). Turning it off drops a waiting
    /// keyframe.
    pub fn set_defer_keyframes(&mut self, on: bool) {
        self.deferred.enabled = on;
        if !on {
            self.deferred.active = false;
        }
    }

    /// Says whether the depth map passed to the next [`Tracker::track`] call is that frame's own
    /// (true) or an older frame's (false; it still serves the keyframe decision and an
    /// initialisation). Stays until set again.
    pub fn set_depth_exact(&mut self, exact: bool) {
        self.deferred.depth_exact = exact;
    }

    /// Sequence number of the keyframe candidate waiting for its depth, if any.
    pub fn pending_keyframe(&self) -> Option<u64> {
        self.deferred.active.then_some(self.deferred.frame.seq)
    }

    /// Gives up the waiting keyframe candidate; returns its sequence number.
    pub fn cancel_keyframe(&mut self) -> Option<u64> {
        let seq = self.pending_keyframe();
        self.deferred.active = false;
        seq
    }

    /// Makes the waiting keyframe from its frame's own depth map `depth` (any resolution, raw
    /// image pixels like [`Tracker::track`]'s). Returns the keyframe event (None when nothing
    /// waited, the map it belonged to is gone, or the keyframe has no covisible neighbour).
    pub fn complete_keyframe(
        &mut self,
        depth: &DepthView<'_>,
    ) -> Result<Option<KeyframeEvent>, SlamError> {
        self.finish_deferred(Some(depth))
    }

    /// Makes the waiting keyframe without depth, when its frame's depth will not come (the
    /// depth service is down or stalled): the keyframe keeps the map points it tracked, and
    /// local mapping triangulates new ones against its neighbours, so the map keeps growing
    /// where the camera goes instead of tracking thinning out on the last keyframes made with
    /// depth. Returns the keyframe event as [`Tracker::complete_keyframe`] does.
    pub fn complete_keyframe_without_depth(&mut self) -> Result<Option<KeyframeEvent>, SlamError> {
        self.finish_deferred(None)
    }

    /// True when the last frame was tracked on few map points (local-map inliers below twice
    /// `min_local_map_inliers`, or not tracked): the map no longer covers the view, so a
    /// keyframe is needed even without depth.
    pub fn tracking_weak(&self) -> bool {
        self.prev_inliers < 2 * self.params.tracker.min_local_map_inliers
    }

    /// Shared body of the two: the kept frame's depth sampled from `depth` (none: all
    /// missing), then keyframe creation as [`Tracker::track`] would have done it.
    fn finish_deferred(
        &mut self,
        depth: Option<&DepthView<'_>>,
    ) -> Result<Option<KeyframeEvent>, SlamError> {
        if !self.deferred.active {
            return Ok(None);
        }
        self.deferred.active = false;
        let tracking = matches!(self.state, TrackingState::Ok | TrackingState::RecentlyLost);
        if !tracking || self.deferred.map_epoch != self.counters.new_maps {
            return Ok(None);
        }
        let (w, h) = (self.cam.width as usize, self.cam.height as usize);
        let (lo, hi) = (self.params.tracker.min_depth, self.params.tracker.max_depth);
        let d = &mut self.deferred.frame;
        d.depth.clear();
        d.depth.extend(d.features.keypoints.iter().map(|k| {
            let (u, v) = self.lens.raw_pixel(k.x, k.y);
            depth
                .and_then(|depth| depth.at(u, v, w, h))
                .filter(|&z| z >= lo && z <= hi)
                .unwrap_or(0.0)
        }));
        let map_arc = self.map.clone();
        let mut map = Self::lock_map(&map_arc)?;
        // The mapper may have fused points of this frame since it was kept.
        map.follow_replaced(&mut self.deferred.frame.map_points);
        // create_keyframe works on `current`; between two track calls `current` is scratch.
        std::mem::swap(&mut self.current, &mut self.deferred.frame);
        let quality = self.deferred.quality;
        let event = self.create_keyframe(&mut map).map(|mut e| {
            e.quality = quality;
            e
        });
        std::mem::swap(&mut self.current, &mut self.deferred.frame);
        Ok(event)
    }

    /// The keyframe step of a tracked frame: decide, then make the keyframe now or keep the
    /// frame until its own depth arrives.
    pub(crate) fn keyframe_step(&mut self, map: &mut Map, result: &mut TrackResult) {
        if self.deferred.active || !self.need_new_keyframe(map, result.inliers) {
            return;
        }
        if self.deferred.enabled && !self.deferred.depth_exact {
            keep_frame(&mut self.deferred.frame, &self.current);
            self.deferred.quality = result.quality;
            self.deferred.map_epoch = self.counters.new_maps;
            self.deferred.active = true;
            result.keyframe_deferred = true;
            return;
        }
        let quality = result.quality;
        result.keyframe_event = self.create_keyframe(map).map(|mut e| {
            e.quality = quality;
            e
        });
    }
}

/// Copies what keyframe creation reads from `src` into `dst`, reusing `dst`'s buffers.
fn keep_frame(dst: &mut Frame, src: &Frame) {
    dst.seq = src.seq;
    dst.timestamp = src.timestamp;
    dst.features.keypoints.clone_from(&src.features.keypoints);
    dst.features
        .descriptors
        .clone_from(&src.features.descriptors);
    dst.depth.clone_from(&src.depth);
    dst.map_points.clone_from(&src.map_points);
    dst.outlier.clone_from(&src.outlier);
    dst.pose_cw = src.pose_cw;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::GrayImageView;
    use crate::tracking::tests::{dataset, open_gray_depth};
    use crate::TrackerParams;
    use sol_datasets::{Frame as DataFrame, FrameSource};
    use std::collections::VecDeque;

    /// What a run produced.
    #[derive(Default)]
    struct Outcome {
        deferred: Vec<u64>,
        /// Keyframe events: (frame that produced it, keyframe seq).
        events: Vec<(u64, u64)>,
        immediate: usize,
        posed: usize,
        deferred_while_pending: usize,
    }

    /// Tracks `n` frames with dataset depth. `exact` = what the tracker is told about the
    /// depth of each frame; a waiting keyframe gets its own depth `delay` frames later
    /// (`cancel_first`: the first candidate is given up instead).
    fn run(n: usize, exact: bool, delay: u64, cancel_first: bool) -> Option<Outcome> {
        let root = dataset()?;
        let mut src = open_gray_depth(&root);
        let cam = src.info().camera.unwrap();
        let mut tracker = Tracker::new(cam, TrackerParams::default()).unwrap();
        tracker.set_defer_keyframes(true);
        tracker.set_depth_exact(exact);
        let mut frame = DataFrame::default();
        let mut recent: VecDeque<(u64, Vec<f32>)> = VecDeque::new();
        let mut out = Outcome::default();
        let mut cancelled = false;
        for _ in 0..n {
            assert!(src.read_next(&mut frame).unwrap());
            let (w, h) = (frame.width as usize, frame.height as usize);
            if let Some(p) = tracker.pending_keyframe() {
                if cancel_first && !cancelled {
                    assert_eq!(tracker.cancel_keyframe(), Some(p));
                    assert_eq!(tracker.pending_keyframe(), None);
                    cancelled = true;
                } else if frame.seq >= p + delay {
                    let (_, d) = recent.iter().find(|(s, _)| *s == p).unwrap();
                    let view = DepthView::new(d, w, h).unwrap();
                    if let Some(e) = tracker.complete_keyframe(&view).unwrap() {
                        out.events.push((p, e.keyframe_seq));
                    }
                }
            }
            let pending_before = tracker.pending_keyframe().is_some();
            let image = GrayImageView::new(&frame.pixels, w, h).unwrap();
            let depth = DepthView::new(&frame.depth, w, h).unwrap();
            let r = tracker
                .track(frame.seq, frame.timestamp, &image, Some(&depth), None)
                .unwrap();
            out.posed += usize::from(r.pose.is_some());
            if let Some(e) = &r.keyframe_event {
                out.immediate += 1;
                out.events.push((frame.seq, e.keyframe_seq));
            }
            if r.keyframe_deferred {
                out.deferred.push(frame.seq);
                out.deferred_while_pending += usize::from(pending_before);
                assert_eq!(tracker.pending_keyframe(), Some(frame.seq));
            }
            if recent.len() == 8 {
                recent.pop_front();
            }
            recent.push_back((frame.seq, frame.depth.clone()));
        }
        Some(out)
    }

    /// Depth only for the first frame (then the depth service is gone), the candidates
    /// waiting `wait` frames each; `without_depth`: then made without depth when tracking is
    /// weak (the service's outage rule), else given up. Returns (keyframes made, frames posed, ATE SE(3)).
    fn outage(n: usize, wait: u64, without_depth: bool) -> Option<(usize, usize, f64)> {
        let root = dataset()?;
        let mut src = open_gray_depth(&root);
        let cam = src.info().camera.unwrap();
        let mut tracker = Tracker::new(cam, TrackerParams::default()).unwrap();
        tracker.set_defer_keyframes(true);
        let mut frame = DataFrame::default();
        let (mut made, mut posed) = (0, 0);
        let mut traj = sol_datasets::Trajectory::default();
        for i in 0..n {
            assert!(src.read_next(&mut frame).unwrap());
            if let Some(p) = tracker.pending_keyframe().filter(|p| frame.seq > p + wait) {
                if without_depth && tracker.tracking_weak() {
                    made +=
                        usize::from(tracker.complete_keyframe_without_depth().unwrap().is_some());
                } else {
                    assert_eq!(tracker.cancel_keyframe(), Some(p));
                }
            }
            let (w, h) = (frame.width as usize, frame.height as usize);
            let image = GrayImageView::new(&frame.pixels, w, h).unwrap();
            let depth = DepthView::new(&frame.depth, w, h).unwrap();
            tracker.set_depth_exact(i == 0);
            let d = (i == 0).then_some(&depth);
            let r = tracker
                .track(frame.seq, frame.timestamp, &image, d, None)
                .unwrap();
            if let Some(p) = r.pose {
                posed += 1;
                traj.push(frame.timestamp, p);
            }
        }
        let ate = crate::tracking::tests::ate_of(&root, &traj, sol_metrics::Alignment::Se3);
        Some((made, posed, ate))
    }

    /// A depth outage from frame 1 on: keyframes made without depth keep the map growing by
    /// triangulation, and tracking holds over 240 frames (8 s; measured 240/240 posed, ATE
    /// 2.5 cm); candidates only given up leave the tracker on the first keyframe, and it is
    /// lost once the camera has left that keyframe's view (measured 99/240 posed).
    #[test]
    fn keyframes_without_depth_carry_tracking_through_a_depth_outage() {
        let Some((made, posed, ate)) = outage(240, 10, true) else {
            return;
        };
        let Some((_, posed_cancel, ate_cancel)) = outage(240, 10, false) else {
            return;
        };
        eprintln!(
            "depth outage: without-depth keyframes {made}, posed {posed}/240, ATE {ate:.4} m; \
             given up: posed {posed_cancel}/240, ATE {ate_cancel:.4} m"
        );
        assert!(made >= 3, "{made} keyframes made without depth");
        assert!(posed >= 230, "posed {posed} of 240");
        assert!(posed > posed_cancel || ate < 0.7 * ate_cancel);
    }

    #[test]
    fn keyframes_wait_for_their_own_depth() {
        let Some(o) = run(120, false, 3, false) else {
            return;
        };
        assert_eq!(o.immediate, 0, "no keyframe is made without its own depth");
        assert!(o.deferred.len() >= 2, "deferred {:?}", o.deferred);
        assert_eq!(o.deferred_while_pending, 0, "one candidate at a time");
        // Every completed keyframe is the frame that was kept, not the frame completing it.
        assert!(o.events.len() >= 2, "events {:?}", o.events);
        for (kept, kf) in &o.events {
            assert_eq!(kept, kf);
            assert!(o.deferred.contains(kf));
        }
        assert!(o.posed >= 114, "posed {} of 120", o.posed);
    }

    #[test]
    fn exact_depth_makes_keyframes_at_once() {
        let Some(o) = run(120, true, 3, false) else {
            return;
        };
        assert!(o.deferred.is_empty(), "deferred {:?}", o.deferred);
        assert!(o.immediate >= 2, "immediate {}", o.immediate);
    }

    #[test]
    fn a_cancelled_candidate_is_decided_again() {
        let Some(o) = run(120, false, 3, true) else {
            return;
        };
        // The first candidate was given up: a later frame became the next candidate.
        assert!(o.deferred.len() >= 2, "deferred {:?}", o.deferred);
        assert!(!o.events.iter().any(|(_, kf)| *kf == o.deferred[0]));
        assert!(!o.events.is_empty());
    }
}
