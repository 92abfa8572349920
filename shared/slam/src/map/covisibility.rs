//! The covisibility graph: keyframes sharing at least a threshold of map points are linked.

use super::{KeyFrameId, Map};
use std::collections::BTreeMap;

/// Keyframes sharing at least this many points are linked (ORB-SLAM: 15).
pub const COVISIBILITY_THRESHOLD: usize = 15;

impl Map {
    /// Shared-point counts of keyframe `id` with every other keyframe.
    pub fn shared_counts(&self, id: KeyFrameId) -> BTreeMap<KeyFrameId, usize> {
        let mut counts = BTreeMap::new();
        let Some(kf) = self.keyframe(id) else {
            return counts;
        };
        for p in kf.map_points.iter().flatten() {
            if let Some(mp) = self.point(*p) {
                for &other in mp.observations.keys() {
                    if other != id {
                        *counts.entry(other).or_insert(0) += 1;
                    }
                }
            }
        }
        counts
    }

    /// Recomputes the covisibility links of `id` (both directions) and, if unset, its parent.
    /// When no keyframe reaches the threshold the best one is still linked (ORB-SLAM rule).
    pub fn update_connections(&mut self, id: KeyFrameId) {
        let counts = self.shared_counts(id);
        let best = counts
            .iter()
            .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
            .map(|(&k, &w)| (k, w));
        let mut links: BTreeMap<KeyFrameId, usize> = counts
            .iter()
            .filter(|(_, &w)| w >= COVISIBILITY_THRESHOLD)
            .map(|(&k, &w)| (k, w))
            .collect();
        if links.is_empty() {
            if let Some((k, w)) = best {
                links.insert(k, w);
            }
        }
        // Drop stale reverse links.
        let old: Vec<KeyFrameId> = self
            .keyframe(id)
            .map(|k| k.covisibility.keys().copied().collect())
            .unwrap_or_default();
        for o in old {
            if !links.contains_key(&o) {
                if let Some(k) = self.keyframe_mut(o) {
                    k.covisibility.remove(&id);
                }
            }
        }
        for (&k, &w) in &links {
            if let Some(other) = self.keyframe_mut(k) {
                other.covisibility.insert(id, w);
            }
        }
        if let Some(kf) = self.keyframe_mut(id) {
            kf.covisibility = links;
            if kf.parent.is_none() {
                kf.parent = best.map(|b| b.0).filter(|&b| b < id);
            }
        }
    }
}
