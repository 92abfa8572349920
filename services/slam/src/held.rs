//! Frames held at the start of a map: until the tracker has a map, a realtime frame is not
//! tracked without depth (it would get no pose) but held, a copy of its pixels, until one of
//! the held frames has its own depth map. That frame starts the map with depth that matches
//! its image (not a newer frame with an older map), and the frames after it are tracked in
//! order, so every frame from the first one on gets a pose as soon as depth exists.
//!
//! Bounded: at most `capacity` frames (`slam.keyframe_depth_wait_frames`) are held; the
//! oldest beyond it is given up (tracked without depth: no pose, as before). Buffers are
//! reused. Only while the tracker has no map: never initialised (start of a run, or a
//! restart without a saved map), or lost with its map dropped, when a new map must start
//! (without the request, a depth service that infers few spare frames left a restarted SLAM
//! lost for the rest of a loaded run). A tracker that is only recently lost keeps its
//! recovery cascade on live frames.

use crate::demand::DepthRing;
use sol_messages::FrameHeader;
use std::collections::VecDeque;

/// One held frame: its header and a copy of its payload.
pub struct HeldFrame {
    /// The frame's header as published.
    pub header: FrameHeader,
    /// The frame's pixels as published.
    pub pixels: Vec<u8>,
}

/// The held frames, oldest first, and spare buffers.
pub struct HeldFrames {
    frames: VecDeque<HeldFrame>,
    spare: Vec<Vec<u8>>,
    capacity: usize,
}

impl HeldFrames {
    /// Holds at most `capacity` frames (at least one).
    pub fn new(capacity: usize) -> Self {
        Self {
            frames: VecDeque::new(),
            spare: Vec::new(),
            capacity: capacity.max(1),
        }
    }

    /// True when no frame is held.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// True when frame `seq` is held.
    pub fn contains(&self, seq: u64) -> bool {
        self.frames.iter().any(|f| f.header.seq == seq)
    }

    /// Holds a copy of a frame; returns the oldest one when that made the hold overflow.
    pub fn hold(&mut self, header: FrameHeader, pixels: &[u8]) -> Option<HeldFrame> {
        let evicted = if self.frames.len() >= self.capacity {
            self.frames.pop_front()
        } else {
            None
        };
        let mut buf = self.spare.pop().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(pixels);
        self.frames.push_back(HeldFrame {
            header,
            pixels: buf,
        });
        evicted
    }

    /// Position of the oldest held frame whose own, usable depth map is in `ring` (the one
    /// to start the map from); `None` while none has its depth yet.
    pub fn first_with_depth(&self, ring: &DepthRing) -> Option<usize> {
        self.frames
            .iter()
            .position(|f| ring.exact(f.header.seq).and_then(|m| m.view()).is_some())
    }

    /// Takes the oldest held frame (give its buffer back with [`HeldFrames::recycle`]).
    pub fn pop(&mut self) -> Option<HeldFrame> {
        self.frames.pop_front()
    }

    /// Returns a frame's buffer for reuse.
    pub fn recycle(&mut self, frame: HeldFrame) {
        if self.spare.len() < self.capacity {
            self.spare.push(frame.pixels);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sol_messages::DepthHeader;

    fn frame(seq: u64) -> FrameHeader {
        FrameHeader {
            seq,
            ..Default::default()
        }
    }

    fn depth(ring: &mut DepthRing, seq: u64) {
        let h = DepthHeader {
            frame_seq: seq,
            width: 2,
            height: 1,
            ..Default::default()
        };
        ring.push(&h, &[1.0, 2.0]);
    }

    #[test]
    fn the_oldest_frame_with_its_own_depth_starts_the_map() {
        let mut held = HeldFrames::new(3);
        let mut ring = DepthRing::default();
        for seq in 0..3 {
            assert!(held.hold(frame(seq), &[seq as u8; 4]).is_none());
        }
        assert_eq!(held.first_with_depth(&ring), None);
        depth(&mut ring, 7);
        assert_eq!(held.first_with_depth(&ring), None, "not a held frame's map");
        depth(&mut ring, 2);
        depth(&mut ring, 1);
        assert_eq!(held.first_with_depth(&ring), Some(1));
        let f = held.pop().unwrap();
        assert_eq!((f.header.seq, f.pixels.as_slice()), (0, &[0u8; 4][..]));
        held.recycle(f);
        assert!(held.contains(1) && held.contains(2) && !held.contains(0));
    }

    #[test]
    fn the_hold_is_bounded_and_gives_up_the_oldest() {
        let mut held = HeldFrames::new(2);
        assert!(held.hold(frame(0), &[0]).is_none());
        assert!(held.hold(frame(1), &[1]).is_none());
        let given_up = held.hold(frame(2), &[2]).unwrap();
        assert_eq!(given_up.header.seq, 0);
        held.recycle(given_up);
        // The recycled buffer is reused and refilled.
        held.pop();
        assert!(held.hold(frame(3), &[3, 3]).is_none());
        let seqs: Vec<u64> = std::iter::from_fn(|| held.pop().map(|f| f.header.seq)).collect();
        assert_eq!(seqs, [2, 3]);
        assert!(held.is_empty());
    }
}
