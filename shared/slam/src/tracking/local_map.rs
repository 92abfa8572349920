//! Tracking the local map: keyframes sharing points with the frame plus their covisible
//! neighbours, their points projected into the frame, a second pose optimisation.

use super::Tracker;
use crate::features::{match_by_projection, ProjectionQuery, ProjectionSearch};
use crate::map::Map;
use nalgebra::Point3;

/// Covisible neighbours added per local keyframe (ORB-SLAM: 10).
const NEIGHBOURS_PER_KEYFRAME: usize = 10;

/// How many local points ahead the frustum test prefetches (the local map holds ~25k points on
/// 7-Scenes, scattered over the map's storage: without it the loop waits on memory).
const PREFETCH_AHEAD: usize = 8;

impl Tracker {
    /// Builds the local map, matches its points into the frame, re-optimises the pose, and
    /// updates the points' visible/found counters. Returns the inliers.
    pub(crate) fn track_local_map(&mut self, map: &mut Map) -> usize {
        self.update_local_keyframes(map);
        self.update_local_points(map);
        self.search_local_points(map);
        let inliers = self.optimize_current_pose(map);
        for mp in self.current.map_points.iter().flatten() {
            if let Some(p) = map.point_mut(*mp) {
                p.found += 1;
            }
        }
        inliers
    }

    /// Keyframes observing the frame's points, their best covisible neighbours and the
    /// reference keyframe (the one sharing the most points). Counts per keyframe id in a
    /// reused table (no per-frame map or vector allocation).
    fn update_local_keyframes(&mut self, map: &Map) {
        let counts = &mut self.kf_counts;
        let order = &mut self.kf_order;
        order.clear();
        for mp in self.current.map_points.iter().flatten() {
            if let Some(p) = map.point(*mp) {
                for &kf in p.observations.keys() {
                    if kf >= counts.len() {
                        counts.resize(kf + 1, 0);
                    }
                    if counts[kf] == 0 {
                        order.push((kf, 0));
                    }
                    counts[kf] += 1;
                }
            }
        }
        for e in order.iter_mut() {
            e.1 = counts[e.0];
            counts[e.0] = 0;
        }
        // Most shared points first, then the newer keyframe: a total order (ids are unique).
        order.sort_by(|a, b| b.1.cmp(&a.1).then(b.0.cmp(&a.0)));
        self.local_kfs.clear();
        if let Some(&(best, _)) = order.first() {
            self.reference_kf = Some(best);
        }
        let limit = self.params.tracker.local_map_keyframes;
        self.local_kfs
            .extend(order.iter().take(limit).map(|&(kf, _)| kf));
        let first = self.local_kfs.len();
        for i in 0..first {
            if self.local_kfs.len() >= limit {
                break;
            }
            if let Some(k) = map.keyframe(self.local_kfs[i]) {
                k.best_covisible_into(NEIGHBOURS_PER_KEYFRAME, &mut self.kf_neighbours);
                for &(n, _) in &self.kf_neighbours {
                    if !self.local_kfs.contains(&n) && self.local_kfs.len() < limit {
                        self.local_kfs.push(n);
                    }
                }
            }
        }
    }

    /// Map point ids of the local keyframes, each once (possibly of points removed since).
    fn update_local_points(&mut self, map: &Map) {
        let stamp = 2 * self.current.seq + 1;
        self.local_points.clear();
        for &kf in &self.local_kfs {
            let Some(k) = map.keyframe(kf) else {
                continue;
            };
            for &p in k.map_points.iter().flatten() {
                if p >= self.point_stamp.len() {
                    self.point_stamp.resize(p + 1, 0);
                }
                // Whether the point still exists is checked once, by the frustum test of
                // `search_local_points` (which reads the point anyway): one memory access per
                // point instead of two.
                if self.point_stamp[p] != stamp {
                    self.point_stamp[p] = stamp;
                    self.local_points.push(p);
                }
            }
        }
    }

    /// Projects local points not yet matched; keeps those inside the frustum (image, distance
    /// range, viewing angle < 60°) and matches them with a level-scaled radius.
    fn search_local_points(&mut self, map: &mut Map) {
        let already = 2 * self.current.seq + 2;
        for mp in self.current.map_points.iter().flatten() {
            if *mp < self.point_stamp.len() {
                self.point_stamp[*mp] = already;
            }
            if let Some(p) = map.point_mut(*mp) {
                p.visible += 1;
            }
        }
        self.queries.clear();
        self.query_kp.clear();
        let pose = self.current.pose_cw;
        let center = pose.inverse_transform_point(&Point3::origin()).coords;
        let (sf, nl) = (map.scale_factor, map.n_levels);
        for (i, &p) in self.local_points.iter().enumerate() {
            if let Some(&ahead) = self.local_points.get(i + PREFETCH_AHEAD) {
                map.prefetch_point(ahead);
            }
            if self.point_stamp.get(p) == Some(&already) {
                continue;
            }
            let Some(point) = map.point_mut(p) else {
                continue;
            };
            let pc = pose.rotation * point.position + pose.translation.vector;
            if pc.z <= 0.0 {
                continue;
            }
            let Some(uv) = self.cam.project(&pc.into()) else {
                continue;
            };
            if !self.lens.bounds().contains(&uv) {
                continue;
            }
            let dir = point.position - center;
            let dist = dir.norm();
            if dist < 0.8 * point.min_distance || dist > 1.2 * point.max_distance {
                continue;
            }
            let view_cos = dir.dot(&point.normal) / dist.max(1e-12);
            if view_cos < 0.5 {
                continue;
            }
            point.visible += 1;
            let level = point.predict_level(dist, sf, nl);
            let r = if view_cos > 0.998 { 2.5 } else { 4.0 };
            self.queries.push(ProjectionQuery {
                x: uv.x as f32,
                y: uv.y as f32,
                level,
                radius: r * self.params.tracker.local_map_radius,
                descriptor: point.descriptor,
                angle: None,
            });
            self.query_kp.push(p);
        }
        let search = ProjectionSearch::from_params(&self.params.orb.matching);
        match_by_projection(
            &self.queries,
            &self.current.features,
            &self.current.grid,
            &self.scale_factors,
            &search,
            &mut self.scratch,
            &mut self.matches,
        );
        for (q, m) in self.matches.iter().enumerate() {
            if let Some(f) = m {
                let f = *f as usize;
                if self.current.map_points[f].is_none() {
                    self.current.map_points[f] = Some(self.query_kp[q]);
                    self.current.outlier[f] = false;
                }
            }
        }
    }
}
