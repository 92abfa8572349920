//! SLAM and adaptation topics: poses, keyframe bundles with matches, loss reports.

use crate::impl_header;
use iceoryx2::prelude::ZeroCopySend;

/// Tracking state of the SLAM front end for one frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("sol::TrackingState")]
pub enum TrackingState {
    /// No map yet.
    #[default]
    NotInitialised = 0,
    /// Tracking.
    Ok = 1,
    /// Lost for a few frames, relocalising.
    RecentlyLost = 2,
    /// Lost: the map was dropped.
    Lost = 3,
    /// Tracked, but the pose came from a recovery (relocalisation, or a new map bridged to the
    /// old one by PnP): valid, less trustworthy than `Ok`.
    Recovering = 4,
}

impl TrackingState {
    /// True when the frame has a pose (`Ok` or `Recovering`).
    pub fn has_pose(self) -> bool {
        matches!(self, Self::Ok | Self::Recovering)
    }
}

/// Estimated camera pose of one frame (fixed size, no payload).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("sol::PoseMsg")]
pub struct PoseMsg {
    /// Sequence number of the frame.
    pub frame_seq: u64,
    /// Dataset timestamp of the frame, seconds.
    pub dataset_time_s: f64,
    /// Camera-to-world transform, 3×4 row-major `[R | t]`.
    pub camera_to_world: [f64; 12],
    /// CLOCK_MONOTONIC ns at publish (stamped by the transport).
    pub publish_ns: u64,
    /// Random id of the publisher instance (stamped by the transport).
    pub origin: u64,
    /// Tracking state for this frame.
    pub state: TrackingState,
    /// Inlier map points of the final pose optimisation (0 without a pose).
    pub inliers: u32,
    /// Reprojection RMSE of those inliers, level-0 pixels (0 without a pose).
    pub reproj_rmse_px: f32,
    /// Explicit padding, keep 0.
    pub reserved: u32,
}
impl_header!(PoseMsg, frame_seq);

impl Default for PoseMsg {
    fn default() -> Self {
        Self {
            frame_seq: 0,
            dataset_time_s: 0.0,
            camera_to_world: crate::IDENTITY_3X4,
            publish_ns: 0,
            origin: 0,
            state: TrackingState::NotInitialised,
            inliers: 0,
            reproj_rmse_px: 0.0,
            reserved: 0,
        }
    }
}

/// One feature correspondence between a keyframe and a neighbour frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("sol::FeatureMatch")]
pub struct FeatureMatch {
    /// Pixel u in the keyframe.
    pub u_kf: f32,
    /// Pixel v in the keyframe.
    pub v_kf: f32,
    /// Map-point depth in the keyframe, metres (0 if none).
    pub depth_kf: f32,
    /// Pixel u in the neighbour.
    pub u_nb: f32,
    /// Pixel v in the neighbour.
    pub v_nb: f32,
    /// Map-point depth in the neighbour, metres (0 if none).
    pub depth_nb: f32,
}

/// Header of a keyframe bundle for adaptation; payload `[FeatureMatch]` of `n_matches`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("sol::KeyframeHeader")]
pub struct KeyframeHeader {
    /// Frame sequence number of the keyframe.
    pub keyframe_seq: u64,
    /// Frame sequence number of the neighbour frame.
    pub neighbour_seq: u64,
    /// Dataset timestamp of the keyframe.
    pub keyframe_time_s: f64,
    /// Dataset timestamp of the neighbour.
    pub neighbour_time_s: f64,
    /// Relative pose keyframe ← neighbour, 3×4 row-major.
    pub t_kf_from_neighbour: [f64; 12],
    /// CLOCK_MONOTONIC ns at publish (stamped by the transport).
    pub publish_ns: u64,
    /// Random id of the publisher instance (stamped by the transport).
    pub origin: u64,
    /// Number of matches in the payload.
    pub n_matches: u32,
    /// Tracking state of the keyframe's frame (`Recovering`: its pose came from a recovery; a
    /// learner may refuse it as supervision).
    pub state: TrackingState,
    /// Inliers of the keyframe's pose.
    pub inliers: u32,
    /// Reprojection RMSE of those inliers, level-0 pixels.
    pub reproj_rmse_px: f32,
}
impl_header!(KeyframeHeader, keyframe_seq);

impl Default for KeyframeHeader {
    fn default() -> Self {
        Self {
            keyframe_seq: 0,
            neighbour_seq: 0,
            keyframe_time_s: 0.0,
            neighbour_time_s: 0.0,
            t_kf_from_neighbour: crate::IDENTITY_3X4,
            publish_ns: 0,
            origin: 0,
            n_matches: 0,
            state: TrackingState::NotInitialised,
            inliers: 0,
            reproj_rmse_px: 0.0,
        }
    }
}

/// The terms of one learning step's loss, `W_s·L_p + 0.1·L_s + M·(0.1·L_g + 0.1·L_d)`: the
/// one definition the learner's step report, the loss message and `loss.csv`'s rows share.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("sol::LossTerms")]
pub struct LossTerms {
    /// Total weighted loss.
    pub total: f64,
    /// Photometric term (W_s·L_p).
    pub photometric: f64,
    /// Smoothness term (L_s, before its λ).
    pub smoothness: f64,
    /// Geometric (sparse) term (L_g, before its λ).
    pub geometric: f64,
    /// Depth consistency term (L_d, before its λ).
    pub depth: f64,
}

/// Losses of one adaptation step (fixed size), consumed by the supervisor's stop rule, with
/// the regression guard's check after the step, if any.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("sol::LossReport")]
pub struct LossReport {
    /// Adaptation step counter.
    pub step: u64,
    /// The loss and its terms.
    pub loss: LossTerms,
    /// Learning rate used.
    pub lr: f64,
    /// Wall time of the step in milliseconds.
    pub step_ms: f64,
    /// Keyframe sequence number the step trained on.
    pub keyframe_seq: u64,
    /// CLOCK_MONOTONIC ns at publish (stamped by the transport).
    pub publish_ns: u64,
    /// Random id of the publisher instance (stamped by the transport).
    pub origin: u64,
    /// Mean validation score (sparse depth error, `sol_adapt::guard`) of the candidate
    /// refiners at the regression guard's check after this step (NaN: no check, or too few
    /// held-out pairs).
    pub val_candidate: f64,
    /// Mean validation score of the last accepted refiners at that check.
    pub val_accepted: f64,
    /// Mean validation score of the frozen network at that check.
    pub val_frozen: f64,
    /// The check's decision: 0 no check at this step, 1 waiting (too few held-out pairs),
    /// 2 accepted, 3 rolled back, 4 rolled back to the frozen network, 5 pending (better,
    /// not by enough; training goes on).
    pub guard: u32,
    /// Pairs that judged the candidate at the check (held out; or, with prequential
    /// evidence, scored on arrival in the candidate's branch).
    pub holdout: u32,
    /// Pairs held out so far by this learner instance (cumulative, at the last check; 0
    /// without one; a restarted learner's guard starts again from 0).
    pub held_out: u32,
    /// Of `held_out`: held out on demand (too few fresh pairs held).
    pub held_out_on_demand: u32,
    /// Held-out pairs that expired so far (older than the guard's `max_age_frames`).
    pub expired: u32,
    /// Roll-backs to the frozen network so far because no fresh evidence was left for the
    /// accepted refiners (a subset of the checks with code 4).
    pub stale: u32,
    /// Pairs scored on arrival so far by the prequential guard (then trained on; 0 with
    /// held-out evidence).
    pub scored: u32,
    /// Evidence pairs kept at the check (prequential: fresh pairs vouching for the accepted
    /// state; held-out: the ring's pairs).
    pub evidence: u32,
}
impl_header!(LossReport, step);

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{offset_of, size_of};

    #[test]
    fn layouts_have_no_implicit_padding() {
        assert_eq!(size_of::<TrackingState>(), 4);
        assert_eq!(size_of::<PoseMsg>(), 8 * 2 + 96 + 16 + 16);
        assert_eq!(offset_of!(PoseMsg, state), 128);
        assert_eq!(offset_of!(PoseMsg, inliers), 132);
        assert_eq!(offset_of!(PoseMsg, reproj_rmse_px), 136);
        assert_eq!(offset_of!(PoseMsg, reserved), 140);
        assert_eq!(size_of::<FeatureMatch>(), 24);
        assert_eq!(size_of::<KeyframeHeader>(), 32 + 96 + 16 + 16);
        assert_eq!(offset_of!(KeyframeHeader, n_matches), 144);
        assert_eq!(offset_of!(KeyframeHeader, state), 148);
        assert_eq!(offset_of!(KeyframeHeader, inliers), 152);
        assert_eq!(offset_of!(KeyframeHeader, reproj_rmse_px), 156);
        assert_eq!(size_of::<LossReport>(), 88 + 24 + 8 + 24);
        assert_eq!(offset_of!(LossReport, guard), 112);
        assert_eq!(offset_of!(LossReport, stale), 132);
        assert_eq!(offset_of!(LossReport, evidence), 140);
    }

    #[test]
    fn only_ok_and_recovering_have_a_pose() {
        assert!(TrackingState::Ok.has_pose());
        assert!(TrackingState::Recovering.has_pose());
        for s in [
            TrackingState::NotInitialised,
            TrackingState::RecentlyLost,
            TrackingState::Lost,
        ] {
            assert!(!s.has_pose());
        }
        let d = PoseMsg::default();
        assert_eq!((d.inliers, d.reproj_rmse_px, d.reserved), (0, 0.0, 0));
    }

    #[test]
    fn defaults_are_identity() {
        assert_eq!(PoseMsg::default().camera_to_world, crate::IDENTITY_3X4);
        assert_eq!(
            KeyframeHeader::default().t_kf_from_neighbour,
            crate::IDENTITY_3X4
        );
    }
}
