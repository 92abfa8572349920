//! Map maintenance: recently triangulated points that are rarely found, and keyframes whose
//! points are almost all seen elsewhere at the same or a finer scale.

use super::MapperState;
use crate::map::{KeyFrameId, Map};
use crate::tracking::TrackerParams;

/// Weighted observation count above which a recent point survives its second keyframe
/// (ORB-SLAM3 `MapPointCulling`, not monocular: `nThObs = 3`).
const RECENT_MIN_OBSERVATIONS: usize = 3;

/// ORB-SLAM's observation count of a point: an observation by a keypoint with depth (an RGB-D
/// or stereo measurement) counts 2, one without counts 1.
fn weighted_observations(map: &Map, p: &crate::map::MapPoint) -> usize {
    p.observations
        .iter()
        .map(|(&kf, &i)| {
            let with_depth = map
                .keyframe(kf)
                .and_then(|k| k.depth.get(i))
                .is_some_and(|&z| z > 0.0);
            if with_depth {
                2
            } else {
                1
            }
        })
        .sum()
}

/// Adds the points keyframe `kf` created itself (from depth at keyframe creation) to the
/// recent points, as ORB-SLAM3's `ProcessNewKeyFrame` does for the tracker's RGB-D points:
/// without it a depth point no other keyframe ever matches stays in the map for good.
pub(crate) fn add_keyframe_points(map: &Map, state: &mut MapperState, kf: KeyFrameId) {
    let Some(k) = map.keyframe(kf) else {
        return;
    };
    for &p in k.map_points.iter().flatten() {
        if map.point(p).is_some_and(|mp| mp.first_kf == kf) {
            state.recent.push((p, kf));
        }
    }
}

/// Culls recent points: found in < 25 % of the frames that predicted them, or, two keyframes
/// after creation, with a weighted observation count ≤ 3 ([`weighted_observations`], ORB-SLAM3
/// RGB-D; `orb_rgbd_rule`, set with `cull_new_depth_points`) or seen by ≤ 2 keyframes (the
/// rule before, for triangulated points only). Points older than 3 keyframes leave the list.
pub(crate) fn cull_recent_points(
    map: &mut Map,
    state: &mut MapperState,
    current: KeyFrameId,
    orb_rgbd_rule: bool,
) {
    let mut keep = Vec::with_capacity(state.recent.len());
    let kf_age = |created: KeyFrameId, map: &Map| {
        map.keyframe_ids()
            .filter(|&k| k > created && k <= current)
            .count()
    };
    for &(p, created) in &state.recent {
        let Some(mp) = map.point(p) else {
            continue;
        };
        let age = kf_age(created, map);
        let few = if orb_rgbd_rule {
            weighted_observations(map, mp) <= RECENT_MIN_OBSERVATIONS
        } else {
            mp.observations.len() <= 2
        };
        if mp.found_ratio() < 0.25 || (age >= 2 && few) {
            map.erase_point(p);
        } else if age < 3 {
            keep.push((p, created));
        }
    }
    state.recent = keep;
}

/// Erases covisible keyframes of `kf` whose close points (with depth) are ≥ `redundant_fraction`
/// observed by at least 3 other keyframes at the same or a finer level. The first keyframe of
/// the map and `kf` itself are never culled.
pub(crate) fn cull_keyframes(map: &mut Map, params: &TrackerParams, kf: KeyFrameId) {
    let Some(k) = map.keyframe(kf) else {
        return;
    };
    let first = map.keyframe_ids().next();
    let candidates = k.best_covisible(usize::MAX);
    for c in candidates {
        if Some(c) == first || c == kf {
            continue;
        }
        let Some(ck) = map.keyframe(c) else {
            continue;
        };
        let (mut total, mut redundant) = (0usize, 0usize);
        for (i, mp) in ck.map_points.iter().enumerate() {
            let Some(p) = mp.and_then(|p| map.point(p)) else {
                continue;
            };
            let z = ck.depth.get(i).copied().unwrap_or(0.0);
            if z <= 0.0 || z > params.tracker.close_depth {
                continue;
            }
            total += 1;
            if p.observations.len() <= 3 {
                continue;
            }
            let level = ck.keypoints[i].level;
            let others = p
                .observations
                .iter()
                .filter(|(&o, &oi)| {
                    o != c
                        && map
                            .keyframe(o)
                            .and_then(|ok| ok.keypoints.get(oi))
                            .is_some_and(|kp| kp.level <= level + 1)
                })
                .count();
            if others >= 3 {
                redundant += 1;
            }
        }
        if total > 0 && redundant as f32 > params.tracker.redundant_fraction * total as f32 {
            map.erase_keyframe(c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{Descriptor, Keypoint};
    use crate::map::KeyFrame;
    use nalgebra::{Isometry3, Vector3};
    use std::collections::BTreeMap;

    fn keyframe(seq: u64, n: usize, with_depth: bool) -> KeyFrame {
        let kp = Keypoint {
            x: 10.0,
            y: 10.0,
            level: 0,
            angle: 0.0,
            response: 1.0,
            size: 31.0,
        };
        KeyFrame {
            id: 0,
            frame_seq: seq,
            timestamp: seq as f64,
            pose_cw: Isometry3::translation(-0.1 * seq as f64, 0.0, 0.0),
            keypoints: vec![kp; n],
            descriptors: (0..n).map(|i| Descriptor([i as u64, 0, 0, 0])).collect(),
            depth: vec![if with_depth { 2.0 } else { 0.0 }; n],
            map_points: vec![None; n],
            covisibility: BTreeMap::new(),
            parent: None,
        }
    }

    /// Keyframe 0 creates three points from depth: one never seen again, one seen by a later
    /// keyframe with depth (weighted count 4), one seen by a later keyframe without depth
    /// (count 3). Two keyframes later only the one with a second depth observation is left.
    #[test]
    fn depth_points_no_other_keyframe_measures_with_depth_are_culled() {
        let mut map = Map::new(1.2, 8);
        let mut state = MapperState::default();
        let k0 = map.add_keyframe(keyframe(0, 3, true));
        let pts: Vec<_> = (0..3)
            .map(|i| map.add_point(Vector3::new(0.1 * i as f64, 0.0, 2.0), k0, i))
            .collect();
        add_keyframe_points(&map, &mut state, k0);
        cull_recent_points(&mut map, &mut state, k0, true);
        assert_eq!(state.recent.len(), 3);
        let k1 = map.add_keyframe(keyframe(1, 3, true));
        map.add_observation(pts[1], k1, 1);
        let k2 = map.add_keyframe(keyframe(2, 3, false));
        map.add_observation(pts[2], k2, 2);
        for k in [k1, k2] {
            add_keyframe_points(&map, &mut state, k);
            cull_recent_points(&mut map, &mut state, k, true);
        }
        assert!(map.point(pts[0]).is_none());
        assert!(map.point(pts[1]).is_some());
        assert!(map.point(pts[2]).is_none());
        assert_eq!(map.keyframe(k2).unwrap().map_points[2], None);
    }
}
