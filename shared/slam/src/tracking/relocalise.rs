//! Recovery stages of the cascade: relocalisation against recent and covisible keyframes (then
//! against the last tracked frame), and the bridge that places a new map by frame-to-frame PnP
//! against the last tracked frame.

use super::motion::PNP_MIN_INLIERS;
use super::Tracker;
use crate::features::{match_brute_force, BruteForceSearch, Features};
use crate::map::{KeyFrameId, Map, MapPointId};
use nalgebra::{Isometry3, Point3, Vector3};

/// Most recent keyframes (by id) tried by relocalisation besides the covisible ones.
const RECENT_KEYFRAMES: usize = 8;
/// Covisible neighbours of the reference keyframe tried by relocalisation.
const COVISIBLE_KEYFRAMES: usize = 10;
/// Keyframes nearest to the last pose (camera centres) tried besides the covisible and recent
/// ones: after a gap the camera is more likely near where it was than at the newest keyframe,
/// and a restored or sparse map's useful keyframe may be neither (a stand-in for ORB-SLAM's
/// bag-of-words candidates, which this map has no vocabulary for).
const NEAREST_KEYFRAMES: usize = 10;
/// Best/second ratio of relocalisation matching (ORB-SLAM: 0.75).
const RELOC_RATIO: f32 = 0.75;
/// Fewest descriptor matches before PnP is tried on a candidate (ORB-SLAM: 15).
const RELOC_MIN_MATCHES: usize = 15;
/// A candidate with this many PnP inliers ends the search early (ORB-SLAM: 50).
const RELOC_GOOD_INLIERS: usize = 50;
/// Fewest keypoints of the last tracked frame with a 3-D point for a bridge.
const BRIDGE_MIN_POINTS: usize = 30;
/// Fewest depth samples that make the median depth-to-map ratio of the anchor trustworthy.
const BRIDGE_MIN_SCALE_SAMPLES: usize = 20;

/// What the last relocalisation attempt found (for the log of a frame that failed).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RelocTry {
    /// Candidate keyframes tried.
    pub candidates: usize,
    /// Candidates with enough descriptor matches for PnP.
    pub matched: usize,
    /// Most RANSAC PnP inliers of any candidate (0 = no consensus).
    pub best_pnp: usize,
}

/// The last tracked frame, kept for the bridge after a loss (buffers are reused).
#[derive(Debug, Clone, Default)]
pub struct Anchor {
    /// Frame sequence number (`None` before the first tracked frame).
    pub seq: Option<u64>,
    /// World-to-camera pose.
    pub pose_cw: Isometry3<f64>,
    /// Its features.
    pub features: Features,
    /// Depth per keypoint from its depth map (0 = none), as given.
    pub depth: Vec<f32>,
    /// World position of the map point tracked at each keypoint (map scale), if any.
    pub world: Vec<Option<Vector3<f64>>>,
    /// That map point's id.
    pub points: Vec<Option<MapPointId>>,
}

impl Tracker {
    /// Keeps the current (tracked) frame as the bridge anchor.
    pub(crate) fn update_anchor(&mut self, map: &Map) {
        let f = &self.current;
        let a = &mut self.anchor;
        a.seq = Some(f.seq);
        a.pose_cw = f.pose_cw;
        a.features.keypoints.clone_from(&f.features.keypoints);
        a.features.descriptors.clone_from(&f.features.descriptors);
        a.depth.clone_from(&f.depth);
        a.points.clone_from(&f.map_points);
        a.world.clear();
        a.world.extend(
            f.map_points
                .iter()
                .map(|mp| mp.and_then(|p| map.point(p)).map(|p| p.position)),
        );
    }

    /// Relocalisation: RANSAC PnP against the reference keyframe's covisible neighbours and the
    /// most recent keyframes; the candidate with the most inliers wins. On success the pose and
    /// the winning associations are set (local-map tracking follows).
    pub(crate) fn relocalise(&mut self, map: &Map) -> bool {
        self.candidate_keyframes(map);
        let mut best: Option<(usize, KeyFrameId)> = None;
        let candidates = std::mem::take(&mut self.reloc_kfs);
        self.reloc_try = RelocTry {
            candidates: candidates.len(),
            ..RelocTry::default()
        };
        for &kf in &candidates {
            if self.match_keyframe(map, kf, RELOC_RATIO) < RELOC_MIN_MATCHES {
                continue;
            }
            self.reloc_try.matched += 1;
            let Some(r) = self.pnp_current(map) else {
                continue;
            };
            self.reloc_try.best_pnp = self.reloc_try.best_pnp.max(r.inliers);
            if best.is_none_or(|b| r.inliers > b.0) {
                best = Some((r.inliers, kf));
            }
            if r.inliers >= RELOC_GOOD_INLIERS {
                break;
            }
        }
        self.reloc_kfs = candidates;
        let Some((_, kf)) = best else {
            return self.relocalise_to_anchor(map);
        };
        // The associations are those of the last candidate tried: redo the winner's.
        if self.match_keyframe(map, kf, RELOC_RATIO) < RELOC_MIN_MATCHES {
            return false;
        }
        self.pnp_current(map).is_some()
    }

    /// Last resort before the frame counts as failed: PnP against the last tracked frame (as
    /// the frame-to-frame baseline does); its inlier keypoints that saw a map point become the
    /// associations that seed local-map tracking.
    fn relocalise_to_anchor(&mut self, map: &Map) -> bool {
        let Some((pose, _)) = self.bridge_pose() else {
            return false;
        };
        self.current.pose_cw = pose;
        for m in self.current.map_points.iter_mut() {
            *m = None;
        }
        let mut n = 0;
        for (k, &q) in self.obs_kp.iter().enumerate() {
            let point = self.bridge_points[k].filter(|p| map.point(*p).is_some());
            if let (false, Some(p)) = (self.obs_out[k], point) {
                self.current.map_points[q] = Some(p);
                self.current.outlier[q] = false;
                n += 1;
            }
        }
        n >= PNP_MIN_INLIERS
    }

    /// Relocalisation candidates: the reference keyframe, its best covisible keyframes, the
    /// most recent keyframes of the database, then the keyframes nearest to the last pose,
    /// each once.
    pub(crate) fn candidate_keyframes(&mut self, map: &Map) {
        self.reloc_kfs.clear();
        if let Some(r) = self.reference_kf.filter(|&r| map.keyframe(r).is_some()) {
            self.reloc_kfs.push(r);
            if let Some(k) = map.keyframe(r) {
                self.reloc_kfs.extend(k.best_covisible(COVISIBLE_KEYFRAMES));
            }
        }
        let n = map.database.len();
        let recent: Vec<KeyFrameId> = map
            .database
            .keyframes()
            .skip(n.saturating_sub(RECENT_KEYFRAMES))
            .collect();
        for kf in recent.into_iter().rev() {
            if !self.reloc_kfs.contains(&kf) && map.keyframe(kf).is_some() {
                self.reloc_kfs.push(kf);
            }
        }
        let prior = self.last.pose_cw.inverse().translation.vector;
        let mut near = std::mem::take(&mut self.reloc_near);
        near.clear();
        near.extend(
            map.database
                .keyframes()
                .filter(|kf| !self.reloc_kfs.contains(kf))
                .filter_map(|kf| map.keyframe(kf).map(|k| ((k.center() - prior).norm(), kf))),
        );
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.reloc_kfs
            .extend(near.iter().take(NEAREST_KEYFRAMES).map(|&(_, kf)| kf));
        self.reloc_near = near;
    }

    /// The pose of the current frame from PnP against the anchor (the last tracked frame) and
    /// the anchor's depth-to-map scale, so a new map continues the camera's motion in the old
    /// map's frame and scale. Anchor keypoints use their tracked map point where they had one,
    /// else their depth rescaled to the map. `None` when there is no anchor or no consensus.
    pub(crate) fn bridge_pose(&mut self) -> Option<(Isometry3<f64>, f64)> {
        self.anchor.seq?;
        let scale = self.anchor_depth_scale();
        let mut search = BruteForceSearch::from_params(&self.params.orb.matching);
        search.cross_check = true;
        search.ratio = 1.0;
        search.max_distance = self.params.orb.matching.max_distance_high;
        match_brute_force(
            &self.current.features,
            &self.anchor.features,
            &search,
            &mut self.scratch,
            &mut self.bf_matches,
        );
        let a = &self.anchor;
        let pose_wc = a.pose_cw.inverse();
        self.obs.clear();
        self.obs_kp.clear();
        self.bridge_points.clear();
        for m in &self.bf_matches {
            let (q, t) = (m.query as usize, m.train as usize);
            let world = a.world[t].or_else(|| {
                let z = a.depth[t] as f64 * scale;
                let k = &a.features.keypoints[t];
                (z > 0.0).then(|| (pose_wc * self.cam.unproject(k.x as f64, k.y as f64, z)).coords)
            });
            let Some(pw) = world else {
                continue;
            };
            self.obs_kp.push(q);
            self.bridge_points.push(a.points[t]);
            let obs = self.observation(pw, &self.current.features.keypoints[q]);
            self.obs.push(obs);
        }
        if self.obs.len() < BRIDGE_MIN_POINTS {
            return None;
        }
        let r = self.pnp_on_observations()?;
        Some((r.pose_cw, scale))
    }

    /// Median of (map-point depth in the anchor camera / anchor depth-map value) over anchor
    /// keypoints with both; 1 when too few (RGB-D: ≈ 1; pseudo depth: the map's scale).
    fn anchor_depth_scale(&mut self) -> f64 {
        let a = &self.anchor;
        self.ratios.clear();
        for (w, &z) in a.world.iter().zip(&a.depth) {
            if let (Some(pw), true) = (w, z > 0.0) {
                let zc = (a.pose_cw * Point3::from(*pw)).z;
                if zc > 0.0 {
                    self.ratios.push(zc / z as f64);
                }
            }
        }
        if self.ratios.len() < BRIDGE_MIN_SCALE_SAMPLES {
            return 1.0;
        }
        self.ratios.sort_by(|x, y| x.total_cmp(y));
        self.ratios[self.ratios.len() / 2]
    }
}
