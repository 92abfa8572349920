//! Keyframe database: the place where a place-recognition index (bag of words) would live.
//!
//! Loop closing is out of scope (as in the paper), but the map keeps every keyframe registered
//! here so a relocaliser/loop detector can be added by giving [`KeyframeDatabase`] an inverted
//! index (word → keyframes) and a query method, without touching tracking or mapping.

use super::KeyFrameId;
use std::collections::BTreeSet;

/// The set of keyframes available to place recognition.
#[derive(Debug, Clone, Default)]
pub struct KeyframeDatabase {
    entries: BTreeSet<KeyFrameId>,
}

impl KeyframeDatabase {
    /// Registers a keyframe.
    pub fn add(&mut self, kf: KeyFrameId) {
        self.entries.insert(kf);
    }

    /// Forgets a culled keyframe.
    pub fn erase(&mut self, kf: KeyFrameId) {
        self.entries.remove(&kf);
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// Registered keyframes in increasing id order.
    pub fn keyframes(&self) -> impl Iterator<Item = KeyFrameId> + '_ {
        self.entries.iter().copied()
    }

    /// Number of registered keyframes.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True when nothing is registered.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}
