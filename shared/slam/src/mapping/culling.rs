//! Map maintenance: recently triangulated points that are rarely found, and keyframes whose
//! points are almost all seen elsewhere at the same or a finer scale.

use super::MapperState;
use crate::map::{KeyFrameId, Map};
use crate::tracking::TrackerParams;

/// Culls recent triangulated points: found in < 25 % of the frames that predicted them, or
/// still seen by ≤ 2 keyframes two keyframes after creation. Points older than 3 keyframes
/// leave the list.
pub(crate) fn cull_recent_points(map: &mut Map, state: &mut MapperState, current: KeyFrameId) {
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
        if mp.found_ratio() < 0.25 || (age >= 2 && mp.observations.len() <= 2) {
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
            if z <= 0.0 || z > params.close_depth {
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
        if total > 0 && redundant as f32 > params.redundant_fraction * total as f32 {
            map.erase_keyframe(c);
        }
    }
}
