//! The map across a restart: encode it for the file a restarted instance reads, and start
//! tracking from such a map by relocalising against it (so a crash leaves no offset in the
//! trajectory, and no keyframe the map had is lost).

use super::{Tracker, TrackingState};
use crate::error::SlamError;
use crate::map::Map;
use crate::optim::normalized;
use nalgebra::Isometry3;

/// What [`Tracker::restore_map`] took over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RestoredMap {
    /// Live keyframes of the restored map.
    pub keyframes: usize,
    /// Live map points.
    pub points: usize,
}

impl Tracker {
    /// Appends the current map's bytes ([`Map::encode`]) to `out`, holding the map lock while
    /// encoding (local mapping pauses for that time). Returns the live keyframe count.
    pub fn encode_map(&self, out: &mut Vec<u8>) -> Result<usize, SlamError> {
        let map = Self::lock_map(&self.map)?;
        map.encode(out);
        Ok(map.n_keyframes())
    }

    /// Starts from `map` (the map of an earlier instance of this run) instead of an empty one.
    /// The next frames relocalise against its newest keyframes and those nearest to the prior,
    /// as after a tracking failure (`RecentlyLost`); `camera_to_world`, the last pose that
    /// instance reported, is the prior and the bridge anchor should relocalisation fail for
    /// `lost_after_frames` frames and `lost_after_s` seconds (then a new map starts there, as
    /// without a restored map). Only before the first frame; a map without keyframes is
    /// ignored (`None`).
    pub fn restore_map(
        &mut self,
        map: Map,
        camera_to_world: Option<Isometry3<f64>>,
    ) -> Result<Option<RestoredMap>, SlamError> {
        if self.state != TrackingState::NotInitialised {
            return Err(SlamError::Restore(format!(
                "only before the first frame (state {:?})",
                self.state
            )));
        }
        let Some(newest) = map.keyframe_ids().last() else {
            return Ok(None);
        };
        if map.scale_factor != self.params.orb.scale_factor
            || map.n_levels != self.params.orb.n_levels
        {
            return Err(SlamError::Restore(format!(
                "the map was built with a {} levels × {} ORB pyramid, [slam.orb] asks for {} × {}",
                map.n_levels,
                map.scale_factor,
                self.params.orb.n_levels,
                self.params.orb.scale_factor
            )));
        }
        let kf = map.keyframe(newest).ok_or(SlamError::MapperGone)?;
        let pose_cw = match camera_to_world {
            Some(p) => normalized(&p.inverse()),
            None => kf.pose_cw,
        };
        let restored = RestoredMap {
            keyframes: map.n_keyframes(),
            points: map.n_points(),
        };
        self.last_kf_seq = kf.frame_seq;
        *Self::lock_map(&self.map)? = map;
        self.reference_kf = Some(newest);
        self.last.pose_cw = pose_cw;
        self.current.pose_cw = pose_cw;
        self.last_ok = Some((self.last_kf_seq, pose_cw));
        self.kf_depth_scale = 1.0;
        self.velocity = None;
        self.failed_frames = 0;
        self.state = TrackingState::RecentlyLost;
        Ok(Some(restored))
    }
}
