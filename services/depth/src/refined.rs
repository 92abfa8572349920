//! Keyframe → the first inference whose refiners learned from it: one of `report.json`'s
//! end-to-end latency paths (`realtime.latency_paths`), and the end of the keyframe's flow in
//! a trace (`sol run --trace`).
//!
//! A keyframe "taught" the refiners once a learning step of its job (or a replay step it was
//! the newest sample of) was reported before a weights snapshot, and that snapshot was swapped
//! in; the path ends at the next inference. With the regression guard a snapshot can be the
//! accepted older state rather than the newest steps: such a keyframe counts at the first
//! swap after its step, an early bound.

use sol_ipc::clock::monotonic_ns;
use sol_ipc::stats::{histogram, SharedHistogram};
use sol_messages::depth_histograms::KEYFRAME_TO_REFINED;
use std::collections::VecDeque;

/// Keyframes remembered at most in each stage (a keyframe or two per second against a swap
/// every few seconds at most); the oldest goes first.
const KEEP: usize = 64;

/// Keyframes on their way from event to refiners in use.
pub struct RefinedLatency {
    /// `(keyframe seq, publish_ns)` of keyframe events not yet in use.
    published: VecDeque<(u64, u64)>,
    /// Keyframes with a step since the last snapshot.
    learned: Vec<u64>,
    /// Keyframes behind a snapshot not yet swapped in.
    in_snapshot: Vec<u64>,
    /// Keyframes behind the refiners just swapped in, until the next inference.
    swapped: Vec<u64>,
    hist: SharedHistogram,
}

impl Default for RefinedLatency {
    fn default() -> Self {
        Self::new()
    }
}

fn push_bounded<T>(v: &mut Vec<T>, x: T) {
    if v.len() == KEEP {
        v.remove(0);
    }
    v.push(x);
}

impl RefinedLatency {
    /// Empty, recording into the `keyframe_to_refined_inference` histogram of the stats file.
    pub fn new() -> Self {
        Self {
            published: VecDeque::with_capacity(KEEP),
            learned: Vec::with_capacity(KEEP),
            in_snapshot: Vec::with_capacity(KEEP),
            swapped: Vec::with_capacity(KEEP),
            hist: histogram(KEYFRAME_TO_REFINED),
        }
    }

    /// A keyframe event arrived, published by the SLAM at `publish_ns`.
    pub fn on_keyframe(&mut self, seq: u64, publish_ns: u64) {
        if self.published.iter().any(|(s, _)| *s == seq) {
            return;
        }
        if self.published.len() == KEEP {
            self.published.pop_front();
        }
        self.published.push_back((seq, publish_ns));
    }

    /// A learning step on `keyframe_seq`'s job (or replay with it the newest) was reported.
    pub fn on_step(&mut self, keyframe_seq: u64) {
        let waiting = self.published.iter().any(|(s, _)| *s == keyframe_seq);
        if waiting && !self.learned.contains(&keyframe_seq) {
            push_bounded(&mut self.learned, keyframe_seq);
        }
    }

    /// The learner sent a weights snapshot: the keyframes learned so far are in it.
    pub fn on_snapshot(&mut self) {
        for s in self.learned.drain(..) {
            if !self.in_snapshot.contains(&s) {
                if self.in_snapshot.len() == KEEP {
                    self.in_snapshot.remove(0);
                }
                self.in_snapshot.push(s);
            }
        }
    }

    /// The newest snapshot was swapped into the network; calls `flow` with each keyframe
    /// whose steps it holds (the trace's refiner-swap span).
    pub fn on_swap(&mut self, mut flow: impl FnMut(u64)) {
        for s in self.in_snapshot.drain(..) {
            flow(s);
            if !self.swapped.contains(&s) {
                push_bounded(&mut self.swapped, s);
            }
        }
    }

    /// An inference ran with the current refiners: records keyframe publish → now for every
    /// keyframe they learned from that had not been in use yet, calling `flow` with each.
    pub fn on_inference(&mut self, mut flow: impl FnMut(u64)) {
        if self.swapped.is_empty() {
            return;
        }
        let now = monotonic_ns();
        for s in self.swapped.drain(..) {
            let Some(i) = self.published.iter().position(|(p, _)| *p == s) else {
                continue;
            };
            let (_, published) = self.published.remove(i).unwrap_or_default();
            if let Ok(mut h) = self.hist.lock() {
                h.record(now.saturating_sub(published));
            }
            flow(s);
        }
    }

    /// Values recorded so far.
    #[cfg(test)]
    fn count(&self) -> u64 {
        self.hist.lock().map_or(0, |h| h.count())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_keyframe_counts_once_at_the_first_inference_after_its_snapshot_is_swapped_in() {
        let mut r = RefinedLatency::new();
        let t0 = monotonic_ns();
        r.on_keyframe(10, t0);
        r.on_keyframe(12, t0);
        r.on_step(10);
        r.on_step(99); // not a keyframe event seen here: ignored
        let mut flows = Vec::new();
        // Swapped before the snapshot with its step arrived: nothing yet.
        r.on_swap(|s| flows.push(s));
        r.on_inference(|s| flows.push(s));
        assert_eq!(r.count(), 0);
        r.on_snapshot();
        r.on_step(12); // after the snapshot: belongs to the next one
        r.on_inference(|s| flows.push(s)); // the snapshot is not in use yet
        assert_eq!(r.count(), 0);
        r.on_swap(|s| flows.push(s));
        r.on_inference(|s| flows.push(s));
        assert_eq!(r.count(), 1);
        assert_eq!(flows, vec![10, 10]);
        // More steps of keyframe 10 later: already in use, not counted again.
        r.on_step(10);
        r.on_snapshot();
        r.on_swap(|_| {});
        r.on_inference(|_| {});
        assert_eq!(r.count(), 2, "keyframe 12 arrives with that swap");
        r.on_inference(|_| {});
        assert_eq!(r.count(), 2);
    }
}
