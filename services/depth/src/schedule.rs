//! Which frame the depth service infers next in realtime mode (depth on demand).
//!
//! The SLAM asks for the frames it needs (`slam/depth_requests`: keyframe candidates and a
//! frame to start a map from; the request carries the frame). The rule, in order:
//! 1. a requested frame inferred already (e.g. as a spare frame while the request was on its
//!    way) is dropped — its depth is published;
//! 2. the oldest waiting request is served;
//! 3. with no request waiting, the newest camera frame is inferred only when it is at least
//!    `spare_every` frames after the last inferred one (`depth.spare_every_frames`; 0 = never,
//!    1 = every frame the service can take, as with `--save-depth`), and never twice.
//!
//! Pure bookkeeping, no I/O: the depth service feeds it sequence numbers.

use std::collections::VecDeque;

/// Frames remembered as inferred (to drop duplicate requests).
const RECENT: usize = 64;

/// What to do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// Infer the waiting request at this index (of the slice given to [`DemandScheduler::next`]).
    Serve(usize),
    /// The request at this index was inferred already: drop it.
    Drop(usize),
    /// Infer the newest camera frame (spare time).
    Spare,
    /// Nothing to infer now.
    Idle,
}

/// The depth service's scheduling state: what it inferred recently.
#[derive(Debug, Clone)]
pub struct DemandScheduler {
    spare_every: u64,
    last_inferred: Option<u64>,
    recent: VecDeque<u64>,
}

impl DemandScheduler {
    /// A scheduler inferring an unrequested frame at most every `spare_every` frames
    /// (0 = requested frames only).
    pub fn new(spare_every: u64) -> Self {
        Self {
            spare_every,
            last_inferred: None,
            recent: VecDeque::with_capacity(RECENT),
        }
    }

    /// The next job given the waiting requests (sequence numbers, arrival order) and the
    /// newest camera frame at hand, if any.
    pub fn next(&self, requests: &[u64], newest_frame: Option<u64>) -> Next {
        if let Some(i) = requests.iter().position(|&s| self.inferred(s)) {
            return Next::Drop(i);
        }
        if !requests.is_empty() {
            return Next::Serve(0);
        }
        match newest_frame {
            Some(seq) if self.spare_due(seq) => Next::Spare,
            _ => Next::Idle,
        }
    }

    /// True when frame `seq` was inferred (among the last [`RECENT`]).
    pub fn inferred(&self, seq: u64) -> bool {
        self.recent.contains(&seq)
    }

    /// Records that frame `seq` was inferred.
    pub fn done(&mut self, seq: u64) {
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(seq);
        self.last_inferred = Some(self.last_inferred.map_or(seq, |l| l.max(seq)));
    }

    fn spare_due(&self, seq: u64) -> bool {
        if self.spare_every == 0 || self.inferred(seq) {
            return false;
        }
        match self.last_inferred {
            None => true,
            // A camera restart may go back in seq: treat an older frame as due.
            Some(last) => seq < last || seq - last >= self.spare_every,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_come_before_spare_frames_oldest_first() {
        let s = DemandScheduler::new(1);
        // Frame 40 is newest and due as a spare frame, but two requests wait.
        assert_eq!(s.next(&[37, 39], Some(40)), Next::Serve(0));
        assert_eq!(s.next(&[], Some(40)), Next::Spare);
    }

    #[test]
    fn a_request_for_an_inferred_frame_is_dropped_not_inferred_again() {
        let mut s = DemandScheduler::new(3);
        s.done(10);
        assert_eq!(s.next(&[12, 10], Some(13)), Next::Drop(1));
        assert_eq!(s.next(&[12], Some(13)), Next::Serve(0));
        s.done(12);
        assert_eq!(s.next(&[12], None), Next::Drop(0));
    }

    #[test]
    fn spare_frames_are_spaced_and_never_repeated() {
        let mut s = DemandScheduler::new(3);
        assert_eq!(s.next(&[], Some(5)), Next::Spare, "the first frame is due");
        s.done(5);
        assert_eq!(s.next(&[], Some(5)), Next::Idle, "never twice");
        assert_eq!(s.next(&[], Some(7)), Next::Idle, "2 frames after the last");
        assert_eq!(s.next(&[], Some(8)), Next::Spare);
        // A served request counts as the last inferred frame.
        s.done(9);
        assert_eq!(s.next(&[], Some(11)), Next::Idle);
        assert_eq!(s.next(&[], Some(12)), Next::Spare);
        assert_eq!(s.next(&[], None), Next::Idle);
    }

    #[test]
    fn zero_spare_infers_requested_frames_only() {
        let mut s = DemandScheduler::new(0);
        assert_eq!(s.next(&[], Some(100)), Next::Idle);
        assert_eq!(s.next(&[100], Some(100)), Next::Serve(0));
        s.done(100);
        assert_eq!(s.next(&[], Some(200)), Next::Idle);
    }

    #[test]
    fn every_frame_with_spare_one() {
        let mut s = DemandScheduler::new(1);
        for seq in 0..10 {
            assert_eq!(s.next(&[], Some(seq)), Next::Spare);
            s.done(seq);
        }
        // A restarted camera going back in seq is served, not starved.
        assert_eq!(s.next(&[], Some(3)), Next::Idle, "3 was inferred");
        let mut t = DemandScheduler::new(4);
        t.done(50);
        assert_eq!(t.next(&[], Some(2)), Next::Spare);
    }
}
