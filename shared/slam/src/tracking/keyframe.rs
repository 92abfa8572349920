//! Keyframe decision, keyframe creation (new map points from depth) and keyframe events.

use super::Tracker;
use crate::map::{KeyFrame, KeyFrameId, Map};
use nalgebra::Isometry3;
use std::collections::BTreeMap;

/// One feature matched between a keyframe and its neighbour through a shared map point.
/// Pixels are raw image pixels (distorted, as the image and its depth map) in the events the
/// tracker hands out; inside the map keypoints are undistorted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyframeMatch {
    /// Keypoint in the keyframe (level-0 px).
    pub u_kf: f32,
    /// See `u_kf`.
    pub v_kf: f32,
    /// Map-point depth in the keyframe's camera (z), metres of the map.
    pub depth_kf: f32,
    /// Keypoint in the neighbour.
    pub u_nb: f32,
    /// See `u_nb`.
    pub v_nb: f32,
    /// Map-point depth in the neighbour's camera.
    pub depth_nb: f32,
}

/// What SDD needs about a new keyframe: the two frames, their relative pose and the 2-D
/// correspondences with their current map-point depths.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeEvent {
    /// Sequence number of the keyframe's frame.
    pub keyframe_seq: u64,
    /// Sequence number of the neighbour keyframe's frame (most shared points).
    pub neighbour_seq: u64,
    /// Dataset time of the keyframe.
    pub keyframe_time_s: f64,
    /// Dataset time of the neighbour.
    pub neighbour_time_s: f64,
    /// Transform from the neighbour's camera frame to the keyframe's camera frame.
    pub t_kf_from_neighbour: Isometry3<f64>,
    /// Matched features.
    pub matches: Vec<KeyframeMatch>,
    /// Tracking quality of the keyframe's frame (a learner may refuse recovery poses or poses
    /// on few inliers as supervision).
    pub quality: super::TrackQuality,
}

impl Tracker {
    /// The current frame's close-depth limit: `close_depth`, and with predicted depth also
    /// [`close_limit`]'s fraction of the frame's median keypoint depth.
    pub(crate) fn current_close_limit(&mut self) -> f32 {
        let t = &self.params.tracker;
        if !self.params.predicted_depth {
            return t.close_depth;
        }
        close_limit(
            &self.current.depth,
            t.close_depth,
            t.predicted_close_fraction,
            &mut self.close_scratch,
        )
    }

    /// The depth limit of the points the current keyframe makes from depth: the close limit of
    /// the keyframe decision ([`Tracker::current_close_limit`]), lowered to
    /// [`GATED_CLOSE_FRACTION`] × the median keypoint depth once the run's predicted depth has
    /// shown it disagrees with the map (`predicted_depth_consistency`). Records this
    /// keyframe's disagreement sample first.
    fn creation_close_limit(&mut self, map: &Map) -> f32 {
        let close = self.current_close_limit();
        let tol = self.params.tracker.predicted_depth_consistency;
        if !self.params.predicted_depth || tol <= 0.0 {
            return close;
        }
        let sample = band_disagreement(map, &self.current, &mut self.ratio_pairs);
        if let Some(d) = sample {
            self.band_disagreement.push(d as f32);
        }
        let gated = depth_disagrees(&self.band_disagreement, tol, &mut self.close_scratch);
        tracing::debug!(
            target: "sol_slam::depth_scale",
            seq = self.current.seq,
            sample,
            samples = self.band_disagreement.len(),
            gated,
            "predicted-depth disagreement"
        );
        if !gated {
            return close;
        }
        let gated = close_limit(
            &self.current.depth,
            self.params.tracker.close_depth,
            GATED_CLOSE_FRACTION,
            &mut self.close_scratch,
        );
        close.min(gated)
    }

    /// ORB-SLAM2's RGB-D keyframe criteria.
    pub(crate) fn need_new_keyframe(&mut self, map: &Map, inliers: usize) -> bool {
        let close = self.current_close_limit();
        let Some(rk) = self.reference_kf.and_then(|k| map.keyframe(k)) else {
            return true;
        };
        let min_obs = match map.n_keyframes() {
            0 | 1 => 1,
            _ => self.params.tracker.keyframe_min_observations,
        };
        let ref_matches = rk.tracked_points(map, min_obs);
        let idle = self.mapper.is_idle();
        let f = &self.current;
        let (mut tracked_close, mut untracked_close) = (0usize, 0usize);
        for (i, &z) in f.depth.iter().enumerate() {
            if z > 0.0 && z < close {
                if f.map_points[i].is_some() && !f.outlier[i] {
                    tracked_close += 1;
                } else {
                    untracked_close += 1;
                }
            }
        }
        let need_close = tracked_close < 100 && untracked_close > 70;
        let flow = if self.params.tracker.keyframe_max_flow > 0.0 {
            rms_flow(map, f, &rk.pose_cw, &self.cam)
        } else {
            0.0
        };
        let max_flow = self.params.tracker.keyframe_max_flow as f64
            * (self.cam.width + self.cam.height) as f64;
        let need_flow = self.params.tracker.keyframe_max_flow > 0.0 && flow > max_flow;
        let since = f.seq.saturating_sub(self.last_kf_seq);
        let c1a = since >= self.params.tracker.max_frames_between_keyframes;
        let c1b = idle;
        let c1c = (inliers as f32) < 0.25 * ref_matches as f32 || need_close;
        let c2 = ((inliers as f32) < self.params.tracker.keyframe_ratio * ref_matches as f32
            || need_close
            || need_flow)
            && inliers > 15;
        tracing::debug!(
            target: "sol_slam::keyframe_decision",
            seq = f.seq,
            inliers,
            ref_matches,
            tracked_close,
            untracked_close,
            flow,
            need = (c1a || c1b || c1c) && c2,
            "keyframe decision"
        );
        (c1a || c1b || c1c) && c2
    }

    /// Turns the current frame into a keyframe: observations for its tracked points, new map
    /// points for the closest untracked keypoints with depth, covisibility links; hands it to
    /// local mapping and returns the event for SDD.
    pub(crate) fn create_keyframe(&mut self, map: &mut Map) -> Option<KeyframeEvent> {
        let close = self.creation_close_limit(map);
        let f = &mut self.current;
        let kf = KeyFrame {
            id: 0,
            frame_seq: f.seq,
            timestamp: f.timestamp,
            pose_cw: f.pose_cw,
            keypoints: f.features.keypoints.clone(),
            descriptors: f.features.descriptors.clone(),
            depth: f.depth.clone(),
            map_points: vec![None; f.features.len()],
            covisibility: BTreeMap::new(),
            parent: None,
        };
        let id = map.add_keyframe(kf);
        for (i, mp) in f.map_points.iter().enumerate() {
            if let Some(p) = mp.filter(|p| map.point(*p).is_some()) {
                if !f.outlier[i] {
                    map.add_observation(p, id, i);
                    map.update_point(p);
                }
            }
        }
        // The depth map's scale relative to the map (pseudo depth: its scale varies from frame
        // to frame; new points would otherwise mix scales with the points already tracked).
        // With too few tracked samples for an estimate, the last keyframe's scale is kept:
        // falling back to the raw depth (1) would put this keyframe's points at another scale
        // than the map once the map's scale has moved away from the depth's.
        let depth_scale = depth_scale_to_map(map, f).map_or(self.kf_depth_scale, |r| {
            r.powf(self.params.tracker.depth_scale_align as f64)
        });
        tracing::debug!(
            target: "sol_slam::depth_scale",
            seq = f.seq,
            depth_scale,
            "keyframe depth scale"
        );
        self.kf_depth_scale = depth_scale;
        let f = &mut self.current;
        // New points from depth for untracked keypoints, closest first.
        let mut cand: Vec<(f32, usize)> = f
            .depth
            .iter()
            .enumerate()
            .filter(|(i, &z)| z > 0.0 && f.map_points[*i].is_none())
            .map(|(i, &z)| (z, i))
            .collect();
        cand.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let pose_wc = f.pose_cw.inverse();
        for (n, &(z, i)) in cand.iter().enumerate() {
            if n >= self.params.tracker.max_new_points || (z > close && n >= MIN_NEW_DEPTH_POINTS) {
                break;
            }
            let k = &f.features.keypoints[i];
            let zs = z as f64 * depth_scale;
            let pw = pose_wc * self.cam.unproject(k.x as f64, k.y as f64, zs);
            let p = map.add_point(pw.coords, id, i);
            f.map_points[i] = Some(p);
            f.outlier[i] = false;
        }
        map.update_connections(id);
        self.last_kf_seq = f.seq;
        self.reference_kf = Some(id);
        let mut event = keyframe_event(map, id, self.params.tracker.sdd_neighbour_min_parallax_deg);
        if let Some(e) = event.as_mut() {
            self.lens.distort_event(e); // consumers read raw-image depth maps
        }
        if self.mapper.insert(id).is_err() {
            tracing::error!("local mapping thread is gone; keyframe {id} not refined");
        }
        event
    }
}

/// Points a keyframe makes from depth even when fewer of its keypoints are close (ORB-SLAM's
/// `CreateNewKeyFrame`: the 100 closest).
const MIN_NEW_DEPTH_POINTS: usize = 100;

/// The depth below which a keypoint is close: `close_depth`, lowered to `fraction` × the median
/// of `depth`'s positive values when `fraction > 0` (predicted depth, whose metres are not a
/// sensor's; `scratch` holds the copy the median is selected in).
pub(crate) fn close_limit(
    depth: &[f32],
    close_depth: f32,
    fraction: f32,
    scratch: &mut Vec<f32>,
) -> f32 {
    if fraction <= 0.0 {
        return close_depth;
    }
    scratch.clear();
    scratch.extend(depth.iter().copied().filter(|&z| z > 0.0));
    if scratch.is_empty() {
        return close_depth;
    }
    let mid = scratch.len() / 2;
    let (_, median, _) = scratch.select_nth_unstable_by(mid, f32::total_cmp);
    close_depth.min(fraction * *median)
}

/// RMS image motion (px) of frame `f`'s inlier map points between the pose `ref_cw` and the
/// frame's own pose; 0 without any point in front of both cameras.
fn rms_flow(
    map: &Map,
    f: &super::Frame,
    ref_cw: &Isometry3<f64>,
    cam: &sol_geometry::PinholeCamera,
) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (mp, &out) in f.map_points.iter().zip(&f.outlier) {
        let Some(p) = mp.and_then(|p| map.point(p)).filter(|_| !out) else {
            continue;
        };
        let pw = nalgebra::Point3::from(p.position);
        if let (Some(a), Some(b)) = (cam.project(&(f.pose_cw * pw)), cam.project(&(ref_cw * pw))) {
            sum += (a - b).norm_squared();
            n += 1;
        }
    }
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Fewest tracked points with depth for a depth-to-map scale estimate.
const MIN_SCALE_SAMPLES: usize = 20;

/// Fraction of the median keypoint depth below which a keyframe makes points once predicted
/// depth disagrees with the map (as `predicted_close_fraction` 0.5, measured there).
const GATED_CLOSE_FRACTION: f32 = 0.5;

/// Keyframe samples the disagreement gate needs beyond the first [`WARMUP_SAMPLES`].
const MIN_DISAGREEMENT_SAMPLES: usize = 5;

/// The run's first keyframe samples, left out of the gate: the first keyframes agree with the
/// map trivially (its points were made from the same network a few frames before).
const WARMUP_SAMPLES: usize = 4;

/// |ln(far / near)| of frame `f`'s tracked inlier keypoints with depth: `near` and `far` are
/// the median map/depth ratios of the nearer and the farther half by depth (`pairs` is
/// scratch: depth, ratio). `None` with fewer than 2 × [`MIN_SCALE_SAMPLES`] samples.
fn band_disagreement(map: &Map, f: &super::Frame, pairs: &mut Vec<(f32, f64)>) -> Option<f64> {
    pairs.clear();
    pairs.extend(
        f.map_points
            .iter()
            .zip(&f.outlier)
            .zip(&f.depth)
            .filter_map(|((mp, &out), &z)| {
                let p = map.point((*mp)?)?;
                if out || z <= 0.0 {
                    return None;
                }
                let zc = (f.pose_cw * nalgebra::Point3::from(p.position)).z;
                (zc > 0.0).then(|| (z, zc / z as f64))
            }),
    );
    if pairs.len() < 2 * MIN_SCALE_SAMPLES {
        return None;
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let h = pairs.len() / 2;
    let median_ratio = |band: &mut [(f32, f64)]| {
        let mid = band.len() / 2;
        band.select_nth_unstable_by(mid, |a, b| a.1.total_cmp(&b.1))
            .1
             .1
    };
    let (near_band, far_band) = pairs.split_at_mut(h);
    let (near, far) = (median_ratio(near_band), median_ratio(far_band));
    (near > 0.0 && far > 0.0).then(|| (far / near).ln().abs())
}

/// Whether the median of the disagreement `samples` after the first [`WARMUP_SAMPLES`] (at
/// least [`MIN_DISAGREEMENT_SAMPLES`] of them) exceeds `tol` (`scratch` holds the copy the
/// median is selected in).
fn depth_disagrees(samples: &[f32], tol: f32, scratch: &mut Vec<f32>) -> bool {
    let Some(used) = samples.get(WARMUP_SAMPLES..) else {
        return false;
    };
    if used.len() < MIN_DISAGREEMENT_SAMPLES {
        return false;
    }
    scratch.clear();
    scratch.extend_from_slice(used);
    let mid = scratch.len() / 2;
    *scratch.select_nth_unstable_by(mid, f32::total_cmp).1 > tol
}

/// Median of (map-point depth in the frame's camera / depth-map value) over the frame's tracked
/// inlier keypoints that have depth; `None` with fewer than [`MIN_SCALE_SAMPLES`].
fn depth_scale_to_map(map: &Map, f: &super::Frame) -> Option<f64> {
    let mut ratios: Vec<f64> = f
        .map_points
        .iter()
        .zip(&f.outlier)
        .zip(&f.depth)
        .filter_map(|((mp, &out), &z)| {
            let p = map.point((*mp)?)?;
            if out || z <= 0.0 {
                return None;
            }
            let zc = (f.pose_cw * nalgebra::Point3::from(p.position)).z;
            (zc > 0.0).then(|| zc / z as f64)
        })
        .collect();
    if ratios.len() < MIN_SCALE_SAMPLES {
        return None;
    }
    ratios.sort_by(|a, b| a.total_cmp(b));
    Some(ratios[ratios.len() / 2])
}

/// The event of keyframe `id` against a covisible neighbour.
///
/// `min_parallax_deg = 0`: the neighbour sharing the most map points (ORB-SLAM's best
/// covisible keyframe). `> 0`: the covisible keyframe with the most shared points whose rays
/// from the two camera centres meet at this angle or more — the points SDD's two-view
/// triangulation keeps (`adapt.sdd.min_parallax_deg`). Under slow forward motion with dense
/// keyframes the most-shared neighbour is the previous keyframe, whose short baseline leaves
/// few triangulable points; ties and a candidate-less map fall back to the most-shared order.
pub fn keyframe_event(map: &Map, id: KeyFrameId, min_parallax_deg: f32) -> Option<KeyframeEvent> {
    let kf = map.keyframe(id)?;
    let ranked: Vec<KeyFrameId> = kf
        .best_covisible(kf.covisibility.len())
        .into_iter()
        .filter(|&n| n != id)
        .collect();
    let nb_id = if min_parallax_deg > 0.0 {
        most_triangulable(map, kf, &ranked, min_parallax_deg as f64)
    } else {
        ranked.first().copied()
    }?;
    let nb = map.keyframe(nb_id)?;
    let mut matches = Vec::new();
    for (i, mp) in kf.map_points.iter().enumerate() {
        let Some(p) = mp.and_then(|p| map.point(p)) else {
            continue;
        };
        let Some(&j) = p.observations.get(&nb_id) else {
            continue;
        };
        let zk = (kf.pose_cw * nalgebra::Point3::from(p.position)).z;
        let zn = (nb.pose_cw * nalgebra::Point3::from(p.position)).z;
        let (a, b) = (&kf.keypoints[i], &nb.keypoints[j]);
        matches.push(KeyframeMatch {
            u_kf: a.x,
            v_kf: a.y,
            depth_kf: zk.max(0.0) as f32,
            u_nb: b.x,
            v_nb: b.y,
            depth_nb: zn.max(0.0) as f32,
        });
    }
    Some(KeyframeEvent {
        keyframe_seq: kf.frame_seq,
        neighbour_seq: nb.frame_seq,
        keyframe_time_s: kf.timestamp,
        neighbour_time_s: nb.timestamp,
        t_kf_from_neighbour: kf.pose_cw * nb.pose_cw.inverse(),
        matches,
        quality: super::TrackQuality::default(),
    })
}

/// Among `ranked` (most shared first), the keyframe sharing the most points with `kf` at a
/// parallax of at least `min_deg`; the first of `ranked` when none reaches it.
fn most_triangulable(
    map: &Map,
    kf: &KeyFrame,
    ranked: &[KeyFrameId],
    min_deg: f64,
) -> Option<KeyFrameId> {
    let centre = |k: &KeyFrame| k.pose_cw.inverse().translation.vector;
    let c0 = centre(kf);
    let centres: Vec<(KeyFrameId, nalgebra::Vector3<f64>)> = ranked
        .iter()
        .filter_map(|&n| map.keyframe(n).map(|k| (n, centre(k))))
        .collect();
    let cos_max = min_deg.to_radians().cos();
    let mut counts = vec![0usize; centres.len()];
    for p in kf
        .map_points
        .iter()
        .filter_map(|mp| mp.and_then(|p| map.point(p)))
    {
        let r0 = p.position - c0;
        for (i, (n, c)) in centres.iter().enumerate() {
            if !p.observations.contains_key(n) {
                continue;
            }
            let r1 = p.position - c;
            let den = r0.norm() * r1.norm();
            if den > 0.0 && r0.dot(&r1) / den <= cos_max {
                counts[i] += 1;
            }
        }
    }
    // Strictly more wins, so ties keep the most-shared order.
    let mut best: Option<(usize, KeyFrameId)> = None;
    for (i, &(n, _)) in centres.iter().enumerate() {
        if counts[i] > best.map_or(0, |b| b.0) {
            best = Some((counts[i], n));
        }
    }
    best.map(|b| b.1).or_else(|| ranked.first().copied())
}

/// A level-0 keypoint at the image origin, for test keyframes whose keypoint positions do not
/// matter.
#[cfg(test)]
fn test_keypoint() -> crate::features::Keypoint {
    crate::features::Keypoint {
        x: 0.0,
        y: 0.0,
        level: 0,
        angle: 0.0,
        response: 1.0,
        size: 31.0,
    }
}

#[cfg(test)]
mod neighbour_tests {
    use super::*;
    use crate::features::Descriptor;
    use nalgebra::Vector3;

    fn keyframe(seq: u64, n: usize, z: f64) -> KeyFrame {
        let kp = test_keypoint();
        KeyFrame {
            id: 0,
            frame_seq: seq,
            timestamp: seq as f64,
            // Camera centre at (0, 0, z): forward motion along the optical axis.
            pose_cw: Isometry3::translation(0.0, 0.0, -z),
            keypoints: vec![kp; n],
            descriptors: (0..n).map(|i| Descriptor([i as u64, 0, 0, 0])).collect(),
            depth: vec![1.0; n],
            map_points: vec![None; n],
            covisibility: BTreeMap::new(),
            parent: None,
        }
    }

    /// The newest keyframe shares 30 points with the previous one (0.05 apart: every ray pair
    /// < 1°) and 20 with an older one (1.0 apart: the points farther off-axis reach > 1°):
    /// most-shared picks the previous, the parallax rule the older one.
    #[test]
    fn parallax_rule_prefers_the_triangulable_neighbour() {
        let mut map = Map::new(1.2, 8);
        let old = map.add_keyframe(keyframe(0, 40, 0.0));
        let prev = map.add_keyframe(keyframe(8, 40, 0.95));
        let new = map.add_keyframe(keyframe(9, 40, 1.0));
        for i in 0..30 {
            // Points 1 m to the side, 10 m ahead of the newest camera.
            let p = map.add_point(Vector3::new(1.0, 0.1 * i as f64, 11.0), new, i);
            map.add_observation(p, prev, i);
            if i < 20 {
                map.add_observation(p, old, i);
            }
        }
        for k in [old, prev, new] {
            map.update_connections(k);
        }
        let most_shared = keyframe_event(&map, new, 0.0).unwrap();
        assert_eq!(most_shared.neighbour_seq, 8);
        assert_eq!(most_shared.matches.len(), 30);
        let triangulable = keyframe_event(&map, new, 1.0).unwrap();
        assert_eq!(triangulable.neighbour_seq, 0);
        assert_eq!(triangulable.matches.len(), 20);
        // A threshold no pair reaches falls back to the most-shared neighbour.
        assert_eq!(keyframe_event(&map, new, 60.0).unwrap().neighbour_seq, 8);
    }
}

#[cfg(test)]
mod decision_tests {
    use super::*;
    use crate::features::Descriptor;
    use crate::TrackerParams;
    use nalgebra::{UnitQuaternion, Vector3};
    use sol_geometry::PinholeCamera;

    /// A tracker whose map holds three keyframes at the origin and `n` points 2 m ahead, each
    /// seen by all three; the newest keyframe is the reference and the current frame, at
    /// `pose_cw`, tracks the first `tracked` of them.
    fn tracker(
        params: TrackerParams,
        n: usize,
        tracked: usize,
        pose_cw: Isometry3<f64>,
    ) -> Tracker {
        let cam = PinholeCamera::new(525.0, 525.0, 319.5, 239.5, 640, 480).unwrap();
        let mut t = Tracker::new(cam, params).unwrap();
        let kp = test_keypoint();
        let ids: Vec<KeyFrameId> = {
            let mut map = t.map.lock().unwrap();
            let ids: Vec<KeyFrameId> = (0..3u64)
                .map(|i| {
                    map.add_keyframe(KeyFrame {
                        id: 0,
                        frame_seq: i,
                        timestamp: i as f64,
                        pose_cw: Isometry3::identity(),
                        keypoints: vec![kp; n],
                        descriptors: (0..n).map(|j| Descriptor([j as u64, 0, 0, 0])).collect(),
                        depth: vec![2.0; n],
                        map_points: vec![None; n],
                        covisibility: BTreeMap::new(),
                        parent: None,
                    })
                })
                .collect();
            let cur = &mut t.current;
            cur.map_points = vec![None; n];
            cur.outlier = vec![false; n];
            cur.depth = vec![0.0; n];
            for j in 0..n {
                // A grid over the central image: x, y within ±0.6 m at 2 m.
                let (x, y) = ((j % 20) as f64 * 0.06 - 0.6, (j / 20) as f64 * 0.06 - 0.6);
                let p = map.add_point(Vector3::new(x, y, 2.0), ids[0], j);
                map.add_observation(p, ids[1], j);
                map.add_observation(p, ids[2], j);
                if j < tracked {
                    cur.map_points[j] = Some(p);
                }
            }
            ids
        };
        t.reference_kf = ids.last().copied();
        t.current.seq = 3;
        t.last_kf_seq = 2;
        t.current.pose_cw = pose_cw;
        t
    }

    fn need(params: TrackerParams, tracked: usize, pose_cw: Isometry3<f64>) -> bool {
        let mut t = tracker(params, 400, tracked, pose_cw);
        let map = t.map.clone();
        let map = map.lock().unwrap();
        t.need_new_keyframe(&map, tracked)
    }

    fn turned(deg: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_euler_angles(0.0, deg.to_radians(), 0.0),
        )
    }

    /// The flow rule: with every reference point still tracked (no ratio keyframe), a camera
    /// turned by 5° (≈ 46 px of image motion, above 0.02 × (640 + 480) = 22.4 px) needs a
    /// keyframe, one moved by 1 cm (≈ 2.6 px) does not; without the rule neither does.
    #[test]
    fn image_motion_since_the_reference_keyframe_inserts_a_keyframe() {
        let flow = TrackerParams {
            tracker: crate::TrackerConfig {
                keyframe_max_flow: 0.02,
                ..Default::default()
            },
            ..Default::default()
        };
        let off = TrackerParams {
            tracker: crate::TrackerConfig {
                keyframe_max_flow: 0.0,
                ..Default::default()
            },
            ..Default::default()
        };
        let moved = Isometry3::translation(0.01, 0.0, 0.0);
        assert!(need(flow.clone(), 400, turned(5.0)));
        assert!(!need(flow.clone(), 400, moved));
        assert!(!need(flow.clone(), 400, Isometry3::identity()));
        assert!(!need(off.clone(), 400, turned(5.0)));
        // A real drop in tracked points still inserts one at rest.
        assert!(need(flow, 200, Isometry3::identity()));
        assert!(need(off, 200, Isometry3::identity()));
    }

    /// A keyframe with too few tracked points with depth for its own depth-to-map scale makes
    /// its points at the last keyframe's scale (here 0.5: the map at half the depth's scale),
    /// not at the raw depth: a point of depth 4 lands 2 m ahead, and the scale carries on.
    #[test]
    fn too_few_scale_samples_keep_the_last_keyframes_scale() {
        let n = 400;
        // 5 tracked points (< MIN_SCALE_SAMPLES), none with depth in this frame.
        let mut t = tracker(TrackerParams::default(), n, 5, Isometry3::identity());
        t.kf_depth_scale = 0.5;
        let mut kp = test_keypoint();
        kp.x = 319.5;
        kp.y = 239.5;
        t.current.features.keypoints = vec![kp; n];
        t.current.features.descriptors = (0..n).map(|j| Descriptor([j as u64, 1, 0, 0])).collect();
        t.current.depth[n - 1] = 4.0;
        let map = t.map.clone();
        let mut map = map.lock().unwrap();
        t.create_keyframe(&mut map);
        let p = t.current.map_points[n - 1]
            .and_then(|p| map.point(p))
            .unwrap();
        assert!((p.position.z - 2.0).abs() < 1e-9, "{}", p.position.z);
        assert_eq!(t.kf_depth_scale, 0.5);
    }

    /// The close limit: `close_depth` without a fraction; with one, that fraction of the median
    /// of the positive depths (missing depth, 0, is not counted), never above `close_depth`.
    #[test]
    fn close_limit_is_a_fraction_of_the_frames_median_depth() {
        let mut scratch = Vec::new();
        let depth = [5.0, 0.0, 1.0, 4.0, 0.0, 2.0, 3.0];
        assert_eq!(close_limit(&depth, 3.5, 0.0, &mut scratch), 3.5);
        assert_eq!(close_limit(&depth, 3.5, 0.5, &mut scratch), 1.5);
        assert_eq!(close_limit(&depth, 1.0, 0.5, &mut scratch), 1.0);
        assert_eq!(close_limit(&[0.0; 4], 3.5, 0.5, &mut scratch), 3.5);
        // Scale-free: the same view at 10x the depth has 10x the limit (below close_depth).
        let far: Vec<f32> = depth.iter().map(|z| z * 10.0).collect();
        assert_eq!(close_limit(&far, 100.0, 0.5, &mut scratch), 15.0);
    }

    /// Makes a keyframe of `t`'s current frame with `n` keypoints at the image centre, the
    /// first 5 tracked, the others untracked with depth from 3 m down to 1 m (farthest first in
    /// keypoint order, so the order of creation is by depth); returns the depths of the
    /// untracked keypoints that got a map point.
    fn depths_of_points_made(mut t: Tracker, n: usize) -> Vec<f32> {
        let mut kp = test_keypoint();
        kp.x = 319.5;
        kp.y = 239.5;
        t.current.features.keypoints = vec![kp; n];
        t.current.features.descriptors = (0..n).map(|j| Descriptor([j as u64, 1, 0, 0])).collect();
        for j in 5..n {
            t.current.depth[j] = 3.0 - 2.0 * (j - 5) as f32 / (n - 6) as f32;
        }
        let map = t.map.clone();
        let mut map = map.lock().unwrap();
        t.create_keyframe(&mut map);
        (5..n)
            .filter(|&j| t.current.map_points[j].is_some())
            .map(|j| t.current.depth[j])
            .collect()
    }

    /// A keyframe whose 395 untracked keypoints all have depth between 1 and 3 m (under
    /// `close_depth` 3.5): sensor depth makes a point for every one of them; predicted depth
    /// with `predicted_close_fraction` 0.5 (limit ≈ 1 m, half the median 2 m) only the
    /// [`MIN_NEW_DEPTH_POINTS`] closest, so no point comes from the far half of the view.
    #[test]
    fn predicted_depth_makes_points_only_from_the_close_part_of_the_view() {
        let n = 400;
        let made = |predicted: bool| {
            let params = TrackerParams {
                tracker: crate::TrackerConfig {
                    predicted_close_fraction: 0.5,
                    ..Default::default()
                },
                predicted_depth: predicted,
                ..Default::default()
            };
            let t = tracker(params, n, 5, Isometry3::identity());
            depths_of_points_made(t, n)
        };
        assert_eq!(made(false).len(), n - 5);
        let close = made(true);
        assert_eq!(close.len(), MIN_NEW_DEPTH_POINTS);
        let far = close.iter().copied().fold(0.0f32, f32::max);
        assert!(far < 1.6, "farthest point made from predicted depth: {far}");
    }

    /// The far/near disagreement of predicted depth with the map: a depth one scale away from
    /// the map (0.5 × the map depth, a network in its domain) gives 0, a compressed one
    /// (√ of the map depth, as FastDepth's metres on KITTI) gives a large value; too few
    /// tracked keypoints give none.
    #[test]
    fn band_disagreement_separates_a_scaled_from_a_warped_depth() {
        let n = 400;
        let mut t = tracker(TrackerParams::default(), n, n, Isometry3::identity());
        let map = t.map.clone();
        let mut map = map.lock().unwrap();
        let ids: Vec<crate::map::MapPointId> =
            t.current.map_points.iter().map(|p| p.unwrap()).collect();
        let z_of = |j: usize| 1.0 + 19.0 * j as f64 / n as f64; // 1..20 m
        for (j, &p) in ids.iter().enumerate() {
            map.point_mut(p).unwrap().position.z = z_of(j);
        }
        let mut pairs = Vec::new();
        for j in 0..n {
            t.current.depth[j] = (0.5 * z_of(j)) as f32;
        }
        let scaled = band_disagreement(&map, &t.current, &mut pairs).unwrap();
        assert!(scaled < 1e-6, "{scaled}");
        for j in 0..n {
            t.current.depth[j] = z_of(j).sqrt() as f32;
        }
        let warped = band_disagreement(&map, &t.current, &mut pairs).unwrap();
        assert!(warped > 0.3, "{warped}");
        for j in 2 * MIN_SCALE_SAMPLES - 1..n {
            t.current.depth[j] = 0.0;
        }
        assert_eq!(band_disagreement(&map, &t.current, &mut pairs), None);
    }

    /// The gate closes only on the median of at least 5 samples after the 4 warm-up ones
    /// above the tolerance: one outlier keyframe does not close it, a run of disagreeing
    /// keyframes does, and the warm-up keyframes (agreeing trivially) do not hold it open.
    #[test]
    fn disagreement_gate_needs_a_median_above_the_tolerance() {
        let mut s = Vec::new();
        let run = |tail: &[f32]| {
            let mut v = vec![0.01f32; WARMUP_SAMPLES];
            v.extend_from_slice(tail);
            v
        };
        assert!(!depth_disagrees(&run(&[0.5; 4]), 0.12, &mut s));
        assert!(depth_disagrees(&run(&[0.5; 5]), 0.12, &mut s));
        assert!(!depth_disagrees(&[0.5; 8], 0.12, &mut s));
        assert!(!depth_disagrees(
            &run(&[0.05, 0.06, 0.9, 0.04, 0.07]),
            0.12,
            &mut s
        ));
        assert!(depth_disagrees(
            &run(&[0.2, 0.06, 0.3, 0.15, 0.2]),
            0.12,
            &mut s
        ));
    }

    /// With the gate closed (predicted depth, 9 disagreeing keyframes recorded), a keyframe
    /// makes points only from the close part of its view, as `predicted_close_fraction` 0.5;
    /// with agreeing keyframes, with the gate off or with sensor depth it makes them all.
    #[test]
    fn disagreeing_predicted_depth_makes_points_only_from_the_close_part() {
        let n = 400;
        let made = |predicted: bool, tol: f32, history: f32| {
            let params = TrackerParams {
                tracker: crate::TrackerConfig {
                    predicted_depth_consistency: tol,
                    ..Default::default()
                },
                predicted_depth: predicted,
                ..Default::default()
            };
            // 5 tracked points: too few for a sample of this keyframe, so the history decides.
            let mut t = tracker(params, n, 5, Isometry3::identity());
            t.band_disagreement = vec![history; WARMUP_SAMPLES + MIN_DISAGREEMENT_SAMPLES];
            depths_of_points_made(t, n).len()
        };
        assert_eq!(made(true, 0.12, 0.3), MIN_NEW_DEPTH_POINTS);
        assert_eq!(made(true, 0.12, 0.05), n - 5);
        assert_eq!(made(true, 0.0, 0.3), n - 5);
        assert_eq!(made(false, 0.12, 0.3), n - 5);
    }

    /// The measured RMS motion: 400 points 2 m ahead, camera turned by 5°.
    #[test]
    fn rms_flow_of_a_turn() {
        let t = tracker(TrackerParams::default(), 400, 400, turned(5.0));
        let map = t.map.clone();
        let map = map.lock().unwrap();
        let f = rms_flow(&map, &t.current, &Isometry3::identity(), &t.cam);
        assert!((40.0..55.0).contains(&f), "{f}");
        let none = rms_flow(&map, &t.current, &t.current.pose_cw, &t.cam);
        assert!(none < 1e-9, "{none}");
    }
}
