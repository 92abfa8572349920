//! Fusing duplicate map points (ORB-SLAM3's `LocalMapping::SearchInNeighbors` with
//! `ORBmatcher::Fuse`).
//!
//! Every keyframe creates points from depth for its unmatched keypoints and triangulation adds
//! more, so the same landmark ends up as several points, each seen by few keyframes: the local
//! map grows, the tracker matches one of the copies, BA ties fewer keyframes together. After
//! triangulation the new keyframe's points are projected into its first- and second-order
//! covisible keyframes and theirs into it. A projection that lands near a keypoint with a
//! close descriptor is the same landmark: if that keypoint already has a point, the one with
//! more observations survives and takes over the other's observations
//! ([`Map::replace_point`]); otherwise the keypoint becomes an observation of the point. Then
//! the keyframe's points get their descriptor, normal and distance range again and the
//! covisibility of every keyframe whose associations changed is recomputed.

use crate::features::{hamming, FeatureGrid};
use crate::map::{KeyFrameId, Map, MapPointId};
use nalgebra::{Point3, Vector3};
use sol_geometry::PinholeCamera;

/// First-order neighbours fused with (ORB-SLAM3, not monocular: 10).
const FIRST_NEIGHBOURS: usize = 10;
/// Second-order neighbours taken per first-order one (ORB-SLAM3: 20).
const SECOND_NEIGHBOURS: usize = 20;
/// Search radius in pixels at level 0, scaled by the predicted level (ORB-SLAM3 `Fuse`'s
/// default `th = 3`).
const RADIUS_PX: f32 = 3.0;
/// χ²(2 dof, 95 %) bound on the reprojection error, in units of the keypoint's level sigma²
/// (ORB-SLAM3 `Fuse`: 5.99 for a keypoint without a stereo coordinate).
const CHI2_2D: f32 = 5.99;
/// Share of the image added on each side of the search grid: undistorted keypoints of a
/// barrel lens lie outside the image rectangle.
const GRID_MARGIN: f32 = 0.25;

/// What one fusion pass did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FuseCounts {
    /// Keyframes fused with (first- and second-order neighbours).
    pub targets: usize,
    /// Points merged into another one.
    pub replaced: usize,
    /// New observations of an existing point by a keypoint that had none.
    pub added: usize,
}

/// Buffers reused from keyframe to keyframe.
#[derive(Debug, Default)]
pub(crate) struct FuseScratch {
    grid: Option<FeatureGrid>,
    targets: Vec<KeyFrameId>,
    neighbours: Vec<(KeyFrameId, usize)>,
    points: Vec<MapPointId>,
    /// Per map point id: the keyframe id + 1 that last took it as a fusion candidate.
    candidate_for: Vec<usize>,
    touched: Vec<KeyFrameId>,
}

/// Fuses keyframe `kf`'s points with those of its first- and second-order covisible
/// keyframes. `max_distance` is the largest Hamming distance of a fusion (ORB-SLAM: `TH_LOW`,
/// `orb.matching.max_distance_low`); `cell_px` the grid cell of the keypoint search.
pub(crate) fn search_in_neighbours(
    map: &mut Map,
    cam: &PinholeCamera,
    max_distance: u32,
    cell_px: f32,
    kf: KeyFrameId,
    s: &mut FuseScratch,
) -> FuseCounts {
    let mut counts = FuseCounts::default();
    s.touched.clear();
    collect_targets(map, kf, s);
    counts.targets = s.targets.len();
    if s.targets.is_empty() {
        return counts;
    }
    let grid = s.grid.get_or_insert_with(|| {
        let (w, h) = (cam.width as f32, cam.height as f32);
        FeatureGrid::with_bounds(
            (-GRID_MARGIN * w, -GRID_MARGIN * h),
            ((1.0 + GRID_MARGIN) * w, (1.0 + GRID_MARGIN) * h),
            cell_px,
        )
    });
    // The new keyframe's points into each target.
    s.points.clear();
    if let Some(k) = map.keyframe(kf) {
        s.points.extend(k.map_points.iter().flatten());
    }
    for &t in &s.targets {
        fuse(
            map,
            cam,
            max_distance,
            t,
            &s.points,
            grid,
            &mut counts,
            &mut s.touched,
        );
    }
    // The targets' points into the new keyframe, each once.
    s.points.clear();
    let stamp = kf + 1;
    for &t in &s.targets {
        let Some(k) = map.keyframe(t) else {
            continue;
        };
        for &p in k.map_points.iter().flatten() {
            if p >= s.candidate_for.len() {
                s.candidate_for.resize(p + 1, 0);
            }
            if s.candidate_for[p] != stamp {
                s.candidate_for[p] = stamp;
                s.points.push(p);
            }
        }
    }
    fuse(
        map,
        cam,
        max_distance,
        kf,
        &s.points,
        grid,
        &mut counts,
        &mut s.touched,
    );
    // Descriptor, normal and distance range of the keyframe's points, then the graph.
    s.points.clear();
    if let Some(k) = map.keyframe(kf) {
        s.points.extend(k.map_points.iter().flatten());
    }
    for &p in &s.points {
        map.update_point(p);
    }
    s.touched.push(kf);
    s.touched.sort_unstable();
    s.touched.dedup();
    for &k in &s.touched {
        map.update_connections(k);
    }
    counts
}

/// The best covisible keyframes of `kf` and, for each, its own best covisible ones, each once
/// and without `kf`, in that order.
fn collect_targets(map: &Map, kf: KeyFrameId, s: &mut FuseScratch) {
    s.targets.clear();
    let Some(k) = map.keyframe(kf) else {
        return;
    };
    k.best_covisible_into(FIRST_NEIGHBOURS, &mut s.neighbours);
    s.targets.extend(s.neighbours.iter().map(|&(n, _)| n));
    let first = s.targets.len();
    for i in 0..first {
        let Some(n) = map.keyframe(s.targets[i]) else {
            continue;
        };
        n.best_covisible_into(SECOND_NEIGHBOURS, &mut s.neighbours);
        for &(m, _) in &s.neighbours {
            if m != kf && !s.targets.contains(&m) {
                s.targets.push(m);
            }
        }
    }
}

/// ORB-SLAM3's `ORBmatcher::Fuse(pKF, vpMapPoints, th)`: projects `points` into keyframe
/// `target` and merges each with the keypoint it matches.
#[allow(clippy::too_many_arguments)]
fn fuse(
    map: &mut Map,
    cam: &PinholeCamera,
    max_distance: u32,
    target: KeyFrameId,
    points: &[MapPointId],
    grid: &mut FeatureGrid,
    counts: &mut FuseCounts,
    touched: &mut Vec<KeyFrameId>,
) {
    let Some(k) = map.keyframe(target) else {
        return;
    };
    grid.rebuild(&k.keypoints);
    let (sf, nl) = (map.scale_factor, map.n_levels);
    for &p in points {
        let Some((idx, existing)) = best_keypoint(map, cam, max_distance, target, p, grid, sf, nl)
        else {
            continue;
        };
        match existing {
            Some(q) => {
                let (obs_p, obs_q) = (observations(map, p), observations(map, q));
                let changed = if obs_q > obs_p {
                    map.replace_point(p, q)
                } else {
                    map.replace_point(q, p)
                };
                touched.extend(changed);
                counts.replaced += 1;
            }
            None => {
                map.add_observation(p, target, idx);
                touched.push(target);
                counts.added += 1;
            }
        }
    }
}

fn observations(map: &Map, p: MapPointId) -> usize {
    map.point(p).map_or(0, |mp| mp.observations.len())
}

/// The keypoint of `target` that point `p` matches (inside the predicted scale range, within
/// the χ² reprojection bound, the smallest Hamming distance ≤ `max_distance`, the lowest index
/// among equals) and the live point it already has, if any. `None` when `p` is gone, already
/// observed by `target`, outside its view (behind, out of the scale range, > 60° off its mean
/// viewing direction) or matches nothing.
#[allow(clippy::too_many_arguments)]
fn best_keypoint(
    map: &Map,
    cam: &PinholeCamera,
    max_distance: u32,
    target: KeyFrameId,
    p: MapPointId,
    grid: &FeatureGrid,
    scale_factor: f32,
    n_levels: usize,
) -> Option<(usize, Option<MapPointId>)> {
    let mp = map.point(p)?;
    let k = map.keyframe(target)?;
    if mp.observations.contains_key(&target) {
        return None;
    }
    let pc = k.pose_cw * Point3::from(mp.position);
    let uv = cam.project(&pc)?;
    let po: Vector3<f64> = mp.position - k.center();
    let dist = po.norm();
    if dist < 0.8 * mp.min_distance || dist > 1.2 * mp.max_distance {
        return None;
    }
    if po.dot(&mp.normal) < 0.5 * dist {
        return None;
    }
    let level = mp.predict_level(dist, scale_factor, n_levels);
    let scale = scale_factor.max(1.0).powi(level as i32);
    let (u, v) = (uv.x as f32, uv.y as f32);
    let mut best: Option<(u32, usize)> = None;
    grid.for_each_in_area(
        u,
        v,
        RADIUS_PX * scale,
        level.saturating_sub(1),
        level,
        |i| {
            let i = i as usize;
            let (Some(kp), Some(d)) = (k.keypoints.get(i), k.descriptors.get(i)) else {
                return;
            };
            let inv_sigma2 = scale_factor.max(1.0).powi(-2 * kp.level as i32);
            let e2 = (u - kp.x).powi(2) + (v - kp.y).powi(2);
            if e2 * inv_sigma2 > CHI2_2D {
                return;
            }
            let dist = hamming(&mp.descriptor, d);
            if best.is_none_or(|(bd, bi)| dist < bd || (dist == bd && i < bi)) {
                best = Some((dist, i));
            }
        },
    );
    let (_, idx) = best.filter(|&(d, _)| d <= max_distance)?;
    let existing = k
        .map_points
        .get(idx)
        .copied()
        .flatten()
        .filter(|&q| map.point(q).is_some());
    Some((idx, existing))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{Descriptor, Keypoint};
    use crate::map::KeyFrame;
    use nalgebra::Isometry3;
    use std::collections::BTreeMap;

    fn cam() -> PinholeCamera {
        PinholeCamera::new(525.0, 525.0, 319.5, 239.5, 640, 480).unwrap()
    }

    /// 256 random bits per landmark (two random descriptors differ in ~128 bits).
    fn descriptor(seed: u64) -> Descriptor {
        let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15).wrapping_add(1);
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        Descriptor([next(), next(), next(), next()])
    }

    /// Landmarks on a 10 × 6 grid 2 m in front of the origin.
    fn landmarks() -> Vec<Vector3<f64>> {
        (0..60)
            .map(|i| {
                let (c, r) = ((i % 10) as f64, (i / 10) as f64);
                Vector3::new(-0.9 + 0.2 * c, -0.5 + 0.2 * r, 2.0 + 0.05 * (i % 3) as f64)
            })
            .collect()
    }

    /// A keyframe at camera centre `(tx, 0, 0)` with one level-0 keypoint per landmark (its
    /// exact projection) and the landmark's descriptor.
    fn keyframe(seq: u64, tx: f64, lm: &[Vector3<f64>]) -> KeyFrame {
        let pose_cw = Isometry3::translation(-tx, 0.0, 0.0);
        let c = cam();
        let keypoints = lm
            .iter()
            .map(|p| {
                let uv = c.project(&(pose_cw * Point3::from(*p))).unwrap();
                Keypoint {
                    x: uv.x as f32,
                    y: uv.y as f32,
                    level: 0,
                    angle: 0.0,
                    response: 1.0,
                    size: 31.0,
                }
            })
            .collect();
        KeyFrame {
            id: 0,
            frame_seq: seq,
            timestamp: seq as f64,
            pose_cw,
            keypoints,
            descriptors: (0..lm.len()).map(|i| descriptor(i as u64)).collect(),
            depth: lm.iter().map(|p| p.z as f32).collect(),
            map_points: vec![None; lm.len()],
            covisibility: BTreeMap::new(),
            parent: None,
        }
    }

    /// Two keyframes see 60 landmarks; 20 are shared through one point each (what tracking
    /// gives), the other 40 have a point of their own in each keyframe (what new points from
    /// depth give): 100 points. Fusion from the new keyframe merges the 40 pairs: 60 points,
    /// each seen by both keyframes, the replaced ones gone from every keyframe and followed
    /// by `follow_replaced`, the covisibility weight 20 → 60.
    #[test]
    fn duplicates_of_one_landmark_become_one_point_with_both_observations() {
        let lm = landmarks();
        let mut map = Map::new(1.2, 8);
        let a = map.add_keyframe(keyframe(0, 0.0, &lm));
        let b = map.add_keyframe(keyframe(5, 0.1, &lm));
        let mut old_in_a = Vec::new();
        for (i, p) in lm.iter().enumerate() {
            let pa = map.add_point(*p, a, i);
            if i < 20 {
                map.add_observation(pa, b, i);
                map.update_point(pa);
            } else {
                old_in_a.push(pa);
                map.add_point(*p, b, i);
            }
        }
        map.update_connections(a);
        map.update_connections(b);
        assert_eq!(map.n_points(), 100);
        assert_eq!(map.keyframe(b).unwrap().covisibility.get(&a), Some(&20));
        let mut held: Vec<Option<MapPointId>> = map.keyframe(a).unwrap().map_points.clone();

        let mut s = FuseScratch::default();
        let counts = search_in_neighbours(&mut map, &cam(), 50, 20.0, b, &mut s);

        assert_eq!(counts.targets, 1);
        assert_eq!(counts.replaced, 40);
        assert_eq!(map.n_points(), 60);
        assert_eq!(map.n_replaced(), 40);
        for (i, (sa, sb)) in map
            .keyframe(a)
            .unwrap()
            .map_points
            .iter()
            .zip(&map.keyframe(b).unwrap().map_points)
            .enumerate()
        {
            let (pa, pb) = (sa.unwrap(), sb.unwrap());
            assert_eq!(pa, pb, "landmark {i}: one point in both keyframes");
            let obs = &map.point(pa).unwrap().observations;
            assert_eq!(obs.get(&a), Some(&i));
            assert_eq!(obs.get(&b), Some(&i));
        }
        for k in [a, b] {
            let kf = map.keyframe(k).unwrap();
            assert!(kf
                .map_points
                .iter()
                .flatten()
                .all(|&p| map.point(p).is_some()));
        }
        assert_eq!(map.keyframe(a).unwrap().covisibility.get(&b), Some(&60));
        assert_eq!(map.keyframe(b).unwrap().covisibility.get(&a), Some(&60));
        // A frame that matched the replaced points now holds the survivors.
        // On a tie of observation counts the keypoint's point gives way (ORB-SLAM3): the
        // keyframe-a copies were replaced by b's.
        assert!(old_in_a.iter().all(|&p| map.point(p).is_none()));
        assert_eq!(map.follow_replaced(&mut held), 40);
        assert_eq!(held, map.keyframe(a).unwrap().map_points);
        // A second pass finds nothing left to fuse.
        let again = search_in_neighbours(&mut map, &cam(), 50, 20.0, b, &mut s);
        assert_eq!((again.replaced, again.added), (0, 0));
        assert_eq!(map.n_points(), 60);
    }

    /// A keypoint without a point that matches a projected point becomes its observation; a
    /// point whose projection lands on a keypoint with a far descriptor is left alone.
    #[test]
    fn an_unassociated_match_becomes_an_observation_and_a_far_descriptor_is_not_fused() {
        let lm = landmarks();
        let mut map = Map::new(1.2, 8);
        let a = map.add_keyframe(keyframe(0, 0.0, &lm));
        let mut kb = keyframe(5, 0.1, &lm);
        kb.descriptors[59] = descriptor(1000); // another landmark's look
        let b = map.add_keyframe(kb);
        for (i, p) in lm.iter().enumerate() {
            let pa = map.add_point(*p, a, i);
            if i < 20 {
                map.add_observation(pa, b, i);
                map.update_point(pa);
            }
        }
        map.update_connections(a);
        map.update_connections(b);
        let mut s = FuseScratch::default();
        let counts = search_in_neighbours(&mut map, &cam(), 50, 20.0, b, &mut s);
        assert_eq!((counts.replaced, counts.added), (0, 39));
        let kb = map.keyframe(b).unwrap();
        assert!(kb.map_points[..59].iter().all(Option::is_some));
        assert_eq!(kb.map_points[59], None);
        assert_eq!(map.n_points(), 60);
        assert_eq!(kb.covisibility.get(&a), Some(&59));
    }
}
