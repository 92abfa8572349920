//! The cascade with local-map tracking after each stage, and the check of a weak pose.
//!
//! ORB-SLAM accepts the first stage that reaches its inlier floor. At large inter-frame motion
//! the constant-velocity prediction can be far off; the projection search then matches a few
//! points and the pose optimisation converges to a wrong pose that still passes the floor
//! (seen at stride 10 of 7-Scenes as single frames with 2–4° rotation error and 35–50
//! local-map inliers). So a motion-model pose whose local-map tracking ends below
//! `verify_below_inliers`, or below `verify_inlier_drop` of the previous frame's (a sudden
//! collapse, the same symptom at any absolute count), is checked: the reference keyframe is matched by descriptors, RANSAC
//! PnP gives a pose without any prior, that pose is tracked against the local map too, and the
//! one with more local-map inliers is kept.

use super::{PoseSource, Tracker, TrackingState};
use crate::map::{KeyFrameId, Map, MapPointId};
use nalgebra::Isometry3;

/// Local-map inliers needed to accept a relocalised pose (ORB-SLAM: 50).
const RELOC_MIN_LOCAL_INLIERS: usize = 50;

/// A frame pose with its associations, kept while another stage is tried.
#[derive(Debug, Clone, Default)]
pub struct Candidate {
    source: PoseSource,
    inliers: usize,
    pose_cw: Isometry3<f64>,
    rmse_px: f64,
    reference_kf: Option<KeyFrameId>,
    map_points: Vec<Option<MapPointId>>,
}

impl Tracker {
    /// Local-map inliers a pose from `source` needs to be accepted.
    pub(crate) fn needed_inliers(&self, source: PoseSource) -> usize {
        match source {
            PoseSource::Relocalised => self
                .params
                .tracker
                .min_local_map_inliers
                .max(RELOC_MIN_LOCAL_INLIERS),
            _ => self.params.tracker.min_local_map_inliers,
        }
    }

    /// Runs the cascade — motion model, reference keyframe (PnP-seeded), relocalisation — each
    /// stage followed by local-map tracking, and returns the accepted stage with its local-map
    /// inliers (`PoseSource::None` when none produced a pose). The frame holds that pose.
    pub(crate) fn locate(&mut self, map: &mut Map) -> (PoseSource, usize) {
        self.saved.source = PoseSource::None;
        self.saved.inliers = 0;
        self.reloc_try = Default::default();
        if self.state == TrackingState::Ok {
            if self.velocity.is_some() && self.track_motion_model(map) {
                let n = self.track_local_map(map);
                let dropped =
                    (n as f32) < self.params.tracker.verify_inlier_drop * self.prev_inliers as f32;
                if n >= self.params.tracker.verify_below_inliers && !dropped {
                    return (PoseSource::MotionModel, n);
                }
                self.counters.motion_checks += 1;
                self.save_candidate(PoseSource::MotionModel, n);
            }
            if self.track_reference_keyframe(map) {
                let n = self.track_local_map(map);
                self.keep_better(PoseSource::ReferenceKeyframe, n);
            }
            if self.saved.inliers >= self.needed_inliers(self.saved.source) {
                return self.restore_candidate();
            }
        }
        if self.relocalise(map) {
            let n = self.track_local_map(map);
            self.keep_better(PoseSource::Relocalised, n);
        }
        self.restore_candidate()
    }

    /// Keeps the frame's current pose as the candidate when it beats the saved one (more
    /// local-map inliers, the relocalisation floor counted); otherwise nothing changes.
    fn keep_better(&mut self, source: PoseSource, inliers: usize) {
        let margin = |s: PoseSource, n: usize| n as i64 - self.needed_inliers(s) as i64;
        let better = self.saved.source == PoseSource::None
            || margin(source, inliers) > margin(self.saved.source, self.saved.inliers);
        if better {
            self.save_candidate(source, inliers);
        }
    }

    /// Copies the frame's pose and associations into the candidate.
    fn save_candidate(&mut self, source: PoseSource, inliers: usize) {
        let c = &mut self.saved;
        c.source = source;
        c.inliers = inliers;
        c.pose_cw = self.current.pose_cw;
        c.rmse_px = self.pose_rmse_px;
        c.reference_kf = self.reference_kf;
        c.map_points.clone_from(&self.current.map_points);
    }

    /// Puts the candidate back into the frame; returns its stage and inliers.
    fn restore_candidate(&mut self) -> (PoseSource, usize) {
        let c = &self.saved;
        if c.source == PoseSource::None {
            return (PoseSource::None, 0);
        }
        self.current.pose_cw = c.pose_cw;
        self.pose_rmse_px = c.rmse_px;
        if c.reference_kf.is_some() {
            self.reference_kf = c.reference_kf;
        }
        self.current.map_points.clone_from(&c.map_points);
        for o in self.current.outlier.iter_mut() {
            *o = false;
        }
        (c.source, c.inliers)
    }
}
