//! Tracking: the per-frame state machine of the pseudo RGB-D SLAM.
//!
//! [`Tracker::track`] takes a grey image, optionally a depth map (dataset depth or a network's
//! prediction, any resolution) and a mask (non-zero = do not use), and returns a
//! [`TrackResult`]. Stages, one file each:
//! - [`init`]: a map from the first frame with enough valid depth (no two-view start);
//! - [`motion`]: constant-velocity prediction + search by projection against the last frame,
//!   descriptor matching against the reference keyframe with a RANSAC PnP seed, and the
//!   motion-only BA wrapper shared by all stages;
//! - [`verify`]: the cascade (motion model → reference keyframe → relocalisation), each stage
//!   followed by local-map tracking; a weak motion-model pose is checked against PnP;
//! - [`relocalise`]: PnP against recent / covisible keyframes, then against the last tracked
//!   frame; the bridge that places a new map after a loss;
//! - [`local_map`]: projection of the local map's points, second pose optimisation;
//! - [`keyframe`]: the keyframe decision, keyframe creation with new points from depth, and the
//!   [`KeyframeEvent`] handed to SDD;
//! - [`deferred`]: a keyframe that waits for its own frame's depth (depth on demand);
//! - [`quality`]: where each pose came from, its inliers and RMSE, and the loss counters.
//!
//! States follow ORB-SLAM: `NotInitialised` → `Ok`; a failed frame is `RecentlyLost` (no pose
//! is emitted, the map is kept and the next frames relocalise); after `lost_after_frames`
//! failures spanning `lost_after_s` seconds (ORB-SLAM3's 3 s; the seconds only for a map of
//! more than 10 keyframes) the state is `Lost`, the map is dropped and the next frame with depth starts a new map placed by PnP against the last
//! tracked frame (else at the last good pose); the break is recorded in [`Tracker::breaks`]. A frame without a pose always says so (`pose: None`).

pub mod deferred;
pub mod frame;
pub mod init;
pub mod keyframe;
pub mod local_map;
pub mod motion;
pub mod params;
pub mod quality;
pub mod relocalise;
pub mod restore;
pub mod undistort;
pub mod verify;

pub use frame::Frame;
pub use keyframe::{KeyframeEvent, KeyframeMatch};
pub use params::{TrackerConfig, TrackerParams};
pub use quality::{PoseSource, TrackCounters, TrackQuality};
pub use restore::RestoredMap;
pub use undistort::KeypointUndistorter;

use crate::depth::DepthView;
use crate::error::SlamError;
use crate::features::ProjectionQuery;
use crate::features::{Features, GrayImageView, Match, MatchScratch, OrbExtractor};
use crate::map::{KeyFrameId, Map, MapPointId};
use crate::mapping::LocalMapper;
use crate::optim::normalized;
use crate::optim::pnp::PnpScratch;
use crate::optim::pose::PoseObservation;
use nalgebra::Isometry3;
use relocalise::{Anchor, RelocTry};
use sol_geometry::PinholeCamera;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

/// Keyframes a map needs for the `lost_after_s` window (ORB-SLAM3 Tracking.cc: a failed frame
/// is `RECENTLY_LOST` only in a map of more than 10 keyframes, else `LOST` at once).
const LOST_WINDOW_MIN_KEYFRAMES: usize = 10;

/// Tracking state (mirrors `sol_messages::TrackingState`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackingState {
    /// No map yet (waiting for a frame with depth).
    NotInitialised,
    /// Tracked; the pose is valid.
    Ok,
    /// This frame failed; the map is kept and the next frames try to recover.
    RecentlyLost,
    /// Failed for too long; the map was dropped and waits for a frame with depth.
    Lost,
}

/// What one call of [`Tracker::track`] produced.
#[derive(Debug, Clone)]
pub struct TrackResult {
    /// Frame sequence number.
    pub seq: u64,
    /// Camera-to-world pose, `None` when the frame could not be tracked.
    pub pose: Option<Isometry3<f64>>,
    /// State after this frame.
    pub state: TrackingState,
    /// Set when this frame became a keyframe with a covisible neighbour.
    pub keyframe_event: Option<KeyframeEvent>,
    /// Set when this frame was chosen as a keyframe but waits for its own depth map
    /// ([`Tracker::complete_keyframe`]; only with [`Tracker::set_defer_keyframes`]).
    pub keyframe_deferred: bool,
    /// True when this frame started a new map (first initialisation or after loss).
    pub initialised: bool,
    /// Inlier map points of the final pose optimisation.
    pub inliers: usize,
    /// Points of the local map the frame was last tracked against (0 when local-map tracking
    /// did not run): what the local map's size costs the tracker per frame.
    pub local_map_points: usize,
    /// Where the pose came from and how well it fits (source `None` without a pose).
    pub quality: TrackQuality,
    /// The pose relative to the frame's reference keyframe (`None` without a pose): with
    /// [`Tracker::final_pose`] at the end of a run it gives the frame's pose in the final map.
    pub reference: Option<FrameReference>,
    /// Time spent in tracking (extraction to keyframe decision), seconds: the tracker's own
    /// time, without [`TrackResult::mapping_wait_s`].
    pub tracking_s: f64,
    /// Lockstep only (`TrackerParams::lockstep`): seconds this call then waited for local
    /// mapping to finish the keyframes handed to it, after [`TrackResult::tracking_s`] was
    /// taken; 0 in realtime, where the mapper runs beside the tracker and is not waited for.
    /// It still delays this frame's pose.
    pub mapping_wait_s: f64,
    /// Where that time went, stage by stage.
    pub timings: TrackTimings,
}

/// Wall time of the stages of one [`Tracker::track`] call, seconds: what a latency profile
/// of the tracker needs to say which stage to speed up. The stages add up to
/// [`TrackResult::tracking_s`] up to the bookkeeping between them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrackTimings {
    /// ORB extraction: pyramid, FAST, selection, orientation, BRIEF.
    pub extract_s: f64,
    /// Per-frame preparation: keypoint undistortion, depth lookup, feature grid.
    pub prepare_s: f64,
    /// The pose: the tracking cascade with local-map tracking, or a map start.
    pub pose_s: f64,
    /// The keyframe decision and, when taken, keyframe creation (new points from depth).
    pub keyframe_s: f64,
}

/// A tracked frame's pose relative to its reference keyframe (ORB-SLAM3's
/// `mlRelativeFramePoses`): the keyframe it shared the most points with, or the keyframe it
/// became. Local BA moves keyframes after their frames were published; a pose stored this
/// way follows its keyframe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameReference {
    /// The reference keyframe.
    pub keyframe: KeyFrameId,
    /// T_frame_keyframe (world-to-camera of the frame times camera-to-world of the keyframe).
    pub t_frame_keyframe: Isometry3<f64>,
}

/// A discontinuity of the trajectory: tracking was lost and a new map started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackBreak {
    /// Last frame tracked in the old map.
    pub last_ok_seq: Option<u64>,
    /// Frame that started the new map.
    pub reinit_seq: u64,
}

/// The tracker: owns the feature extractor, the map (shared with the local-mapping thread) and
/// the last frame.
pub struct Tracker {
    /// The distortion-free pinhole: keypoints are undistorted in [`Frame::prepare`].
    pub(crate) cam: PinholeCamera,
    /// The lens model and the undistorted image bounds (projection visibility test).
    pub(crate) lens: KeypointUndistorter,
    pub(crate) params: TrackerParams,
    pub(crate) extractor: OrbExtractor,
    pub(crate) scale_factors: Vec<f32>,
    pub(crate) inv_sigma2: Vec<f32>,
    pub(crate) map: Arc<Mutex<Map>>,
    pub(crate) mapper: LocalMapper,
    pub(crate) state: TrackingState,
    pub(crate) current: Frame,
    pub(crate) last: Frame,
    /// T_cur_last of the last pair of consecutive tracked frames (constant-velocity model).
    pub(crate) velocity: Option<Isometry3<f64>>,
    /// Dataset time between that pair's frames, seconds (0 = unknown): the velocity is not
    /// extrapolated over a gap much longer than this (see [`motion`]).
    pub(crate) velocity_dt: f64,
    /// Dataset time of the first failed frame of the current loss (ORB-SLAM3 `mTimeStampLost`).
    pub(crate) lost_since: Option<f64>,
    pub(crate) reference_kf: Option<KeyFrameId>,
    pub(crate) last_kf_seq: u64,
    /// Depth-to-map scale applied to the last keyframe's depth (1 at a map start without a
    /// bridge): the fallback when a keyframe has too few samples for its own estimate.
    pub(crate) kf_depth_scale: f64,
    pub(crate) last_ok: Option<(u64, Isometry3<f64>)>,
    pub(crate) failed_frames: usize,
    /// Local-map inliers of the previous tracked frame (0 after a failure).
    pub(crate) prev_inliers: usize,
    pub(crate) breaks: Vec<TrackBreak>,
    pub(crate) scratch: MatchScratch,
    pub(crate) queries: Vec<ProjectionQuery>,
    pub(crate) query_kp: Vec<usize>,
    pub(crate) matches: Vec<Option<u32>>,
    /// Per map point: seq of the frame that last put it in the local map.
    pub(crate) point_stamp: Vec<u64>,
    pub(crate) local_points: Vec<usize>,
    pub(crate) local_kfs: Vec<KeyFrameId>,
    /// Scratch of the local keyframe choice: shared points per keyframe id (all zero between
    /// frames), the observing keyframes with their counts, one keyframe's best neighbours.
    pub(crate) kf_counts: Vec<usize>,
    pub(crate) kf_order: Vec<(KeyFrameId, usize)>,
    pub(crate) kf_neighbours: Vec<(KeyFrameId, usize)>,
    /// Scratch of the pose optimisations and PnP: observations, their keypoints, outliers.
    pub(crate) obs: Vec<PoseObservation>,
    pub(crate) obs_kp: Vec<usize>,
    pub(crate) obs_out: Vec<bool>,
    pub(crate) pnp_scratch: PnpScratch,
    pub(crate) bf_matches: Vec<Match>,
    /// Map-point features of the keyframe being matched, and their points.
    pub(crate) train: Features,
    pub(crate) train_point: Vec<MapPointId>,
    pub(crate) reloc_kfs: Vec<KeyFrameId>,
    /// Scratch of the relocalisation candidates nearest to the last pose (distance, keyframe).
    pub(crate) reloc_near: Vec<(f64, KeyFrameId)>,
    pub(crate) ratios: Vec<f64>,
    /// Scratch of the close-depth limit (the frame's keypoint depths, see [`keyframe`]).
    pub(crate) close_scratch: Vec<f32>,
    /// Per keyframe of the run: |ln| of the far-half over the near-half depth-to-map ratio
    /// (`predicted_depth_consistency`, see [`keyframe`]).
    pub(crate) band_disagreement: Vec<f32>,
    /// Scratch of the disagreement sample: (depth, map/depth ratio) per tracked keypoint.
    pub(crate) ratio_pairs: Vec<(f32, f64)>,
    /// Reprojection RMSE (px) of the last pose optimisation.
    pub(crate) pose_rmse_px: f64,
    /// The last tracked frame (for the bridge after a loss).
    pub(crate) anchor: Anchor,
    /// What the last relocalisation attempt found.
    pub(crate) reloc_try: RelocTry,
    /// Anchor map point of each bridge correspondence (parallel to `obs`).
    pub(crate) bridge_points: Vec<Option<MapPointId>>,
    pub(crate) counters: TrackCounters,
    /// The pose candidate kept while a second stage is tried (see [`verify`]).
    pub(crate) saved: verify::Candidate,
    /// The keyframe candidate waiting for its depth (see [`deferred`]).
    pub(crate) deferred: deferred::Deferred,
}

impl Tracker {
    /// A tracker for images of `cam`'s size (and lens: a distorted camera is undistorted per
    /// keypoint); spawns the local-mapping thread.
    pub fn new(cam: PinholeCamera, params: TrackerParams) -> Result<Self, SlamError> {
        params.validate()?;
        let lens = KeypointUndistorter::new(&cam)?;
        let cam = lens.pinhole();
        let extractor = OrbExtractor::new(params.orb.clone())
            .map_err(|source| SlamError::Features { seq: 0, source })?;
        let scale_factors = extractor.scale_factors().to_vec();
        let inv_sigma2 = extractor.inv_level_sigma2().to_vec();
        let map = Arc::new(Mutex::new(Map::new(
            params.orb.scale_factor,
            params.orb.n_levels,
        )));
        let mapper = LocalMapper::spawn(map.clone(), cam, params.clone());
        let cell = params.orb.matching.grid_cell_px;
        Ok(Self {
            cam,
            lens,
            extractor,
            scale_factors,
            inv_sigma2,
            map,
            mapper,
            state: TrackingState::NotInitialised,
            current: Frame::with_bounds(&lens.bounds(), cell),
            last: Frame::with_bounds(&lens.bounds(), cell),
            velocity: None,
            velocity_dt: 0.0,
            lost_since: None,
            reference_kf: None,
            last_kf_seq: 0,
            kf_depth_scale: 1.0,
            last_ok: None,
            failed_frames: 0,
            prev_inliers: 0,
            breaks: Vec::new(),
            scratch: MatchScratch::default(),
            queries: Vec::new(),
            query_kp: Vec::new(),
            matches: Vec::new(),
            point_stamp: Vec::new(),
            local_points: Vec::new(),
            local_kfs: Vec::new(),
            kf_counts: Vec::new(),
            kf_order: Vec::new(),
            kf_neighbours: Vec::new(),
            obs: Vec::new(),
            obs_kp: Vec::new(),
            obs_out: Vec::new(),
            pnp_scratch: PnpScratch::default(),
            bf_matches: Vec::new(),
            train: Features::default(),
            train_point: Vec::new(),
            reloc_kfs: Vec::new(),
            reloc_near: Vec::new(),
            ratios: Vec::new(),
            close_scratch: Vec::new(),
            band_disagreement: Vec::new(),
            ratio_pairs: Vec::new(),
            pose_rmse_px: 0.0,
            anchor: Anchor::default(),
            reloc_try: RelocTry::default(),
            bridge_points: Vec::new(),
            counters: TrackCounters::default(),
            saved: verify::Candidate::default(),
            deferred: deferred::Deferred::default(),
            params,
        })
    }

    /// Places the next map at `camera_to_world` (used when a restarted service resumes a
    /// trajectory: the old map is gone, the new one starts where the trajectory ended).
    /// Only meaningful before the first initialisation; it records no break.
    pub fn set_initial_pose(&mut self, seq: u64, camera_to_world: Isometry3<f64>) {
        self.last_ok = Some((seq, normalized(&camera_to_world.inverse())));
    }

    /// Current state.
    pub fn state(&self) -> TrackingState {
        self.state
    }

    /// True when the next frame can only be used with a depth map (no map yet / map dropped).
    pub fn needs_depth(&self) -> bool {
        matches!(
            self.state,
            TrackingState::NotInitialised | TrackingState::Lost
        )
    }

    /// Trajectory breaks so far (each a loss followed by a new map).
    pub fn breaks(&self) -> &[TrackBreak] {
        &self.breaks
    }

    /// Counts of frames without pose, losses, relocalisations and new maps so far.
    pub fn counters(&self) -> TrackCounters {
        self.counters
    }

    /// The shared map (locked by the tracker during `track` and by local mapping).
    pub fn map(&self) -> Arc<Mutex<Map>> {
        self.map.clone()
    }

    /// Blocks until local mapping has processed every keyframe handed to it.
    pub fn wait_for_mapping(&self) -> Result<(), SlamError> {
        self.mapper.wait_idle()
    }

    pub(crate) fn lock_map(map: &Mutex<Map>) -> Result<MutexGuard<'_, Map>, SlamError> {
        map.lock().map_err(|_| SlamError::MapperGone)
    }

    /// Tracks one frame. `depth` is used only to initialise and for new keyframes; `mask`
    /// (one byte per pixel, non-zero = excluded) removes features before tracking.
    pub fn track(
        &mut self,
        seq: u64,
        timestamp: f64,
        image: &GrayImageView<'_>,
        depth: Option<&DepthView<'_>>,
        mask: Option<&[u8]>,
    ) -> Result<TrackResult, SlamError> {
        let t0 = Instant::now();
        let (w, h) = (image.width(), image.height());
        if w != self.cam.width as usize || h != self.cam.height as usize {
            return Err(SlamError::ImageSize {
                seq,
                width: w,
                height: h,
                cam_width: self.cam.width,
                cam_height: self.cam.height,
            });
        }
        self.extractor
            .extract(image, mask, &mut self.current.features)
            .map_err(|source| SlamError::Features { seq, source })?;
        let t_extract = Instant::now();
        let range = (self.params.tracker.min_depth, self.params.tracker.max_depth);
        self.current
            .prepare(seq, timestamp, depth, (w, h), range, &self.lens);
        let t_prepare = Instant::now();
        self.local_points.clear();
        let mut result = TrackResult {
            seq,
            pose: None,
            state: self.state,
            keyframe_event: None,
            keyframe_deferred: false,
            initialised: false,
            inliers: 0,
            local_map_points: 0,
            quality: TrackQuality::default(),
            reference: None,
            tracking_s: 0.0,
            mapping_wait_s: 0.0,
            timings: TrackTimings::default(),
        };
        match self.state {
            TrackingState::NotInitialised | TrackingState::Lost => {
                self.start_map(&mut result)?;
            }
            TrackingState::Ok | TrackingState::RecentlyLost => {
                self.track_frame(&mut result)?;
            }
        }
        let t_pose = Instant::now();
        result.state = self.state;
        result.local_map_points = self.local_points.len();
        self.counters.frames += 1;
        if result.pose.is_some() {
            self.last_ok = Some((seq, self.current.pose_cw));
        } else {
            self.counters.frames_without_pose += 1;
        }
        std::mem::swap(&mut self.current, &mut self.last);
        result.tracking_s = t0.elapsed().as_secs_f64();
        let keyframe_s = result.timings.keyframe_s;
        result.timings = TrackTimings {
            extract_s: (t_extract - t0).as_secs_f64(),
            prepare_s: (t_prepare - t_extract).as_secs_f64(),
            pose_s: ((t_pose - t_prepare).as_secs_f64() - keyframe_s).max(0.0),
            keyframe_s,
        };
        if self.params.lockstep {
            let t_wait = Instant::now();
            self.mapper.wait_idle()?;
            result.mapping_wait_s = t_wait.elapsed().as_secs_f64();
        }
        Ok(result)
    }

    /// Ok / RecentlyLost: the cascade (motion model → reference keyframe → relocalisation),
    /// then the local map.
    fn track_frame(&mut self, result: &mut TrackResult) -> Result<(), SlamError> {
        let map_arc = self.map.clone();
        let mut map = Self::lock_map(&map_arc)?;
        // Points the local mapper fused since the last frame: follow them to the survivor.
        map.follow_replaced(&mut self.last.map_points);
        let (source, inliers) = self.locate(&mut map);
        let needed = self.needed_inliers(source);
        let ok = source != PoseSource::None && inliers >= needed;
        if ok {
            if source == PoseSource::Relocalised {
                self.counters.relocalisations += 1;
                tracing::info!(seq = self.current.seq, inliers, "relocalised");
            }
            // A velocity needs two consecutive tracked frames: after a failed frame the last
            // pose is only the prior, and the motion over the whole gap is no frame's velocity.
            let dt = self.current.timestamp - self.last.timestamp;
            self.velocity = (self.state == TrackingState::Ok)
                .then(|| normalized(&(self.current.pose_cw * self.last.pose_cw.inverse())));
            self.velocity_dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
            self.state = TrackingState::Ok;
            self.failed_frames = 0;
            self.lost_since = None;
            self.prev_inliers = inliers;
            result.pose = Some(self.current.pose_cw.inverse());
            result.inliers = inliers;
            result.quality = TrackQuality {
                source,
                inliers,
                rmse_px: self.pose_rmse_px,
            };
            let t_keyframe = Instant::now();
            self.keyframe_step(&mut map, result);
            result.timings.keyframe_s = t_keyframe.elapsed().as_secs_f64();
            result.reference = self.frame_reference(&map);
            self.update_anchor(&map);
            return Ok(());
        }
        if self.state == TrackingState::Ok {
            self.counters.losses += 1;
        }
        tracing::info!(
            seq = self.current.seq,
            after_frames = self.current.seq.saturating_sub(self.last.seq),
            best_stage = ?source,
            local_inliers = inliers,
            needed,
            reloc = ?self.reloc_try,
            keyframes = map.n_keyframes(),
            "frame not tracked"
        );
        self.failed_frames += 1;
        let lost_since = *self.lost_since.get_or_insert(self.current.timestamp);
        self.prev_inliers = 0;
        self.velocity = None;
        // Keep the last good pose as the prior of the next attempt.
        self.current.pose_cw = self.last.pose_cw;
        for m in self.current.map_points.iter_mut() {
            *m = None;
        }
        // ORB-SLAM3: a map of more than 10 keyframes is kept and every frame relocalises until
        // the loss is `lost_after_s` seconds old (here also `lost_after_frames` frames); a
        // smaller map, cheap to build again, only for `lost_after_frames` frames.
        let window = map.n_keyframes() > LOST_WINDOW_MIN_KEYFRAMES
            && self.current.timestamp - lost_since < self.params.tracker.lost_after_s;
        let recent = self.failed_frames < self.params.tracker.lost_after_frames || window;
        if recent && map.n_keyframes() > 1 {
            self.state = TrackingState::RecentlyLost;
            return Ok(());
        }
        drop(map);
        self.lose_map()?;
        // Start again right away when this frame has depth.
        self.start_map(result)
    }

    /// NotInitialised / Lost: a new map from this frame if it has depth.
    fn start_map(&mut self, result: &mut TrackResult) -> Result<(), SlamError> {
        let Some(source) = self.initialise()? else {
            return Ok(());
        };
        result.initialised = true;
        result.reference = self.frame_reference(&*Self::lock_map(&self.map)?);
        result.inliers = self.current.n_tracked();
        result.pose = Some(self.current.pose_cw.inverse());
        result.quality = TrackQuality {
            source,
            inliers: result.inliers,
            rmse_px: if source == PoseSource::Bridged {
                self.pose_rmse_px
            } else {
                0.0
            },
        };
        Ok(())
    }

    /// The current frame's pose relative to its reference keyframe (`None` without one).
    fn frame_reference(&self, map: &Map) -> Option<FrameReference> {
        let keyframe = self.reference_kf?;
        let k = map.keyframe(keyframe)?;
        Some(FrameReference {
            keyframe,
            t_frame_keyframe: normalized(&(self.current.pose_cw * k.pose_cw.inverse())),
        })
    }

    /// A frame's camera-to-world pose in the map as it is now: `reference` (from its
    /// [`TrackResult`]) composed with its keyframe's current pose, following culled keyframes
    /// to their parents. This is the keyframe-relative trajectory ORB-SLAM3 saves at the end
    /// of a run: a frame published before a local BA corrected its keyframe is moved with it.
    /// `None` when that map was dropped after a loss (use the published pose then).
    pub fn final_pose(
        &self,
        reference: &FrameReference,
    ) -> Result<Option<Isometry3<f64>>, SlamError> {
        let map = Self::lock_map(&self.map)?;
        Ok(map
            .keyframe_pose(reference.keyframe)
            .map(|kf_cw| normalized(&(reference.t_frame_keyframe * kf_cw)).inverse()))
    }

    /// Drops the map after a loss; the next initialisation continues the trajectory.
    fn lose_map(&mut self) -> Result<(), SlamError> {
        self.mapper.wait_idle()?;
        Self::lock_map(&self.map)?.clear();
        self.state = TrackingState::Lost;
        self.reference_kf = None;
        self.velocity = None;
        self.lost_since = None;
        tracing::warn!(seq = self.current.seq, "tracking lost; map dropped");
        Ok(())
    }
}

impl Drop for Tracker {
    fn drop(&mut self) {
        self.mapper.shutdown();
    }
}

#[cfg(test)]
mod tests;
