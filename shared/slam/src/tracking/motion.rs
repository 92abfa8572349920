//! Frame-to-frame tracking: constant-velocity model, reference-keyframe fallback, and the
//! motion-only BA wrapper.

use super::Tracker;
use crate::features::{match_brute_force, match_by_projection, BruteForceSearch, Features};
use crate::features::{ProjectionQuery, ProjectionSearch};
use crate::map::Map;
use crate::optim::pose::{optimize_pose, PoseObservation, PoseOptimParams};
use nalgebra::Vector2;

/// Minimum matches before the pose optimisation of the motion model (ORB-SLAM: 20, then 10
/// inliers).
const MOTION_MIN_MATCHES: usize = 20;
/// Minimum inliers after it.
const MIN_INLIERS: usize = 10;
/// Minimum descriptor matches against the reference keyframe (ORB-SLAM: 15).
const REFERENCE_MIN_MATCHES: usize = 15;

impl Tracker {
    /// Predicts the pose with the constant-velocity model, projects the last frame's map points
    /// and optimises. Returns false when too few inliers remain.
    pub(crate) fn track_motion_model(&mut self, map: &Map) -> bool {
        let Some(vel) = self.velocity else {
            return false;
        };
        self.current.pose_cw = crate::optim::normalized(&(vel * self.last.pose_cw));
        let mut n = self.search_last_frame(map, self.params.motion_radius);
        if n < MOTION_MIN_MATCHES {
            n = self.search_last_frame(map, 2.0 * self.params.motion_radius);
        }
        if n < MOTION_MIN_MATCHES {
            return false;
        }
        self.optimize_current_pose(map) >= MIN_INLIERS
    }

    /// Projects the last frame's (inlier) map points into the current frame at its predicted
    /// pose and matches them; returns the number of matches.
    fn search_last_frame(&mut self, map: &Map, radius: f32) -> usize {
        for m in self.current.map_points.iter_mut() {
            *m = None;
        }
        self.queries.clear();
        self.query_kp.clear();
        let pose = self.current.pose_cw;
        for (i, (mp, &out)) in self
            .last
            .map_points
            .iter()
            .zip(&self.last.outlier)
            .enumerate()
        {
            let (Some(p), false) = (mp, out) else {
                continue;
            };
            let Some(point) = map.point(*p) else {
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
            let kp = &self.last.features.keypoints[i];
            self.queries.push(ProjectionQuery {
                x: uv.x as f32,
                y: uv.y as f32,
                level: kp.level,
                radius,
                descriptor: point.descriptor,
                angle: Some(kp.angle),
            });
            self.query_kp.push(*p);
        }
        let mut search = ProjectionSearch::from_params(&self.params.orb.matching);
        search.ratio = 1.0; // ORB-SLAM uses no ratio test frame to frame.
        search.max_distance = self.params.orb.matching.max_distance_high;
        search.check_orientation = true;
        match_by_projection(
            &self.queries,
            &self.current.features,
            &self.current.grid,
            &self.scale_factors,
            &search,
            &mut self.scratch,
            &mut self.matches,
        );
        let mut n = 0;
        for (q, m) in self.matches.iter().enumerate() {
            if let Some(f) = m {
                self.current.map_points[*f as usize] = Some(self.query_kp[q]);
                self.current.outlier[*f as usize] = false;
                n += 1;
            }
        }
        n
    }

    /// Matches the current frame's descriptors against the reference keyframe's map-point
    /// features, starting from the last pose. Returns false when too few inliers remain.
    pub(crate) fn track_reference_keyframe(&mut self, map: &Map) -> bool {
        let Some(kf) = self.reference_kf.and_then(|k| map.keyframe(k)) else {
            return false;
        };
        let mut train = Features::default();
        let mut train_point = Vec::new();
        for (i, mp) in kf.map_points.iter().enumerate() {
            if let Some(p) = mp.filter(|p| map.point(*p).is_some()) {
                train.keypoints.push(kf.keypoints[i]);
                train.descriptors.push(kf.descriptors[i]);
                train_point.push(p);
            }
        }
        let mut search = BruteForceSearch::from_params(&self.params.orb.matching);
        search.check_orientation = true;
        let mut matches = Vec::new();
        match_brute_force(
            &self.current.features,
            &train,
            &search,
            &mut self.scratch,
            &mut matches,
        );
        for m in self.current.map_points.iter_mut() {
            *m = None;
        }
        if matches.len() < REFERENCE_MIN_MATCHES {
            return false;
        }
        for m in &matches {
            self.current.map_points[m.query as usize] = Some(train_point[m.train as usize]);
            self.current.outlier[m.query as usize] = false;
        }
        self.current.pose_cw = self.last.pose_cw;
        self.optimize_current_pose(map) >= MIN_INLIERS
    }

    /// Motion-only BA of the current frame against its associated map points; outlier
    /// associations are removed. Returns the number of inliers.
    pub(crate) fn optimize_current_pose(&mut self, map: &Map) -> usize {
        let f = &mut self.current;
        let mut obs = Vec::with_capacity(f.map_points.len());
        let mut idx = Vec::with_capacity(f.map_points.len());
        for (i, mp) in f.map_points.iter().enumerate() {
            let Some(point) = mp.and_then(|p| map.point(p)) else {
                continue;
            };
            let kp = &f.features.keypoints[i];
            obs.push(PoseObservation {
                point_world: point.position,
                pixel: Vector2::new(kp.x as f64, kp.y as f64),
                inv_sigma2: self
                    .inv_sigma2
                    .get(kp.level as usize)
                    .copied()
                    .unwrap_or(1.0) as f64,
            });
            idx.push(i);
        }
        let mut outlier = vec![false; obs.len()];
        let report = optimize_pose(
            &self.cam,
            &mut f.pose_cw,
            &obs,
            &mut outlier,
            &PoseOptimParams::default(),
        );
        for m in f.map_points.iter_mut() {
            if m.is_some_and(|p| map.point(p).is_none()) {
                *m = None;
            }
        }
        for (k, &i) in idx.iter().enumerate() {
            f.outlier[i] = outlier[k];
            if outlier[k] {
                f.map_points[i] = None;
                f.outlier[i] = false;
            }
        }
        report.inliers
    }
}
