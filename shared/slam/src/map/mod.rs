//! The map: keyframes, map points, the covisibility graph and a keyframe database.
//!
//! Storage is two slabs indexed by id (`Vec<Option<_>>`, ids never reused) so ids stay valid
//! after culling and iteration order is deterministic (no hash maps anywhere: two runs with the
//! same input build the same map). Observations and covisibility weights are `BTreeMap`s for
//! the same reason.

mod covisibility;
mod database;
mod persist;
mod point;
mod replace;

pub use database::KeyframeDatabase;
pub use persist::MapDecodeError;
pub use point::MapPoint;

use crate::features::{Descriptor, Keypoint};
use nalgebra::{Isometry3, Point3, Vector3};
use std::collections::BTreeMap;

/// Index of a keyframe in the map.
pub type KeyFrameId = usize;
/// Index of a map point in the map.
pub type MapPointId = usize;

/// A keyframe: a frame kept in the map with its features, depth and map-point associations.
#[derive(Debug, Clone)]
pub struct KeyFrame {
    /// Its own id.
    pub id: KeyFrameId,
    /// Sequence number of the source frame (for keyframe events and SDD).
    pub frame_seq: u64,
    /// Dataset timestamp of the frame, seconds.
    pub timestamp: f64,
    /// World-to-camera pose.
    pub pose_cw: Isometry3<f64>,
    /// Keypoints (level-0 pixels).
    pub keypoints: Vec<Keypoint>,
    /// Descriptors, parallel to `keypoints`.
    pub descriptors: Vec<Descriptor>,
    /// Depth of each keypoint from the depth map at insertion, 0 if none.
    pub depth: Vec<f32>,
    /// Map point observed by each keypoint.
    pub map_points: Vec<Option<MapPointId>>,
    /// Covisibility weights: keyframe → number of shared map points (≥ threshold).
    pub covisibility: BTreeMap<KeyFrameId, usize>,
    /// Spanning-tree parent (the keyframe with most shared points at insertion).
    pub parent: Option<KeyFrameId>,
}

impl KeyFrame {
    /// Camera centre in world coordinates.
    pub fn center(&self) -> Vector3<f64> {
        self.pose_cw
            .inverse_transform_point(&Point3::origin())
            .coords
    }

    /// Number of associated map points that are still in `map` and observed by ≥ `min_obs`
    /// keyframes.
    pub fn tracked_points(&self, map: &Map, min_obs: usize) -> usize {
        self.map_points
            .iter()
            .flatten()
            .filter(|&&p| {
                map.point(p)
                    .is_some_and(|mp| mp.observations.len() >= min_obs)
            })
            .count()
    }

    /// Covisible keyframes sorted by decreasing weight (ties by id), at most `n`.
    pub fn best_covisible(&self, n: usize) -> Vec<KeyFrameId> {
        let mut v = Vec::new();
        self.best_covisible_into(n, &mut v);
        v.into_iter().map(|(k, _)| k).collect()
    }

    /// [`KeyFrame::best_covisible`] with the weights, into a reused buffer (cleared first).
    pub fn best_covisible_into(&self, n: usize, out: &mut Vec<(KeyFrameId, usize)>) {
        out.clear();
        out.extend(self.covisibility.iter().map(|(&k, &w)| (k, w)));
        out.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        out.truncate(n);
    }
}

/// The whole map.
#[derive(Debug, Clone, Default)]
pub struct Map {
    keyframes: Vec<Option<KeyFrame>>,
    points: Vec<Option<MapPoint>>,
    /// Points merged into another one by fusion: old id → the id that replaced it.
    replaced: BTreeMap<MapPointId, MapPointId>,
    /// Culled keyframes: id → (its parent then, T_keyframe_parent), so a pose stored relative
    /// to a culled keyframe still resolves through the spanning tree ([`Map::keyframe_pose`]).
    retired: BTreeMap<KeyFrameId, (KeyFrameId, Isometry3<f64>)>,
    /// Keyframe database (for a future loop closer / relocaliser).
    pub database: KeyframeDatabase,
    /// Scale ratio between pyramid levels (for scale prediction of points).
    pub scale_factor: f32,
    /// Number of pyramid levels.
    pub n_levels: usize,
}

impl Map {
    /// An empty map for features from a pyramid with these parameters.
    pub fn new(scale_factor: f32, n_levels: usize) -> Self {
        Self {
            scale_factor,
            n_levels,
            ..Default::default()
        }
    }

    /// Removes everything (after tracking was lost); ids keep increasing.
    pub fn clear(&mut self) {
        for k in &mut self.keyframes {
            *k = None;
        }
        for p in &mut self.points {
            *p = None;
        }
        self.replaced.clear();
        self.retired.clear();
        self.database.clear();
    }

    /// World-to-camera pose of keyframe `id` as the map holds it now: its own pose while it
    /// lives, else (culled) its pose relative to its parent at culling composed with the
    /// parent's current pose, recursively (ORB-SLAM3's trajectory saving through `mTcp`).
    /// `None` for an unknown id, a culled keyframe without parent or a cleared map.
    pub fn keyframe_pose(&self, id: KeyFrameId) -> Option<Isometry3<f64>> {
        let mut t = Isometry3::identity();
        let mut id = id;
        // A chain is at most as long as the number of culled keyframes.
        for _ in 0..=self.retired.len() {
            if let Some(k) = self.keyframe(id) {
                return Some(t * k.pose_cw);
            }
            let (parent, t_kp) = self.retired.get(&id)?;
            t *= t_kp;
            id = *parent;
        }
        None
    }

    /// Keyframe by id, if it still exists.
    pub fn keyframe(&self, id: KeyFrameId) -> Option<&KeyFrame> {
        self.keyframes.get(id).and_then(Option::as_ref)
    }

    /// Mutable keyframe by id.
    pub fn keyframe_mut(&mut self, id: KeyFrameId) -> Option<&mut KeyFrame> {
        self.keyframes.get_mut(id).and_then(Option::as_mut)
    }

    /// Map point by id, if it still exists.
    pub fn point(&self, id: MapPointId) -> Option<&MapPoint> {
        self.points.get(id).and_then(Option::as_ref)
    }

    /// Asks the CPU to start loading map point `id` into the cache (a hint with no effect on
    /// the result; nothing for an unknown id or off x86-64). Loops over many scattered points
    /// (the local map's frustum test) call it a few points ahead to hide the memory latency.
    #[inline]
    pub fn prefetch_point(&self, id: MapPointId) {
        #[cfg(target_arch = "x86_64")]
        if let Some(slot) = self.points.get(id) {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            let p = (slot as *const Option<MapPoint>).cast::<i8>();
            let size = std::mem::size_of::<Option<MapPoint>>();
            let mut off = 0;
            // SAFETY: SSE is part of the x86-64 baseline; a prefetch never faults and reads
            // nothing observable, and every address is inside the slot.
            unsafe {
                while off < size {
                    _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(off));
                    off += 64;
                }
                _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(size - 1));
            }
        }
    }

    /// Mutable map point by id.
    pub fn point_mut(&mut self, id: MapPointId) -> Option<&mut MapPoint> {
        self.points.get_mut(id).and_then(Option::as_mut)
    }

    /// Ids of the live keyframes in increasing order.
    pub fn keyframe_ids(&self) -> impl Iterator<Item = KeyFrameId> + '_ {
        self.keyframes
            .iter()
            .enumerate()
            .filter_map(|(i, k)| k.as_ref().map(|_| i))
    }

    /// Number of live keyframes.
    pub fn n_keyframes(&self) -> usize {
        self.keyframes.iter().flatten().count()
    }

    /// Number of live map points.
    pub fn n_points(&self) -> usize {
        self.points.iter().flatten().count()
    }

    /// Adds a keyframe (its `id` is overwritten) and registers it in the database.
    pub fn add_keyframe(&mut self, mut kf: KeyFrame) -> KeyFrameId {
        let id = self.keyframes.len();
        kf.id = id;
        self.keyframes.push(Some(kf));
        self.database.add(id);
        id
    }

    /// Creates a map point at `position` first seen by keypoint `idx` of keyframe `kf`.
    pub fn add_point(&mut self, position: Vector3<f64>, kf: KeyFrameId, idx: usize) -> MapPointId {
        let id = self.points.len();
        let descriptor = self
            .keyframe(kf)
            .and_then(|k| k.descriptors.get(idx).copied())
            .unwrap_or(Descriptor([0; 4]));
        self.points
            .push(Some(MapPoint::new(id, position, descriptor, kf)));
        self.add_observation(id, kf, idx);
        self.update_point(id);
        id
    }

    /// Records that keypoint `idx` of keyframe `kf` observes point `p` (both directions).
    pub fn add_observation(&mut self, p: MapPointId, kf: KeyFrameId, idx: usize) {
        let Some(k) = self.keyframe_mut(kf) else {
            return;
        };
        if let Some(slot) = k.map_points.get_mut(idx) {
            *slot = Some(p);
        } else {
            return;
        }
        if let Some(mp) = self.point_mut(p) {
            mp.observations.insert(kf, idx);
        }
    }

    /// Removes the observation of `p` by `kf`; deletes the point when fewer than 2 remain and
    /// it is not only just created (the caller decides via `min_obs`).
    pub fn erase_observation(&mut self, p: MapPointId, kf: KeyFrameId, min_obs: usize) {
        let mut idx = None;
        if let Some(mp) = self.point_mut(p) {
            idx = mp.observations.remove(&kf);
        }
        if let (Some(i), Some(k)) = (idx, self.keyframe_mut(kf)) {
            if k.map_points.get(i).copied().flatten() == Some(p) {
                k.map_points[i] = None;
            }
        }
        if self
            .point(p)
            .is_some_and(|mp| mp.observations.len() < min_obs)
        {
            self.erase_point(p);
        }
    }

    /// Deletes a map point and its associations in all keyframes.
    pub fn erase_point(&mut self, p: MapPointId) {
        let Some(mp) = self.points.get_mut(p).and_then(Option::take) else {
            return;
        };
        for (&kf, &i) in &mp.observations {
            if let Some(k) = self.keyframe_mut(kf) {
                if k.map_points.get(i).copied().flatten() == Some(p) {
                    k.map_points[i] = None;
                }
            }
        }
    }

    /// Deletes a keyframe: its observations, its covisibility links, its database entry.
    /// Points left with no observation are deleted.
    pub fn erase_keyframe(&mut self, id: KeyFrameId) {
        let Some(kf) = self.keyframes.get_mut(id).and_then(Option::take) else {
            return;
        };
        if let Some((p, parent)) = kf.parent.and_then(|p| Some((p, self.keyframe(p)?))) {
            self.retired
                .insert(id, (p, kf.pose_cw * parent.pose_cw.inverse()));
        }
        for p in kf.map_points.iter().flatten() {
            if let Some(mp) = self.point_mut(*p) {
                mp.observations.remove(&id);
                if mp.observations.is_empty() {
                    self.erase_point(*p);
                } else {
                    self.update_point(*p);
                }
            }
        }
        for &other in kf.covisibility.keys() {
            if let Some(k) = self.keyframe_mut(other) {
                k.covisibility.remove(&id);
                if k.parent == Some(id) {
                    k.parent = kf.parent;
                }
            }
        }
        // Children whose parent was this keyframe and that are not covisible with it.
        for k in self.keyframes.iter_mut().flatten() {
            if k.parent == Some(id) {
                k.parent = kf.parent;
            }
        }
        self.database.erase(id);
    }

    /// Recomputes a point's representative descriptor, viewing normal and distance range.
    pub fn update_point(&mut self, p: MapPointId) {
        let Some(mp) = self.point(p) else {
            return;
        };
        let mut descs = Vec::with_capacity(mp.observations.len());
        let mut normal = Vector3::zeros();
        let mut reference = None;
        for (&kf, &i) in &mp.observations {
            if let Some(k) = self.keyframe(kf) {
                if let Some(d) = k.descriptors.get(i) {
                    descs.push(*d);
                }
                let dir = mp.position - k.center();
                let n = dir.norm();
                if n > 0.0 {
                    normal += dir / n;
                }
                if reference.is_none() || kf == mp.reference_kf {
                    reference = Some((kf, i));
                }
            }
        }
        let scale = self.scale_factor.max(1.0) as f64;
        let levels = self.n_levels.max(1) as i32;
        let range = reference.and_then(|(kf, i)| {
            let k = self.keyframe(kf)?;
            let dist = (mp.position - k.center()).norm();
            let level = k.keypoints.get(i)?.level as i32;
            let max = dist * scale.powi(level);
            Some((max / scale.powi(levels - 1), max, kf))
        });
        let best = point::median_descriptor(&descs);
        if let Some(mp) = self.point_mut(p) {
            if let Some(d) = best {
                mp.descriptor = d;
            }
            if normal.norm() > 0.0 {
                mp.normal = normal.normalize();
            }
            if let Some((min, max, kf)) = range {
                mp.min_distance = min;
                mp.max_distance = max;
                mp.reference_kf = kf;
            }
        }
    }
}

#[cfg(test)]
mod tests;
