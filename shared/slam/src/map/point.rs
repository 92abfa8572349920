//! Map points and their representative descriptor.

use super::{KeyFrameId, MapPointId};
use crate::features::{hamming, Descriptor};
use nalgebra::Vector3;
use std::collections::BTreeMap;

/// A 3-D point of the map with everything needed to find it again in a new frame.
#[derive(Debug, Clone)]
pub struct MapPoint {
    /// Its own id.
    pub id: MapPointId,
    /// World position.
    pub position: Vector3<f64>,
    /// Representative descriptor: the observation with least median distance to the others.
    pub descriptor: Descriptor,
    /// Observations: keyframe → keypoint index.
    pub observations: BTreeMap<KeyFrameId, usize>,
    /// Mean unit viewing direction (camera centre → point).
    pub normal: Vector3<f64>,
    /// Smallest distance at which the point is expected to be detected (finest pyramid level).
    pub min_distance: f64,
    /// Largest distance at which the point is expected to be detected (level 0).
    pub max_distance: f64,
    /// Keyframe the distance range refers to (the first observer, while it exists).
    pub reference_kf: KeyFrameId,
    /// Keyframe that created the point.
    pub first_kf: KeyFrameId,
    /// Frames in which the point was predicted visible.
    pub visible: u32,
    /// Frames in which it was actually matched.
    pub found: u32,
}

impl MapPoint {
    /// A point with one (not yet recorded) observation by `kf`.
    pub fn new(
        id: MapPointId,
        position: Vector3<f64>,
        descriptor: Descriptor,
        kf: KeyFrameId,
    ) -> Self {
        Self {
            id,
            position,
            descriptor,
            observations: BTreeMap::new(),
            normal: Vector3::z(),
            min_distance: 0.0,
            max_distance: f64::INFINITY,
            reference_kf: kf,
            first_kf: kf,
            visible: 1,
            found: 1,
        }
    }

    /// found / visible, the ORB-SLAM culling ratio.
    pub fn found_ratio(&self) -> f64 {
        self.found as f64 / self.visible.max(1) as f64
    }

    /// Pyramid level at which the point should appear from distance `dist`.
    pub fn predict_level(&self, dist: f64, scale_factor: f32, n_levels: usize) -> u8 {
        let ratio = self.max_distance / dist.max(1e-9);
        let lvl = (ratio.ln() / (scale_factor as f64).ln()).ceil();
        lvl.clamp(0.0, n_levels.saturating_sub(1) as f64) as u8
    }
}

/// The descriptor with the smallest median Hamming distance to all others (`None` if empty).
pub fn median_descriptor(descs: &[Descriptor]) -> Option<Descriptor> {
    if descs.len() <= 2 {
        return descs.first().copied();
    }
    let mut row = Vec::with_capacity(descs.len());
    let mut best = (u32::MAX, 0usize);
    for (i, a) in descs.iter().enumerate() {
        row.clear();
        row.extend(descs.iter().map(|b| hamming(a, b)));
        row.sort_unstable();
        let median = row[(row.len() - 1) / 2];
        if median < best.0 {
            best = (median, i);
        }
    }
    descs.get(best.1).copied()
}
