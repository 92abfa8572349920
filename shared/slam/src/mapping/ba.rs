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
    local.extend(new_kf.best_covisible(params.local_ba_keyframes));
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
    // The plain 2-D residual leaves the scale free: with a single fixed keyframe the window
    // could shrink or grow about it at no cost. Hold at least two keyframes (the oldest of the
    // window when the fixed set is too small) so the scale stays the one the depth gave.
    let mut order: Vec<usize> = (0..n_local).collect();
    order.sort_by_key(|&i| kf_ids[i]);
    for i in order {
        if kfs.iter().filter(|k| k.fixed).count() >= MIN_FIXED {
            break;
        }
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
