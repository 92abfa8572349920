//! Merging two map points that are the same landmark (ORB-SLAM's `MapPoint::Replace`), and the
//! record that lets holders of an old id (the tracker's last frame) follow it to the survivor.

use super::{KeyFrameId, Map, MapPointId};

/// Longest replacement chain [`Map::resolve`] follows (a chain is as long as the number of
/// times a survivor was itself replaced; the bound only guards against a cycle).
const MAX_CHAIN: usize = 64;

impl Map {
    /// Replaces point `old` by `new`: every keyframe observing `old` observes `new` at the same
    /// keypoint instead (a keyframe that already observes `new` elsewhere just drops `old`'s
    /// keypoint), `new` takes over `old`'s visible/found counts and gets its representative
    /// descriptor recomputed, `old` is deleted and recorded as replaced by `new`. Returns the
    /// keyframes whose associations changed (their covisibility is for the caller to update).
    /// Nothing happens when either point is gone or both are the same.
    pub fn replace_point(&mut self, old: MapPointId, new: MapPointId) -> Vec<KeyFrameId> {
        let mut touched = Vec::new();
        if old == new || self.point(new).is_none() {
            return touched;
        }
        let Some(gone) = self.points.get_mut(old).and_then(Option::take) else {
            return touched;
        };
        for (&kf, &idx) in &gone.observations {
            let already = self
                .point(new)
                .is_some_and(|p| p.observations.contains_key(&kf));
            let Some(k) = self.keyframe_mut(kf) else {
                continue;
            };
            let Some(slot) = k.map_points.get_mut(idx) else {
                continue;
            };
            if *slot != Some(old) {
                continue;
            }
            touched.push(kf);
            if already {
                *slot = None;
            } else {
                *slot = Some(new);
                if let Some(p) = self.point_mut(new) {
                    p.observations.insert(kf, idx);
                }
            }
        }
        if let Some(p) = self.point_mut(new) {
            p.visible = p.visible.saturating_add(gone.visible);
            p.found = p.found.saturating_add(gone.found);
        }
        self.replaced.insert(old, new);
        self.update_point(new);
        touched
    }

    /// The live point `p` stands for: `p` itself while it exists, else the point it was
    /// (transitively) replaced by; `None` for a point deleted without replacement.
    pub fn resolve(&self, p: MapPointId) -> Option<MapPointId> {
        let mut id = p;
        for _ in 0..MAX_CHAIN {
            if self.point(id).is_some() {
                return Some(id);
            }
            id = *self.replaced.get(&id)?;
        }
        None
    }

    /// Rewrites associations held outside the map (a frame's keypoint → point) after fusion:
    /// a replaced point becomes its survivor unless another keypoint already holds that one
    /// (then the slot is emptied: a point is observed once per frame); a point deleted without
    /// replacement is left for the caller's liveness checks. ORB-SLAM3's
    /// `Tracking::CheckReplacedInLastFrame`. Returns how many slots changed.
    pub fn follow_replaced(&self, slots: &mut [Option<MapPointId>]) -> usize {
        if self.replaced.is_empty() {
            return 0;
        }
        let mut changed = 0;
        for i in 0..slots.len() {
            let Some(p) = slots[i] else {
                continue;
            };
            if self.point(p).is_some() || !self.replaced.contains_key(&p) {
                continue;
            }
            let survivor = self.resolve(p);
            slots[i] = survivor.filter(|s| !slots.contains(&Some(*s)));
            changed += 1;
        }
        changed
    }

    /// Number of points replaced by another one since the map was created or cleared.
    pub fn n_replaced(&self) -> usize {
        self.replaced.len()
    }
}
