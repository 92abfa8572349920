//! The per-frame tracking state (features, depth, associations, pose); buffers are reused.

use super::undistort::KeypointUndistorter;
use crate::depth::DepthView;
use crate::features::{FeatureGrid, Features};
use crate::map::MapPointId;
use nalgebra::Isometry3;
use sol_geometry::ImageBounds;

/// One frame being tracked.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Sequence number.
    pub seq: u64,
    /// Dataset timestamp, seconds.
    pub timestamp: f64,
    /// ORB features.
    pub features: Features,
    /// Features binned for search by projection.
    pub grid: FeatureGrid,
    /// Depth per keypoint (0 = none).
    pub depth: Vec<f32>,
    /// Associated map point per keypoint.
    pub map_points: Vec<Option<MapPointId>>,
    /// Outlier flag per keypoint after the last pose optimisation.
    pub outlier: Vec<bool>,
    /// World-to-camera pose estimate.
    pub pose_cw: Isometry3<f64>,
}

impl Frame {
    /// An empty frame for images `width × height`.
    pub fn new(width: usize, height: usize, cell_px: f32) -> Self {
        Self {
            seq: 0,
            timestamp: 0.0,
            features: Features::default(),
            grid: FeatureGrid::new(width, height, cell_px),
            depth: Vec::new(),
            map_points: Vec::new(),
            outlier: Vec::new(),
            pose_cw: Isometry3::identity(),
        }
    }

    /// An empty frame whose matching grid covers `bounds` (the undistorted image bounds).
    pub fn with_bounds(bounds: &ImageBounds, cell_px: f32) -> Self {
        Self {
            grid: FeatureGrid::with_bounds(
                (bounds.min_x as f32, bounds.min_y as f32),
                (bounds.max_x as f32, bounds.max_y as f32),
                cell_px,
            ),
            ..Self::new(0, 0, cell_px)
        }
    }

    /// Resets associations for freshly extracted features, samples their depth at the raw
    /// (distorted) keypoint — depth maps are raw images — then undistorts the keypoints and bins
    /// them by their undistorted position.
    pub fn prepare(
        &mut self,
        seq: u64,
        timestamp: f64,
        depth: Option<&DepthView<'_>>,
        size: (usize, usize),
        depth_range: (f32, f32),
        lens: &KeypointUndistorter,
    ) {
        self.seq = seq;
        self.timestamp = timestamp;
        let n = self.features.len();
        self.map_points.clear();
        self.map_points.resize(n, None);
        self.outlier.clear();
        self.outlier.resize(n, false);
        self.depth.clear();
        self.depth.extend(self.features.keypoints.iter().map(|k| {
            depth
                .and_then(|d| d.at(k.x, k.y, size.0, size.1))
                .filter(|&z| z >= depth_range.0 && z <= depth_range.1)
                .unwrap_or(0.0)
        }));
        lens.undistort(&mut self.features.keypoints);
        self.grid.rebuild(&self.features.keypoints);
    }

    /// Number of keypoints with depth.
    pub fn n_with_depth(&self) -> usize {
        self.depth.iter().filter(|&&d| d > 0.0).count()
    }

    /// Number of associated, non-outlier map points.
    pub fn n_tracked(&self) -> usize {
        self.map_points
            .iter()
            .zip(&self.outlier)
            .filter(|(m, &o)| m.is_some() && !o)
            .count()
    }
}
