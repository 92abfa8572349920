//! Frame-to-frame tracking: constant-velocity model, reference-keyframe fallback, and the
//! motion-only BA wrapper.

use super::Tracker;
use crate::features::{match_brute_force, match_by_projection, BruteForceSearch};
use crate::features::{ProjectionQuery, ProjectionSearch};
use crate::map::{KeyFrameId, Map};
use crate::optim::pnp::{reprojection_rmse, solve_pnp_ransac, PnpParams, PnpResult};
use crate::optim::pose::{optimize_pose, PoseObservation, PoseOptimParams};
use nalgebra::Vector2;

/// Minimum matches before the pose optimisation of the motion model (ORB-SLAM: 20, then 10
/// inliers).
const MOTION_MIN_MATCHES: usize = 20;
/// Minimum inliers after it.
const MIN_INLIERS: usize = 10;
/// Minimum descriptor matches against the reference keyframe (ORB-SLAM: 15).
const REFERENCE_MIN_MATCHES: usize = 15;
/// Largest ratio of the time since the last frame to the velocity's own time span for which
/// the constant-velocity prediction is used; after a longer gap (a stalled process, a
/// restart) the pose comes from the reference keyframe's PnP instead, which needs no prior.
/// Set before measuring. The velocity itself is not scaled to the gap: tried (velocity × the
/// ratio, search radius × the ratio up to 4), it kept more frames on the motion model but
/// lowered accuracy — lockstep, 7-Scenes, 30 % random frame drops (`sol run --mode lockstep
/// --drop-fraction 0.3`): pseudo RGB-D (FastDepth, no adaptation) ATE Sim(3) 5.10 → 7.13 cm,
/// RGB-D ATE SE(3) 5.10 → 5.21 cm; `uneven_frame_gaps_keep_the_motion_model` 2.30 → 2.88 cm.
const MAX_EXTRAPOLATION: f64 = 10.0;
/// Fewest inliers of a RANSAC PnP pose (after its refinement) in tracking and relocalisation.
pub(crate) const PNP_MIN_INLIERS: usize = 15;

/// Time since the last frame over the velocity's time span; 1 when either is unknown.
pub(crate) fn gap_ratio(dt: f64, velocity_dt: f64) -> f64 {
    if dt.is_finite() && dt > 0.0 && velocity_dt > 0.0 {
        dt / velocity_dt
    } else {
        1.0
    }
}

impl Tracker {
    /// Predicts the pose with the constant-velocity model, projects the last frame's map points
    /// and optimises. Returns false when too few inliers remain, and without trying when the
    /// time since the last frame is more than [`MAX_EXTRAPOLATION`] times the velocity's span.
    pub(crate) fn track_motion_model(&mut self, map: &Map) -> bool {
        let Some(vel) = self.velocity else {
            return false;
        };
        let k = gap_ratio(
            self.current.timestamp - self.last.timestamp,
            self.velocity_dt,
        );
        if k > MAX_EXTRAPOLATION {
            return false;
        }
        self.current.pose_cw = crate::optim::normalized(&(vel * self.last.pose_cw));
        let mut n = self.search_last_frame(map, self.params.tracker.motion_radius);
        if n < MOTION_MIN_MATCHES {
            n = self.search_last_frame(map, 2.0 * self.params.tracker.motion_radius);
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
    /// features, seeds the pose by RANSAC PnP on those matches (falling back to the last pose
    /// when PnP finds no consensus) and optimises. Returns false when too few inliers remain.
    pub(crate) fn track_reference_keyframe(&mut self, map: &Map) -> bool {
        let Some(kf) = self.reference_kf else {
            return false;
        };
        let ratio = self.params.orb.matching.brute_force_ratio;
        if self.match_keyframe(map, kf, ratio) < REFERENCE_MIN_MATCHES {
            return false;
        }
        if self.pnp_current(map).is_some() {
            return self.current.n_tracked() >= MIN_INLIERS;
        }
        self.current.pose_cw = self.last.pose_cw;
        self.optimize_current_pose(map) >= MIN_INLIERS
    }

    /// Brute-force descriptor matching (best/second `ratio`, rotation check) of the current
    /// frame against the map points of keyframe `kf`; the matches become the frame's
    /// associations (all others cleared). Returns the number of matches.
    pub(crate) fn match_keyframe(&mut self, map: &Map, kf: KeyFrameId, ratio: f32) -> usize {
        for m in self.current.map_points.iter_mut() {
            *m = None;
        }
        let Some(k) = map.keyframe(kf) else {
            return 0;
        };
        self.train.keypoints.clear();
        self.train.descriptors.clear();
        self.train_point.clear();
        for (i, mp) in k.map_points.iter().enumerate() {
            if let Some(p) = mp.filter(|p| map.point(*p).is_some()) {
                self.train.keypoints.push(k.keypoints[i]);
                self.train.descriptors.push(k.descriptors[i]);
                self.train_point.push(p);
            }
        }
        let mut search = BruteForceSearch::from_params(&self.params.orb.matching);
        search.check_orientation = true;
        search.ratio = ratio;
        match_brute_force(
            &self.current.features,
            &self.train,
            &search,
            &mut self.scratch,
            &mut self.bf_matches,
        );
        for m in &self.bf_matches {
            self.current.map_points[m.query as usize] = Some(self.train_point[m.train as usize]);
            self.current.outlier[m.query as usize] = false;
        }
        self.bf_matches.len()
    }

    /// RANSAC PnP on the current frame's associations (no prior). On success the pose is set,
    /// outlier associations are removed and the result returned; on failure the frame is left
    /// as it was.
    pub(crate) fn pnp_current(&mut self, map: &Map) -> Option<PnpResult> {
        self.gather_observations(map);
        let r = self.pnp_on_observations()?;
        self.current.pose_cw = r.pose_cw;
        self.apply_outliers();
        Some(r)
    }

    /// RANSAC PnP (seeded by the frame) on the gathered `obs`; flags outliers in `obs_out` and
    /// records the pose's reprojection RMSE. Shared by every stage that solves PnP.
    pub(crate) fn pnp_on_observations(&mut self) -> Option<PnpResult> {
        self.obs_out.clear();
        self.obs_out.resize(self.obs.len(), false);
        let params = PnpParams {
            seed: self.current.seq,
            min_inliers: PNP_MIN_INLIERS,
            ..Default::default()
        };
        let r = solve_pnp_ransac(
            &self.cam,
            &self.obs,
            &params,
            &mut self.pnp_scratch,
            &mut self.obs_out,
        )?;
        self.pose_rmse_px = r.rmse_px;
        Some(r)
    }

    /// The pose-optimisation observation of keypoint `kp` seeing world point `point_world`
    /// (weighted by its octave's inverse sigma²).
    pub(crate) fn observation(
        &self,
        point_world: nalgebra::Vector3<f64>,
        kp: &crate::features::Keypoint,
    ) -> PoseObservation {
        PoseObservation {
            point_world,
            pixel: Vector2::new(kp.x as f64, kp.y as f64),
            inv_sigma2: self
                .inv_sigma2
                .get(kp.level as usize)
                .copied()
                .unwrap_or(1.0) as f64,
            depth: 0.0,
        }
    }

    /// Fills `obs` / `obs_kp` with the current frame's associations whose points still exist.
    fn gather_observations(&mut self, map: &Map) {
        self.obs.clear();
        self.obs_kp.clear();
        for i in 0..self.current.map_points.len() {
            let Some(point) = self.current.map_points[i].and_then(|p| map.point(p)) else {
                self.current.map_points[i] = None;
                continue;
            };
            let obs = self.observation(point.position, &self.current.features.keypoints[i]);
            self.obs.push(obs);
            self.obs_kp.push(i);
        }
    }

    /// fx × `depth_residual_baseline` (0 = the depth residual is off).
    fn depth_residual_bf(&self) -> f64 {
        self.cam.fx * self.params.tracker.depth_residual_baseline as f64
    }

    /// Drops the associations flagged in `obs_out`.
    fn apply_outliers(&mut self) {
        let f = &mut self.current;
        for (k, &i) in self.obs_kp.iter().enumerate() {
            f.outlier[i] = false;
            if self.obs_out[k] {
                f.map_points[i] = None;
            }
        }
    }

    /// Motion-only BA of the current frame against its associated map points; outlier
    /// associations are removed and the inliers' reprojection RMSE kept in `pose_rmse_px`.
    /// Returns the number of inliers.
    pub(crate) fn optimize_current_pose(&mut self, map: &Map) -> usize {
        self.gather_observations(map);
        self.obs_out.clear();
        self.obs_out.resize(self.obs.len(), false);
        let bf = self.depth_residual_bf();
        if bf > 0.0 {
            // Close depth only (`close_depth`, ORB-SLAM's ThDepth), in map units: × the scale
            // new keyframe points get from the same depth.
            let (scale, close) = (self.kf_depth_scale, self.params.tracker.close_depth);
            for (o, &i) in self.obs.iter_mut().zip(&self.obs_kp) {
                let z = self.current.depth.get(i).copied().unwrap_or(0.0);
                o.depth = if z > 0.0 && z < close {
                    z as f64 * scale
                } else {
                    0.0
                };
            }
        }
        let report = optimize_pose(
            &self.cam,
            &mut self.current.pose_cw,
            &self.obs,
            &mut self.obs_out,
            &PoseOptimParams {
                bf,
                ..Default::default()
            },
        );
        self.apply_outliers();
        self.pose_rmse_px =
            reprojection_rmse(&self.cam, &self.current.pose_cw, &self.obs, &self.obs_out);
        report.inliers
    }
}
