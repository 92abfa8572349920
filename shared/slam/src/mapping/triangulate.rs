//! New map points by two-view triangulation between a new keyframe and its covisible
//! neighbours, for features that got no point from the depth map (missing depth, or beyond the
//! per-keyframe budget).
//!
//! Without a vocabulary, candidates are matched exhaustively but constrained: the neighbour's
//! feature must lie within χ²(1 dof, 95 %) of the epipolar line, the Hamming distance must be
//! ≤ `max_distance_low` and beat the second-best along the line by the brute-force ratio.

use super::MapperState;
use crate::features::hamming;
use crate::map::{KeyFrame, KeyFrameId, Map};
use crate::optim::CHI2_2D;
use crate::tracking::TrackerParams;
use nalgebra::{Matrix3, Point3, Vector3};
use sol_geometry::{se3::hat, PinholeCamera};

/// χ² of a 1-D residual at 95 % (distance to the epipolar line).
const CHI2_1D: f64 = 3.84;
/// Neighbours searched (ORB-SLAM RGB-D: 10).
const NEIGHBOURS: usize = 10;

/// Triangulates new points of `kf` with its best covisible neighbours.
pub(crate) fn create_new_points(
    map: &mut Map,
    cam: &PinholeCamera,
    params: &TrackerParams,
    state: &mut MapperState,
    kf: KeyFrameId,
) {
    let Some(k1) = map.keyframe(kf) else {
        return;
    };
    let neighbours = k1.best_covisible(NEIGHBOURS);
    let scale = map.scale_factor as f64;
    for nb in neighbours {
        let (Some(k1), Some(k2)) = (map.keyframe(kf), map.keyframe(nb)) else {
            continue;
        };
        let baseline = (k1.center() - k2.center()).norm();
        let median = median_depth(map, k2);
        if median <= 0.0 || baseline / median < 0.01 {
            continue;
        }
        let pairs = epipolar_matches(map, cam, params, k1, k2, scale);
        let mut created = Vec::new();
        for (i, j) in pairs {
            let (Some(k1), Some(k2)) = (map.keyframe(kf), map.keyframe(nb)) else {
                break;
            };
            if k1.map_points[i].is_some() || k2.map_points[j].is_some() {
                continue;
            }
            if let Some(pw) = triangulate(cam, k1, i, k2, j, scale) {
                created.push((pw, i, j));
            }
        }
        for (pw, i, j) in created {
            let p = map.add_point(pw, kf, i);
            map.add_observation(p, nb, j);
            map.update_point(p);
            state.recent.push((p, kf));
        }
    }
}

/// Median depth of a keyframe's map points in its camera (0 if it has none).
fn median_depth(map: &Map, kf: &KeyFrame) -> f64 {
    let mut z: Vec<f64> = kf
        .map_points
        .iter()
        .flatten()
        .filter_map(|p| map.point(*p))
        .map(|p| (kf.pose_cw * Point3::from(p.position)).z)
        .collect();
    if z.is_empty() {
        return 0.0;
    }
    z.sort_by(|a, b| a.total_cmp(b));
    z[z.len() / 2]
}

/// Pairs (feature of k1, feature of k2) without map points that agree with the epipolar
/// geometry and the descriptors.
fn epipolar_matches(
    _map: &Map,
    cam: &PinholeCamera,
    params: &TrackerParams,
    k1: &KeyFrame,
    k2: &KeyFrame,
    scale: f64,
) -> Vec<(usize, usize)> {
    // F21 maps a pixel of k1 to its epipolar line in k2.
    let t21 = k2.pose_cw * k1.pose_cw.inverse();
    let r = t21.rotation.to_rotation_matrix().into_inner();
    let e = hat(&t21.translation.vector) * r;
    let kinv = cam.k().try_inverse().unwrap_or_else(Matrix3::identity);
    let f21 = kinv.transpose() * e * kinv;
    let max_d = params.orb.matching.max_distance_low;
    let ratio = params.orb.matching.brute_force_ratio;
    let free2: Vec<usize> = (0..k2.keypoints.len())
        .filter(|&j| k2.map_points[j].is_none())
        .collect();
    let mut owner: Vec<Option<(usize, u32)>> = vec![None; k2.keypoints.len()];
    for i in 0..k1.keypoints.len() {
        if k1.map_points[i].is_some() {
            continue;
        }
        let a = &k1.keypoints[i];
        let l = f21 * Vector3::new(a.x as f64, a.y as f64, 1.0);
        let norm2 = l.x * l.x + l.y * l.y;
        if norm2 <= 0.0 {
            continue;
        }
        let (mut b1, mut b2, mut bj) = (u32::MAX, u32::MAX, usize::MAX);
        for &j in &free2 {
            let b = &k2.keypoints[j];
            if (b.level as i32 - a.level as i32).abs() > 1 {
                continue;
            }
            let num = l.x * b.x as f64 + l.y * b.y as f64 + l.z;
            let s2 = scale.powi(2 * b.level as i32);
            if num * num / norm2 >= CHI2_1D * s2 {
                continue;
            }
            let d = hamming(&k1.descriptors[i], &k2.descriptors[j]);
            if d < b1 {
                b2 = b1;
                b1 = d;
                bj = j;
            } else if d < b2 {
                b2 = d;
            }
        }
        if bj == usize::MAX || b1 > max_d || (b2 != u32::MAX && b1 as f32 > ratio * b2 as f32) {
            continue;
        }
        match owner[bj] {
            Some((_, d)) if d <= b1 => {}
            _ => owner[bj] = Some((i, b1)),
        }
    }
    let mut out: Vec<(usize, usize)> = owner
        .iter()
        .enumerate()
        .filter_map(|(j, o)| o.map(|(i, _)| (i, j)))
        .collect();
    out.sort_unstable();
    out
}

/// Midpoint triangulation with parallax, depth, reprojection and scale-consistency checks.
fn triangulate(
    cam: &PinholeCamera,
    k1: &KeyFrame,
    i: usize,
    k2: &KeyFrame,
    j: usize,
    scale: f64,
) -> Option<Vector3<f64>> {
    let (a, b) = (&k1.keypoints[i], &k2.keypoints[j]);
    let (c1, c2) = (k1.center(), k2.center());
    let d1 = k1.pose_cw.rotation.inverse() * cam.ray(a.x as f64, a.y as f64).normalize();
    let d2 = k2.pose_cw.rotation.inverse() * cam.ray(b.x as f64, b.y as f64).normalize();
    let cos_parallax = d1.dot(&d2);
    if !(0.0..=0.9998).contains(&cos_parallax) {
        return None;
    }
    // Closest points of the two rays c1 + s·d1, c2 + t·d2.
    let w0 = c1 - c2;
    let (bb, d, e) = (d1.dot(&d2), d1.dot(&w0), d2.dot(&w0));
    let den = 1.0 - bb * bb;
    if den.abs() < 1e-12 {
        return None;
    }
    let s = (bb * e - d) / den;
    let t = (e - bb * d) / den;
    if s <= 0.0 || t <= 0.0 {
        return None;
    }
    let pw = 0.5 * ((c1 + s * d1) + (c2 + t * d2));
    for (kf, kp) in [(k1, a), (k2, b)] {
        let pc = kf.pose_cw * Point3::from(pw);
        if pc.z <= 0.0 {
            return None;
        }
        let uv = cam.project(&pc)?;
        let err2 = (uv.x - kp.x as f64).powi(2) + (uv.y - kp.y as f64).powi(2);
        if err2 > CHI2_2D * scale.powi(2 * kp.level as i32) {
            return None;
        }
    }
    // Scale consistency: distance ratio vs. pyramid level ratio.
    let (dist1, dist2) = ((pw - c1).norm(), (pw - c2).norm());
    if dist1 <= 0.0 || dist2 <= 0.0 {
        return None;
    }
    let ratio_dist = dist2 / dist1;
    let ratio_oct = scale.powi(a.level as i32 - b.level as i32);
    let factor = 1.5 * scale;
    if ratio_dist * factor < ratio_oct || ratio_dist > ratio_oct * factor {
        return None;
    }
    Some(pw)
}
