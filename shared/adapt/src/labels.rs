//! Segmentation labels of a keyframe pair, made on the learner's thread.
//!
//! SDD needs the keyframe's semantic classes and DCE both frames' instance ids. Segmenting a
//! frame costs about as much CPU as a learning step, and only the learner uses the labels, so
//! it is learner work: the depth service hands the learner the pair's full-resolution frames
//! ([`FullFrame`]) and the learner segments them with its own [`FrameLabeller`], in the
//! learner's scheduling class. The inference thread then only ever infers depth, so the
//! SLAM's depth requests never wait behind a segmentation (on KITTI-07 in real time they did:
//! requests waited up to 0.34 s, keyframes came a third less often and tracking was lost at
//! the first turn).
//!
//! A keyframe is the neighbour of the next pair: [`LabelCache`] keeps the labels of the last
//! few frames segmented so none is segmented twice.

use sol_networks::PixelLayout;
use std::collections::VecDeque;

/// A camera frame at its full resolution, owned (copied out of shared memory).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FullFrame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixel layout of `pixels`.
    pub layout: PixelLayout,
    /// Packed rows, no padding.
    pub pixels: Vec<u8>,
}

/// Labels of one frame at the network's input resolution.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameLabels {
    /// Semantic class per pixel (SDD densifies per class).
    pub classes: Vec<u8>,
    /// Instance id per pixel, 0 = none (DCE compares instances across the pair).
    pub instances: Vec<u8>,
}

/// Segments full-resolution frames into network-resolution labels. Built on the learner's
/// thread (so a kernel pool it makes inherits the learner's scheduling class).
pub trait FrameLabeller {
    /// Labels of `frame`, written into `out` (its buffers are reused).
    fn label(&mut self, frame: &FullFrame, out: &mut FrameLabels) -> Result<(), String>;
}

/// The labels of the frames segmented or used most recently, by sequence number (the least
/// recently used leave first).
#[derive(Debug)]
pub struct LabelCache {
    entries: VecDeque<(u64, FrameLabels)>,
    capacity: usize,
}

/// Frames whose labels are kept: the last keyframe (the next pair's neighbour) and a few
/// before it, for pairs that skip a gated keyframe.
pub const LABEL_CACHE_FRAMES: usize = 4;

impl Default for LabelCache {
    fn default() -> Self {
        Self::new(LABEL_CACHE_FRAMES)
    }
}

impl LabelCache {
    /// An empty cache of `capacity` frames (at least one).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            entries: VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    /// The labels of frame `seq`, if kept.
    pub fn get(&self, seq: u64) -> Option<&FrameLabels> {
        self.entries.iter().find(|(s, _)| *s == seq).map(|(_, l)| l)
    }

    /// Labels of frame `seq`: the kept ones, else `frame` segmented by `labeller` (and kept);
    /// `Ok(None)` when neither is there. `made` is set when a segmentation ran.
    pub fn get_or_label(
        &mut self,
        seq: u64,
        frame: Option<&FullFrame>,
        labeller: &mut dyn FrameLabeller,
        made: &mut bool,
    ) -> Result<Option<&FrameLabels>, String> {
        *made = false;
        if let Some(i) = self.entries.iter().position(|(s, _)| *s == seq) {
            // Used again: the newest to keep.
            if let Some(hit) = self.entries.remove(i) {
                self.entries.push_back(hit);
            }
            return Ok(self.entries.back().map(|(_, l)| l));
        }
        let Some(frame) = frame else {
            return Ok(None);
        };
        // The oldest entry's buffers are reused for the new labels.
        let mut labels = match self.entries.len() == self.capacity {
            true => self.entries.pop_front().map(|(_, l)| l).unwrap_or_default(),
            false => FrameLabels::default(),
        };
        labeller.label(frame, &mut labels)?;
        *made = true;
        self.entries.push_back((seq, labels));
        Ok(self.entries.back().map(|(_, l)| l))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Labels every pixel with the frame's first byte and counts its calls.
    struct FirstByte {
        calls: usize,
    }

    impl FrameLabeller for FirstByte {
        fn label(&mut self, frame: &FullFrame, out: &mut FrameLabels) -> Result<(), String> {
            self.calls += 1;
            let v = *frame.pixels.first().ok_or("empty frame")?;
            out.classes.clear();
            out.classes.resize(4, v);
            out.instances.clear();
            out.instances.resize(4, v / 2);
            Ok(())
        }
    }

    fn frame(v: u8) -> FullFrame {
        FullFrame {
            width: 2,
            height: 1,
            layout: PixelLayout::Gray8,
            pixels: vec![v, v],
        }
    }

    #[test]
    fn a_frame_is_segmented_once_and_its_labels_reused() {
        let mut cache = LabelCache::new(2);
        let mut seg = FirstByte { calls: 0 };
        let mut made = false;
        let l = cache
            .get_or_label(7, Some(&frame(9)), &mut seg, &mut made)
            .unwrap()
            .cloned();
        assert!(made);
        assert_eq!(l.unwrap().classes, vec![9; 4]);
        // The next pair's neighbour: no frame needed, no second segmentation.
        let l = cache.get_or_label(7, None, &mut seg, &mut made).unwrap();
        assert_eq!(l.unwrap().instances, vec![4; 4]);
        assert!(!made);
        assert_eq!(seg.calls, 1);
    }

    #[test]
    fn the_oldest_labels_leave_first_and_a_missing_frame_is_none() {
        let mut cache = LabelCache::new(2);
        let mut seg = FirstByte { calls: 0 };
        let mut made = false;
        for (seq, v) in [(1, 10), (2, 20), (3, 30)] {
            cache
                .get_or_label(seq, Some(&frame(v)), &mut seg, &mut made)
                .unwrap();
        }
        assert!(cache.get(1).is_none());
        assert_eq!(cache.get(2).unwrap().classes, vec![20; 4]);
        assert_eq!(cache.get(3).unwrap().classes, vec![30; 4]);
        assert!(cache
            .get_or_label(1, None, &mut seg, &mut made)
            .unwrap()
            .is_none());
    }

    #[test]
    fn labels_used_again_stay_longest() {
        let mut cache = LabelCache::new(2);
        let mut seg = FirstByte { calls: 0 };
        let mut made = false;
        for seq in [1, 2] {
            cache
                .get_or_label(seq, Some(&frame(seq as u8)), &mut seg, &mut made)
                .unwrap();
        }
        cache.get_or_label(1, None, &mut seg, &mut made).unwrap();
        cache
            .get_or_label(3, Some(&frame(3)), &mut seg, &mut made)
            .unwrap();
        assert!(cache.get(1).is_some(), "1 was used after 2");
        assert!(cache.get(2).is_none());
    }

    #[test]
    fn a_failed_segmentation_is_an_error_and_keeps_nothing() {
        let mut cache = LabelCache::new(2);
        let mut seg = FirstByte { calls: 0 };
        let mut made = false;
        let empty = FullFrame {
            pixels: Vec::new(),
            ..frame(0)
        };
        assert!(cache
            .get_or_label(5, Some(&empty), &mut seg, &mut made)
            .is_err());
        assert!(cache.get(5).is_none());
    }
}
