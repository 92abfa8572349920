//! Local BA around a new keyframe: window = the keyframe and its best covisible neighbours;
//! keyframes that see the window's points but are outside it are fixed (they anchor gauge and
//! scale). Runs on a copy outside the map lock.

use crate::map::{KeyFrameId, Map, MapPointId};
use crate::optim::local_ba::{local_bundle_adjust, BaKeyframe, BaObservation, LocalBaParams};
use crate::tracking::TrackerParams;
use nalgebra::{Vector2, Vector3};
use sol_geometry::PinholeCamera;
use std::collections::BTreeMap;
use std::sync::Mutex;

/// Keyframes held fixed at least (gauge: pose and scale).
const MIN_FIXED: usize = 2;
/// Fixed keyframes taken at most (those sharing the most window points).
const MAX_FIXED: usize = 20;

/// Smallest spread of the fixed keyframes' centres, as a fraction of the scene depth, that
/// counts as pinning the scale.
const MIN_FIXED_BASELINE: f64 = 0.03;

/// Largest distance between two fixed keyframe centres.
fn fixed_span(kfs: &[BaKeyframe], centers: &[Vector3<f64>]) -> f64 {
    let fixed: Vec<&Vector3<f64>> = kfs
        .iter()
        .zip(centers)
        .filter(|(k, _)| k.fixed)
        .map(|(_, c)| c)
        .collect();
    let mut span = 0.0f64;
    for (i, a) in fixed.iter().enumerate() {
        for b in &fixed[i + 1..] {
            span = span.max((*a - *b).norm());
        }
    }
    span
}

/// Median depth of a keyframe's map points in its camera (0 without points).
fn median_depth(m: &Map, kf: &crate::map::KeyFrame) -> f64 {
    let mut z: Vec<f64> = kf
        .map_points
        .iter()
        .flatten()
        .filter_map(|p| m.point(*p))
        .map(|p| (kf.pose_cw * nalgebra::Point3::from(p.position)).z)
        .collect();
    if z.is_empty() {
        return 0.0;
    }
    z.sort_by(|a, b| a.total_cmp(b));
    z[z.len() / 2]
}

/// A copied local-BA problem and the ids to write the result back to.
struct Window {
    kf_ids: Vec<KeyFrameId>,
    kfs: Vec<BaKeyframe>,
    point_ids: Vec<MapPointId>,
    points: Vec<Vector3<f64>>,
    obs: Vec<BaObservation>,
    obs_ids: Vec<(MapPointId, KeyFrameId)>,
}

/// Runs local BA around `kf` and applies the result (poses, points, outlier removal).
pub(crate) fn local_ba(
    map: &Mutex<Map>,
    cam: &PinholeCamera,
    params: &TrackerParams,
    kf: KeyFrameId,
) {
    let window = {
        let Ok(m) = map.lock() else {
            return;
        };
        build_window(&m, params, kf)
    };
    let Some(mut w) = window else {
        return;
    };
    let report = local_bundle_adjust(
        cam,
        &mut w.kfs,
        &mut w.points,
        &w.obs,
        &LocalBaParams::default(),
    );
    let Ok(mut m) = map.lock() else {
        return;
    };
    tracing::debug!(
        kf,
        fixed = w.kfs.iter().filter(|k| k.fixed).count(),
        keyframes = w.kfs.len(),
        points = w.points.len(),
        observations = w.obs.len(),
        initial_cost = report.initial_cost,
        final_cost = report.final_cost,
        outliers = report.outliers.len(),
        steps = report.accepted_steps,
        "local BA"
    );
    for (id, k) in w.kf_ids.iter().zip(&w.kfs) {
        if !k.fixed {
            if let Some(kf) = m.keyframe_mut(*id) {
                kf.pose_cw = k.pose_cw;
            }
        }
    }
    for (id, p) in w.point_ids.iter().zip(&w.points) {
        if let Some(mp) = m.point_mut(*id) {
            mp.position = *p;
        }
    }
    for &o in &report.outliers {
        let (p, k) = w.obs_ids[o];
        m.erase_observation(p, k, 1);
    }
    for id in &w.point_ids {
        m.update_point(*id);
    }
}

fn build_window(m: &Map, params: &TrackerParams, kf: KeyFrameId) -> Option<Window> {
    let new_kf = m.keyframe(kf)?;
    let mut local: Vec<KeyFrameId> = vec![kf];
    local.extend(new_kf.best_covisible(params.tracker.local_ba_keyframes));
    let mut point_ids: Vec<MapPointId> = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for &k in &local {
        for &p in m.keyframe(k)?.map_points.iter().flatten() {
            if m.point(p).is_some() && seen.insert(p) {
                point_ids.push(p);
            }
        }
    }
    let mut fixed_counts: BTreeMap<KeyFrameId, usize> = BTreeMap::new();
    for &p in &point_ids {
        for &k in m.point(p)?.observations.keys() {
            if !local.contains(&k) {
                *fixed_counts.entry(k).or_insert(0) += 1;
            }
        }
    }
    let mut fixed: Vec<(KeyFrameId, usize)> = fixed_counts.into_iter().collect();
    fixed.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    fixed.truncate(MAX_FIXED);
    let first_kf = m.keyframe_ids().next();
    let mut kf_ids = local.clone();
    kf_ids.extend(fixed.iter().map(|f| f.0));
    let n_local = local.len();
    let mut kfs: Vec<BaKeyframe> = Vec::with_capacity(kf_ids.len());
    for (i, &k) in kf_ids.iter().enumerate() {
        let is_fixed = i >= n_local || Some(k) == first_kf;
        kfs.push(BaKeyframe {
            pose_cw: m.keyframe(k)?.pose_cw,
            fixed: is_fixed,
        });
    }
    // The plain 2-D residual leaves the scale free: the fixed keyframes must pin it, which
    // they only do when their centres are apart (two fixed keyframes at the same place — the
    // first keyframes of a map often are — let the window shrink or grow at no cost). Fix the
    // oldest window keyframes until at least MIN_FIXED are fixed and their centres span
    // MIN_FIXED_BASELINE × the new keyframe's median depth; skip BA when nothing is left free.
    let centers: Vec<Vector3<f64>> = kf_ids
        .iter()
        .map(|&k| m.keyframe(k).map(|f| f.center()))
        .collect::<Option<_>>()?;
    let min_span = MIN_FIXED_BASELINE * median_depth(m, new_kf);
    let mut order: Vec<usize> = (0..n_local).collect();
    order.sort_by_key(|&i| kf_ids[i]);
    let mut order = order.into_iter();
    while kfs.iter().filter(|k| k.fixed).count() < MIN_FIXED
        || fixed_span(&kfs, &centers) < min_span
    {
        let Some(i) = order.next() else {
            break;
        };
        kfs[i].fixed = true;
    }
    if kfs.iter().all(|k| k.fixed) {
        return None;
    }
    let slot: BTreeMap<KeyFrameId, usize> =
        kf_ids.iter().enumerate().map(|(i, &k)| (k, i)).collect();
    let scale = m.scale_factor as f64;
    let mut obs = Vec::new();
    let mut obs_ids = Vec::new();
    let mut points = Vec::with_capacity(point_ids.len());
    for (pi, &p) in point_ids.iter().enumerate() {
        let mp = m.point(p)?;
        points.push(mp.position);
        for (&k, &idx) in &mp.observations {
            let (Some(&s), Some(kfr)) = (slot.get(&k), m.keyframe(k)) else {
                continue;
            };
            let Some(kp) = kfr.keypoints.get(idx) else {
                continue;
            };
            obs.push(BaObservation {
                keyframe: s,
                point: pi,
                pixel: Vector2::new(kp.x as f64, kp.y as f64),
                inv_sigma2: 1.0 / scale.powi(2 * kp.level as i32),
            });
            obs_ids.push((p, k));
        }
    }
    Some(Window {
        kf_ids,
        kfs,
        point_ids,
        points,
        obs,
        obs_ids,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{Descriptor, Keypoint};
    use crate::map::KeyFrame;
    use nalgebra::Isometry3;

    fn keyframe(seq: u64, n: usize, tx: f64) -> KeyFrame {
        let kp = |i: usize| Keypoint {
            x: 20.0 + (i % 30) as f32 * 20.0,
            y: 20.0 + (i / 30) as f32 * 20.0,
            level: 0,
            angle: 0.0,
            response: 1.0,
            size: 31.0,
        };
        KeyFrame {
            id: 0,
            frame_seq: seq,
            timestamp: seq as f64,
            pose_cw: Isometry3::translation(-tx, 0.0, 0.0),
            keypoints: (0..n).map(kp).collect(),
            descriptors: (0..n).map(|i| Descriptor([i as u64, 0, 0, 0])).collect(),
            depth: vec![2.0; n],
            map_points: vec![None; n],
            covisibility: BTreeMap::new(),
            parent: None,
        }
    }

    /// The first two keyframes of a map are often at the same place; fixing just those two
    /// would leave the scale free. The window must fix keyframes whose centres are apart.
    #[test]
    fn fixed_keyframes_span_a_baseline() {
        let n = 60;
        let mut m = Map::new(1.2, 8);
        let ids: Vec<KeyFrameId> = [0.0, 0.0005, 0.2, 0.3]
            .iter()
            .enumerate()
            .map(|(s, &tx)| m.add_keyframe(keyframe(s as u64, n, tx)))
            .collect();
        // The newest keyframe shares most points with keyframe 2, so keyframe 2 joins the
        // window and only the two co-located first keyframes are left to fix.
        for i in 0..n {
            let pw = Vector3::new(i as f64 * 0.01, 0.0, 2.0);
            let p = m.add_point(pw, ids[2], i);
            m.add_observation(p, ids[3], i);
            if i < 2 * n / 3 {
                m.add_observation(p, ids[0], i);
                m.add_observation(p, ids[1], i);
            }
        }
        for &k in &ids {
            m.update_connections(k);
        }
        let params = TrackerParams {
            tracker: crate::TrackerConfig {
                local_ba_keyframes: 1,
                ..Default::default()
            },
            ..Default::default()
        };
        let w = build_window(&m, &params, ids[3]).expect("a window");
        let centers: Vec<Vector3<f64>> = w
            .kf_ids
            .iter()
            .map(|&k| m.keyframe(k).unwrap().center())
            .collect();
        assert!(
            fixed_span(&w.kfs, &centers) >= MIN_FIXED_BASELINE * 2.0,
            "fixed keyframes {:?} do not pin the scale",
            w.kf_ids
                .iter()
                .zip(&w.kfs)
                .filter(|(_, k)| k.fixed)
                .map(|(i, _)| *i)
                .collect::<Vec<_>>()
        );
        let newest = w.kf_ids.iter().position(|&k| k == ids[3]).unwrap();
        assert!(!w.kfs[newest].fixed, "the new keyframe stays free");
    }
}
