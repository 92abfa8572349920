//! How much a pose can be trusted: where it came from, on how many inliers, how well they fit;
//! and the tracker's running counts of losses and recoveries.

/// The stage of the tracking cascade that produced a frame's pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PoseSource {
    /// No pose this frame.
    #[default]
    None,
    /// The frame started a map (first map: identity or the resume pose; later maps: see
    /// [`PoseSource::Bridged`] when the bridge failed).
    Initialised,
    /// Constant-velocity prediction + search by projection against the last frame.
    MotionModel,
    /// Descriptor matching against the reference keyframe (pose seeded by RANSAC PnP).
    ReferenceKeyframe,
    /// RANSAC PnP against recent / covisible keyframes after the earlier stages failed.
    Relocalised,
    /// A new map after a loss, placed by frame-to-frame PnP against the last tracked frame.
    Bridged,
}

impl PoseSource {
    /// True for poses that come from a recovery (relocalisation or a bridged new map): valid,
    /// but a consumer that needs supervision of the best quality may skip them.
    pub fn is_recovery(self) -> bool {
        matches!(self, Self::Relocalised | Self::Bridged)
    }
}

/// Quality of one frame's pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackQuality {
    /// Where the pose came from.
    pub source: PoseSource,
    /// Inlier map points of the final pose optimisation.
    pub inliers: usize,
    /// Reprojection RMSE of those inliers, level-0 pixels (0 when there is no pose).
    pub rmse_px: f64,
}

/// Running counts of the tracker's failures and recoveries since it was built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TrackCounters {
    /// Frames processed.
    pub frames: u64,
    /// Frames that got no pose.
    pub frames_without_pose: u64,
    /// Times tracking failed after a tracked frame (Ok → recently lost).
    pub losses: u64,
    /// Frames whose pose came from relocalisation.
    pub relocalisations: u64,
    /// Maps started after a loss (each is a trajectory break).
    pub new_maps: u64,
    /// Of those, maps whose first pose came from PnP against the last tracked frame.
    pub bridged_maps: u64,
    /// Motion-model poses checked against the reference keyframe before acceptance (too few
    /// local-map inliers, or a drop to below `TrackerParams::verify_inlier_drop` of the
    /// previous frame's).
    pub motion_checks: u64,
}
