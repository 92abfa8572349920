//! Initialisation from a single frame with depth (the paper's pseudo RGB-D start).

use super::{PoseSource, TrackBreak, Tracker, TrackingState};
use crate::error::SlamError;
use crate::map::KeyFrame;
use std::collections::BTreeMap;

impl Tracker {
    /// Starts a map from the current frame if it has at least `min_init_points` keypoints with
    /// depth: one keyframe, one map point per such keypoint. The frame is placed at the last
    /// good pose (identity for the very first map); after a loss it is placed by PnP against
    /// the last tracked frame when that succeeds ([`Tracker::bridge_pose`]), its depth rescaled
    /// to the old map, so the trajectory keeps the camera's motion. Returns where the pose came
    /// from, `None` when no map was created.
    pub(crate) fn initialise(&mut self) -> Result<Option<PoseSource>, SlamError> {
        if self.current.n_with_depth() < self.params.tracker.min_init_points {
            return Ok(None);
        }
        let bridge = if self.state == TrackingState::Lost {
            self.bridge_pose()
        } else {
            None
        };
        self.mapper.wait_idle()?;
        let map_arc = self.map.clone();
        let mut map = Self::lock_map(&map_arc)?;
        map.clear();
        let (pose_cw, depth_scale) = bridge.unwrap_or_else(|| {
            let p = self.last_ok.map(|(_, p)| p);
            (p.unwrap_or_else(nalgebra::Isometry3::identity), 1.0)
        });
        let source = if bridge.is_some() {
            PoseSource::Bridged
        } else {
            PoseSource::Initialised
        };
        if self.state == TrackingState::Lost {
            self.counters.new_maps += 1;
            if bridge.is_some() {
                self.counters.bridged_maps += 1;
            }
            self.breaks.push(TrackBreak {
                last_ok_seq: self.last_ok.map(|(s, _)| s),
                reinit_seq: self.current.seq,
            });
        }
        let f = &mut self.current;
        f.pose_cw = pose_cw;
        let kf = KeyFrame {
            id: 0,
            frame_seq: f.seq,
            timestamp: f.timestamp,
            pose_cw,
            keypoints: f.features.keypoints.clone(),
            descriptors: f.features.descriptors.clone(),
            depth: f.depth.clone(),
            map_points: vec![None; f.features.len()],
            covisibility: BTreeMap::new(),
            parent: None,
        };
        let kf_id = map.add_keyframe(kf);
        let pose_wc = pose_cw.inverse();
        for i in 0..f.features.len() {
            let z = f.depth[i];
            if z <= 0.0 {
                continue;
            }
            let k = &f.features.keypoints[i];
            let pc = self
                .cam
                .unproject(k.x as f64, k.y as f64, z as f64 * depth_scale);
            let pw = pose_wc * pc;
            let p = map.add_point(pw.coords, kf_id, i);
            f.map_points[i] = Some(p);
            f.outlier[i] = false;
        }
        tracing::info!(
            seq = f.seq,
            points = map.n_points(),
            "map initialised from depth"
        );
        self.update_anchor(&map);
        drop(map);
        self.reference_kf = Some(kf_id);
        self.last_kf_seq = self.current.seq;
        self.kf_depth_scale = depth_scale;
        self.velocity = None;
        self.failed_frames = 0;
        self.state = TrackingState::Ok;
        self.mapper.insert(kf_id)?;
        Ok(Some(source))
    }
}
