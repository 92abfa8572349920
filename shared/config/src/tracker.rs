//! `[slam.tracker]` section of the run configuration: every tunable of tracking and local
//! mapping (ORB-SLAM2 RGB-D defaults where they exist).
//!
//! The one definition of these parameters: `sol_slam::TrackerParams` holds this struct beside
//! the ORB parameters (`[slam.orb]`) and the run mode.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Settings of the `[slam.tracker]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// Depth values outside `[min_depth, max_depth]` (metres) are treated as missing.
    pub min_depth: f32,
    /// See `min_depth`.
    pub max_depth: f32,
    /// Keypoints with depth needed to initialise a map (ORB-SLAM RGB-D: 500).
    pub min_init_points: usize,
    /// Search radius (px at level 0, × level scale) of the motion-model search (ORB-SLAM: 7).
    pub motion_radius: f32,
    /// Radius factor of the local-map search (ORB-SLAM RGB-D: 3; × 2.5 or 4 by viewing angle).
    pub local_map_radius: f32,
    /// Inliers after the local-map optimisation below which the frame counts as lost (30).
    pub min_local_map_inliers: usize,
    /// Insert a keyframe when tracked points fall below this fraction of the reference
    /// keyframe's (ORB-SLAM RGB-D: 0.75, monocular 0.9; 0.9 measured better on 7-Scenes).
    pub keyframe_ratio: f32,
    /// Reference-keyframe points count as tracked when seen by at least this many keyframes
    /// (ORB-SLAM: 3; 2 suits a map without point fusion). With `fuse_duplicates` most points
    /// of a keyframe reach 2 observations, the 0.9 ratio then fires almost every frame: stress
    /// bench, lockstep, fusion + `cull_new_depth_points`, 2 → 3: 7-Scenes RGB-D stride 1
    /// 620 → 129 keyframes, ATE SE(3) 22.3 → 4.67 cm (scale drift 0.78 Sim(3) with 2).
    pub keyframe_min_observations: usize,
    /// Also insert a keyframe when the tracked points have moved in the image since the
    /// reference keyframe by more than this fraction of (width + height), RMS over the frame's
    /// inlier map points projected with both poses (DSO's keyframe criterion, whose full-flow
    /// weight is 0.02; 0 = off). Scale-free and independent of how many points the map holds:
    /// under fast motion every frame sees new ground and needs new points from depth even
    /// while the point-count ratio has not fired. Off by default: no setting beat main on every
    /// case. Measured (`slam_run`, lockstep, ATE cm: RGB-D SE(3), else Sim(3); 7-Scenes RGB-D
    /// strides 1/6/10/15; pseudo RGB-D (FastDepth) stride 1, stride 10 offsets 0/3/5/7;
    /// KITTI-07 (FastDepth) stride 1, stride 2 offsets 0/1, stride 3 offsets 0/1/2):
    /// - main: 4.64/4.55/5.39/5.21; 5.66, 12.2/27.3/18.0/12.1; 28.9, 75.1/100.4, 520/273/239;
    /// - 0.02 alone: 3.78/5.84/3.83/3.83; 5.70, 8.7/22.5/11.1/15.1; 42.5, 50.4/33.1,
    ///   546/467/155;
    /// - 0.02 with `fuse_duplicates`, `cull_new_depth_points`, ratio 0.75, min obs 3
    ///   (ORB-SLAM3's): 4.30/4.86/4.26/4.03; 5.21, 16.2/24.1/18.3/15.7; 40.5, 39.5/47.9,
    ///   42/123/83 (2 frames without pose at stride 3 offset 2);
    /// - the same with 0.03: 3.85/4.37/4.68/4.88; 5.55, 15.9/32.3/18.7/23.1; 43.0, 34.1/31.6,
    ///   42/119/121.
    pub keyframe_max_flow: f32,
    /// Insert a keyframe at least this often (frames; ORB-SLAM: fps).
    pub max_frames_between_keyframes: u64,
    /// Depth (metres of the depth map) below which a point is "close" (ORB-SLAM: 40 × baseline).
    /// A keyframe makes map points from depth for every untracked close keypoint and at least
    /// the 100 closest; too few tracked close points insert a keyframe.
    pub close_depth: f32,
    /// Virtual baseline (metres of the depth map) of the depth residual in motion-only pose
    /// optimisation, ORB-SLAM's RGB-D "stereo" edge: a keypoint with measured depth
    /// 0 < d < `close_depth` also has the residual of its virtual right-image coordinate
    /// u − fx·b/d (`sol_slam::optim::pose`; d × the keyframe depth scale, χ² 7.815, weight 1/σ²
    /// of the octave), so the depth's σ grows as z²/(fx·b). 0 = off (2-D residuals only), the
    /// default: it is for sensor depth (config/7scenes-rgbd.toml sets 0.08 ≈ ORB-SLAM's TUM
    /// RGB-D Camera.bf 40 at fx ≈ 517, not tuned). With predicted depth it breaks KITTI-07.
    /// Measured (tools/stride_offsets.sh, slam_run lockstep, median over offsets 0..min(N,5)-1,
    /// ATE cm SE(3) for RGB-D, Sim(3) otherwise; off → 0.08):
    /// - 7-Scenes RGB-D strides 1/3/6/10/15: 4.64/4.74/4.71/5.39/5.21 → 4.19/4.15/4.41/5.23/6.21
    ///   (stride 15 worse; RPE rotation 0.239/0.365/0.584/0.866/1.238 →
    ///   0.235/0.370/0.589/0.862/1.254); all depths instead of close ones: 4.17/4.15/4.39/5.88/
    ///   6.37; raw depth instead of × the keyframe scale: stride 6 6.05, stride 10 5.16;
    /// - 7-Scenes pseudo RGB-D (FastDepth) stride 10, all depths: 17.59 → 15.47;
    /// - KITTI-07 (FastDepth) stride 1: 28.9 → 880 (close depths, 36 frames without pose),
    ///   781 (all depths); strides 2/3 (all depths) 87.8/273 → 502/767.
    ///
    /// Tried beside it for the RPE floor and not kept (branch s15-rpe-exp; the same script,
    /// RGB-D strides 1/3/6/10/15 at 0.08, median RPE rotation deg, ATE cm; with this key alone
    /// 0.235/0.370/0.589/0.862/1.254, ATE 4.19/4.15/4.41/5.23/6.21; peer RPE
    /// 0.221/0.354/0.559/0.779/1.107). Each helped some strides and hurt stride 10, whose RPE
    /// spans 0.83–0.98 over its offsets 0–9 (median 0.865, peer 0.783):
    /// - the same residual in local BA too (ORB-SLAM3's RGB-D local BA; close depths × each
    ///   keyframe's depth scale): 0.240/0.362/0.566/0.903/1.198, ATE 4.69/4.94/5.03/5.40/5.43;
    /// - the last tracked frame's sensor depth in motion-only BA (frame-to-frame RGB-D
    ///   odometry inside map tracking: a keypoint whose map point the last frame saw with a
    ///   close depth also observes that frame's back-projected point, same weight, not
    ///   counted as an inlier): 0.231/0.350/0.559/0.896/1.169, ATE 4.50/4.37/4.64/4.88/5.82,
    ///   stride 10 over offsets 0–9 0.889; in the local-map stage only
    ///   0.230/0.353/0.600/0.911/1.207; kept there only when no map inlier is lost
    ///   0.235/0.361/0.562/0.881/1.241; with the local-BA residual too
    ///   0.229/0.352/0.587/0.961/1.235 (ATE stride 1 4.84). Tracking thread CPU at stride 1
    ///   (slam_run, load ~10) median 6.9 → 8.7 ms with last-frame points.
    pub depth_residual_baseline: f32,
    /// With predicted depth (pseudo RGB-D), a keypoint is close only below this fraction of the
    /// median depth of the frame's keypoints as well as below `close_depth` (0 = off:
    /// `close_depth` alone), in the keyframe decision and in which keypoints a keyframe makes
    /// points from. Sensor depth (RGB-D) is unaffected. Why: a network's metres are not a
    /// sensor's. FastDepth puts KITTI-07's median at ~2.85 m (p5 1.2 m), under the 3.5 m meant
    /// for a Kinect, so every KITTI point is "close": each keyframe makes 600 points from
    /// depth, out to the far ones whose predicted depth is least reliable, and the keyframe
    /// depth scale fitted to that map shrinks at the turns (stride 3 offset 1: 1.0 -> 0.12).
    /// Off by default: it fixes strided KITTI but breaks 7-Scenes at stride 1, where the few
    /// points per keyframe make a keyframe nearly every frame (79 -> 696 keyframes) and the
    /// map loses scale. Measured (`slam_run --depth predicted`, FastDepth, lockstep, ATE Sim(3)
    /// cm, off -> 0.5): KITTI-07 stride 1 28.9 -> 35.3; stride 2 offsets 0/1 75.1/100.4 ->
    /// 34.1/33.5; stride 3 offsets 0/1/2 520/273/239 -> 36.8/597/30.6 (offset 1: lost in the
    /// first turn, a new unbridged map); 0.4 and 0.6 alike (s3o1 294/644). 7-Scenes
    /// redkitchen stride 1 5.66 -> 45.3, stride 3 8.71 -> 10.6, stride 10 offsets 0-9 median
    /// 18.7 -> 18.1, max 37.9 -> 36.6. Applying it to point creation only (the keyframe
    /// decision at `close_depth`): the same on KITTI, 7-Scenes stride 1 52.2 (653 keyframes);
    /// without the close-point keyframe rule too, 52.8.
    pub predicted_close_fraction: f32,
    /// With predicted depth: how far the network's depth may disagree with the map's geometry
    /// before keyframes stop making points from the far part of the view (0 = off). Each
    /// keyframe measures, over its tracked keypoints with depth, the median map/depth ratio of
    /// the nearer and of the farther half (split at their median depth); a network whose depth
    /// is one scale away from the map has equal ratios, one that compresses or warps the depth
    /// (FastDepth on KITTI, out of its indoor domain) does not. When the median of
    /// |ln(far / near)| over the run's keyframes after the first 4 (at least 5 of them;
    /// the first keyframes agree with a map just made from the same network) exceeds this
    /// value, a keyframe makes points only from keypoints below half its median keypoint depth
    /// (and the 100 closest), as `predicted_close_fraction` 0.5 does for point creation; the
    /// keyframe decision is unchanged. The statistic is scale-free and measured, not a
    /// property of a dataset's metres. Per-run medians of the statistic (FastDepth, main):
    /// KITTI-07 0.17–0.18, 7-Scenes redkitchen 0.05–0.07; 0.12 lies between, chosen from
    /// that spread and then confirmed on both (`slam_run --depth predicted`, lockstep, ATE
    /// Sim(3) cm, off -> 0.12): KITTI-07 stride 1 28.9 -> 33.9; stride 2 offsets 0/1
    /// 75.1/100.4 -> 75.3/19.6; stride 3 offsets 0/1/2 520/273/239 -> 535/47.2/180 (offset 0
    /// is lost in the first turn either way, before the gate closes); 7-Scenes stride 1 5.66,
    /// stride 3 offsets 0-2 8.71/15.69/8.29 unchanged, stride 10 offsets 0-4 unchanged but
    /// offset 2 37.9 -> 21.2 (the gate closed there). 0.15: the same but KITTI stride 1 36.0,
    /// stride 2 offset 0 107, 7-Scenes stride 10 offset 2 not gated. Tried and not kept
    /// (same measurements): weighting far predicted points by (0.5 × median / z)² in
    /// motion-only pose optimisation (KITTI stride 3 562/566/198, 7-Scenes stride 3 better
    /// 4.9/5.6/5.3 but stride 10 31.7–44.9), and fitting the keyframe depth scale on the
    /// close half only (worse on both).
    pub predicted_depth_consistency: f32,
    /// A motion-model pose with fewer local-map inliers than this is checked against a RANSAC
    /// PnP pose from reference-keyframe matches; the one with more inliers is kept (0 = never).
    /// 60 = 2 × `min_local_map_inliers`, chosen before measuring. Measured (slam_run, lockstep,
    /// without → with the check): 7-Scenes RGB-D stride 10 ATE SE(3) 6.56 → 5.39 cm, RPE rot
    /// 1.048 → 0.866°; KITTI-07 pseudo RGB-D (FastDepth) stride 2 ATE Sim(3) 0.735 → 0.751 m,
    /// RPE rot 0.242 → 0.395°; stride 3 2.68 m / 6 frames without pose → 3.92 m / 4. Not
    /// confirmed on KITTI: mixed there.
    pub verify_below_inliers: usize,
    /// Also check a motion-model pose whose local-map inliers fell below this fraction of the
    /// previous frame's (0 = never): a sudden drop is what a converged-but-wrong pose looks
    /// like at any absolute inlier count. 0.5 was set before measuring, then checked on both
    /// dev datasets (`slam_run`, lockstep; 0.5 vs 0): 7-Scenes RGB-D strides 1/3/6/10/15
    /// unchanged (4.64/4.74/4.55/5.39/5.33 cm ATE SE(3)); 7-Scenes pseudo RGB-D (FastDepth)
    /// stride 10 12.15 vs 19.45 cm ATE Sim(3); KITTI-07 (FastDepth) strides 1/2/3 unchanged
    /// (28.9/75.1/372 cm).
    pub verify_inlier_drop: f32,
    /// Consecutive failed frames (state recently-lost) before the map is dropped.
    pub lost_after_frames: usize,
    /// Dataset seconds since the first failed frame before a map of more than 10 keyframes is
    /// dropped (both this and `lost_after_frames` must be reached; a smaller map goes after
    /// `lost_after_frames`). ORB-SLAM3 keeps relocalising for 3 s (Tracking.cc,
    /// `RECENTLY_LOST` without IMU, only in a map of more than 10 keyframes): a stalled or
    /// restarted tracker sees its next frame after a gap, and five slow relocalisation
    /// attempts then span well under a second — too soon to give up a map the camera is still
    /// in, and a new map placed without a bridge is a jump in the trajectory.
    pub lost_after_s: f64,
    /// Keyframes taken into the local map (ORB-SLAM: 80).
    pub local_map_keyframes: usize,
    /// Covisible keyframes optimised by local BA together with a new keyframe (0 = only the new
    /// keyframe's pose is free; the other keyframes that see its points are held fixed).
    pub local_ba_keyframes: usize,
    /// Largest number of new depth points per keyframe (closest first; ORB-SLAM: ≥ 100 and
    /// all close ones).
    pub max_new_points: usize,
    /// Redundancy fraction above which a keyframe is culled (ORB-SLAM: 0.9).
    pub redundant_fraction: f32,
    /// How far each new keyframe's depth map is rescaled to the map before points are made
    /// from it: the depth is multiplied by `r^a`, where r is the median ratio of tracked
    /// map-point depths to the depth map at the same keypoints. 1 = fully in the map's scale
    /// (pseudo depth whose scale varies from frame to frame), 0 = the depth as given.
    /// KITTI-07 with FastDepth, where strided runs lose scale: the applied scale drifts with
    /// the map (stride 3 offset 1: 0.95 at the start, 0.29 -> 0.12 over keyframes 145-157, the
    /// end of the second turn, where the estimated steps are 8x too short; see
    /// `tools/traj_segments.py`). Neither anchoring harder to the depth nor bounding the change
    /// per keyframe helped (slam_run, lockstep, ATE Sim(3) cm, KITTI-07 strides 1, 2, 3,
    /// 2 offset 1, 3 offsets 1, 2): 1 (default) 28.9/75.1/520/100/273/239; 0.5
    /// 52.2/79.3/540/120/227/-; 0 50.5/99.0/355/112/226/-; |log change| per keyframe <= 0.1
    /// 27.7/91.9/531/62.4/639/667, <= 0.05 28.0/132/462/39.7/392/590.
    pub depth_scale_align: f32,
    /// Fuse duplicate map points after triangulation (ORB-SLAM3 `SearchInNeighbors`, see
    /// `mapping::fuse`). Off by default: measured (stress bench, lockstep, load ~8, same
    /// session; off → on with `cull_new_depth_points` and `keyframe_min_observations` 3), map
    /// points at the end 32847 → 7574 and local map per frame (median) 19224 → 2082 on
    /// 7-Scenes RGB-D stride 1, pose stage p50 13.4 → 1.9 ms; ATE 7-Scenes RGB-D strides
    /// 1/6/10 4.64/4.55/5.39 → 4.67/5.54/5.38 cm, KITTI-07 (FastDepth) strides 1/2/3
    /// 29.7/82.3/241 → 32.0/48.0/42.5 cm, but 7-Scenes pseudo RGB-D stride 10 5.98 → 30.3 cm.
    /// More keyframes cost scale on RGB-D, likely because local BA has no depth term (see
    /// `optim`; not tested): fusion + cull, ratio 0.75, min obs 2, 7-Scenes RGB-D stride 1:
    /// 403 keyframes, Sim(3) scale 0.908, ATE SE(3) 8.82 cm (main: 55, 1.047, 4.64); with
    /// `depth_scale_align` 0 still 340, 0.915, 8.76 cm. At pseudo RGB-D stride 10 the opposite
    /// holds: a frame that is not made a keyframe leaves its new view without points and the
    /// next frames track ever fewer (min obs 3, offset 0: 372 → 260 → 197 → 111 → 67 inliers,
    /// 49 keyframes, 20.3 cm; min obs 2: 97 keyframes, ~200 inliers, 9.1 cm).
    pub fuse_duplicates: bool,
    /// Put the points a keyframe creates from depth on the recent-point list that
    /// `MapPointCulling` checks (ORB-SLAM3 does for the tracker's RGB-D points), so a depth
    /// point no later keyframe measures with depth is culled. Off by default (measured only
    /// together with `fuse_duplicates`; without it, fusion + `keyframe_min_observations` 3 gave
    /// 7-Scenes RGB-D stride 6 5.21 cm and a loss on KITTI-07 stride 3, 213 cm).
    pub cull_new_depth_points: bool,
    /// Neighbour of a keyframe event (the pair SDD triangulates and the losses warp): 0 = the
    /// covisible keyframe sharing the most points; a positive value = the one sharing the most
    /// points seen at a parallax of at least this many degrees (see `sol_slam`'s
    /// `keyframe_event`; set it to `adapt.sdd.min_parallax_deg`: those are the points SDD
    /// keeps). Not a paper constant (the paper does not say which neighbour): under slow
    /// forward motion (KITTI-07's start) the most-shared neighbour is the previous keyframe,
    /// too close for triangulation, so few pairs are usable and learning starts late.
    pub sdd_neighbour_min_parallax_deg: f32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            min_depth: 0.05,
            max_depth: 80.0,
            min_init_points: 300,
            motion_radius: 7.0,
            local_map_radius: 3.0,
            min_local_map_inliers: 30,
            keyframe_ratio: 0.9,
            keyframe_min_observations: 2,
            keyframe_max_flow: 0.0,
            max_frames_between_keyframes: 30,
            close_depth: 3.5,
            depth_residual_baseline: 0.0,
            predicted_close_fraction: 0.0,
            predicted_depth_consistency: 0.12,
            verify_below_inliers: 60,
            verify_inlier_drop: 0.5,
            lost_after_frames: 5,
            lost_after_s: 3.0,
            local_map_keyframes: 40,
            local_ba_keyframes: 4,
            max_new_points: 600,
            redundant_fraction: 0.9,
            depth_scale_align: 1.0,
            sdd_neighbour_min_parallax_deg: 0.0,
            fuse_duplicates: false,
            cull_new_depth_points: false,
        }
    }
}

impl TrackerConfig {
    /// Rejects values that would make tracking meaningless; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        let bad = |key: &str, value: String, reason: &str| {
            Err(crate::invalid(origin, key, value, reason))
        };
        if !(self.min_depth >= 0.0 && self.max_depth > self.min_depth) {
            return bad(
                "slam.tracker.max_depth",
                self.max_depth.to_string(),
                "needs 0 <= min_depth < max_depth",
            );
        }
        if !(self.keyframe_ratio > 0.0 && self.keyframe_ratio <= 1.0) {
            return bad(
                "slam.tracker.keyframe_ratio",
                self.keyframe_ratio.to_string(),
                "must be in (0, 1]",
            );
        }
        if self.motion_radius <= 0.0 || self.local_map_radius <= 0.0 {
            return bad(
                "slam.tracker.motion_radius",
                self.motion_radius.to_string(),
                "radii must be positive",
            );
        }
        let b = self.depth_residual_baseline;
        if !(b.is_finite() && b >= 0.0) {
            return bad(
                "slam.tracker.depth_residual_baseline",
                b.to_string(),
                "must be a non-negative number of metres (0 = off)",
            );
        }
        if !(0.0..=1.0).contains(&self.depth_scale_align) {
            return bad(
                "slam.tracker.depth_scale_align",
                self.depth_scale_align.to_string(),
                "must be in [0, 1]",
            );
        }
        let p = self.sdd_neighbour_min_parallax_deg;
        if !(p.is_finite() && (0.0..90.0).contains(&p)) {
            return bad(
                "slam.tracker.sdd_neighbour_min_parallax_deg",
                p.to_string(),
                "must be in [0, 90)",
            );
        }
        if !(self.lost_after_s.is_finite() && self.lost_after_s >= 0.0) {
            return bad(
                "slam.tracker.lost_after_s",
                self.lost_after_s.to_string(),
                "must be a non-negative number of seconds",
            );
        }
        if self.local_map_keyframes == 0 {
            return bad(
                "slam.tracker.local_map_keyframes",
                self.local_map_keyframes.to_string(),
                "must be positive",
            );
        }
        if self.min_init_points < 10 {
            return bad(
                "slam.tracker.min_init_points",
                self.min_init_points.to_string(),
                "at least 10",
            );
        }
        let c = self.predicted_close_fraction;
        if !(c.is_finite() && c >= 0.0) {
            return bad(
                "slam.tracker.predicted_close_fraction",
                c.to_string(),
                "must be a non-negative fraction of the median depth (0 = off)",
            );
        }
        let c = self.predicted_depth_consistency;
        if !(c.is_finite() && c >= 0.0) {
            return bad(
                "slam.tracker.predicted_depth_consistency",
                c.to_string(),
                "must be a non-negative |ln| ratio (0 = off)",
            );
        }
        let f = self.keyframe_max_flow;
        if !(f.is_finite() && (0.0..1.0).contains(&f)) {
            return bad(
                "slam.tracker.keyframe_max_flow",
                f.to_string(),
                "must be in [0, 1) (a fraction of width + height; 0 = off)",
            );
        }
        for (key, v) in [
            ("slam.tracker.verify_inlier_drop", self.verify_inlier_drop),
            ("slam.tracker.redundant_fraction", self.redundant_fraction),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(key, v.to_string(), "must be in [0, 1]");
            }
        }
        if !(self.motion_radius.is_finite() && self.local_map_radius.is_finite()) {
            return bad(
                "slam.tracker.local_map_radius",
                self.local_map_radius.to_string(),
                "radii must be finite",
            );
        }
        if self.keyframe_min_observations == 0 {
            return bad(
                "slam.tracker.keyframe_min_observations",
                "0".into(),
                "must be positive",
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracker_section_parses_overrides_and_rejects_bad_values() {
        let p = Path::new("tracker.toml");
        let cfg = crate::SolConfig::from_toml_str(
            "[slam.tracker]\nkeyframe_ratio = 0.75\nfuse_duplicates = true\n",
            p,
        )
        .unwrap();
        assert_eq!(cfg.slam.tracker.keyframe_ratio, 0.75);
        assert!(cfg.slam.tracker.fuse_duplicates);
        assert_eq!(cfg.slam.tracker.local_ba_keyframes, 4);
        for (toml, key) in [
            ("keyframe_max_flow = -0.1", "slam.tracker.keyframe_max_flow"),
            ("keyframe_max_flow = nan", "slam.tracker.keyframe_max_flow"),
            (
                "predicted_close_fraction = -0.5",
                "slam.tracker.predicted_close_fraction",
            ),
            ("keyframe_ratio = 0.0", "slam.tracker.keyframe_ratio"),
            ("min_init_points = 3", "slam.tracker.min_init_points"),
            ("lost_after_s = -1.0", "slam.tracker.lost_after_s"),
            (
                "depth_residual_baseline = -0.08",
                "slam.tracker.depth_residual_baseline",
            ),
            (
                "depth_residual_baseline = inf",
                "slam.tracker.depth_residual_baseline",
            ),
        ] {
            let err = crate::SolConfig::from_toml_str(&format!("[slam.tracker]\n{toml}\n"), p)
                .unwrap_err()
                .to_string();
            assert!(
                err.contains(key) && err.contains("tracker.toml"),
                "{toml}: {err}"
            );
        }
        let err = crate::SolConfig::from_toml_str("[slam.tracker]\nkeyframe_ration = 1\n", p)
            .unwrap_err()
            .to_string();
        assert!(err.contains("keyframe_ration"), "{err}");
    }
}
