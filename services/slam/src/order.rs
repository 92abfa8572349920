//! When a received frame is tracked: the SLAM service's per-frame ordering rules, apart from
//! the receive loop in `main.rs` and from what tracking a frame produces ([`crate::pipeline`]).
//!
//! - **Resent frames** (lockstep): the camera re-publishes a frame whose acknowledgements are
//!   late (`ipc.lockstep_resend_ms`, e.g. while the depth service waits for learning). A frame
//!   tracked already is acknowledged again, not tracked (and written) a second time: a
//!   duplicate would shift every later pose of an index-associated KITTI trajectory
//!   ([`ResendFilter`]).
//! - **Lockstep depth**: wait up to the timeout for the frame's own depth map; depth comes in
//!   frame order, so a later frame's map means this frame's was lost and waiting longer cannot
//!   help ([`depth_wait_is_over`]).
//! - **Held frames** (realtime): while the tracker has no map, frames are held until one has
//!   its own depth ([`crate::held`]); then they are tracked in order.

use crate::held::HeldFrames;
use crate::pipeline::{DepthUse, Pipeline};
use sol_messages::FrameHeader;
use sol_runtime::lockstep::Acker;
use sol_runtime::service::ServiceContext;
use sol_slam::TrackingState;
use std::time::{Duration, Instant};

/// Remembers the newest frame tracked by this instance; a frame at or before it is a resend.
#[derive(Debug, Clone, Copy, Default)]
pub struct ResendFilter {
    last: Option<u64>,
}

impl ResendFilter {
    /// True (and remembered) for a frame newer than every frame seen; false for a resend.
    pub fn is_new(&mut self, seq: u64) -> bool {
        if self.last.is_some_and(|last| seq <= last) {
            return false;
        }
        self.last = Some(seq);
        true
    }
}

/// Lockstep: the wait for frame `wanted`'s depth is over once a map for it or for a later
/// frame (depth comes in frame order: `wanted`'s was lost) has arrived.
pub fn depth_wait_is_over(received: u64, wanted: u64) -> bool {
    received >= wanted
}

/// The ordering state of the service: acknowledgements, held frames, resends.
pub struct FrameOrder {
    /// Lockstep acknowledgements (`None` in realtime).
    acker: Option<Acker>,
    /// Frames held for their depth (realtime only).
    held: Option<HeldFrames>,
    resent: ResendFilter,
    /// Lockstep: longest wait for a frame's depth.
    depth_timeout: Duration,
}

impl FrameOrder {
    /// Lockstep (`acker` given) or realtime ordering; `held_capacity` frames are held at most
    /// (realtime), `depth_timeout` is the lockstep wait for a frame's depth.
    pub fn new(acker: Option<Acker>, held_capacity: usize, depth_timeout: Duration) -> Self {
        let held = acker.is_none().then(|| HeldFrames::new(held_capacity));
        Self {
            acker,
            held,
            resent: ResendFilter::default(),
            depth_timeout,
        }
    }

    /// Tracks (or holds) the received frame `hdr`/`pixels` in order.
    pub fn on_frame(
        &mut self,
        ctx: &mut ServiceContext,
        p: &mut Pipeline,
        hdr: FrameHeader,
        pixels: &[u8],
    ) -> anyhow::Result<()> {
        if !self.resent.is_new(hdr.seq) {
            ctx.stats.add("frames_resent_skipped", 1);
            return self.ack(hdr.seq);
        }
        p.ring.drain(&mut p.ports.depth)?;
        if self.acker.is_some() && p.ring.maps.iter().all(|m| m.seq != hdr.seq) {
            self.wait_for_depth(ctx, p, hdr.seq)?;
        }
        let Some(h) = self.held.as_mut() else {
            p.process(ctx, &hdr, pixels, DepthUse::Normal)?;
            return self.ack(hdr.seq);
        };
        let needs_map = matches!(
            p.tracker.state(),
            TrackingState::NotInitialised | TrackingState::Lost
        );
        if h.is_empty() && !needs_map {
            return p.process(ctx, &hdr, pixels, DepthUse::Normal);
        }
        // No map (never had one, or the lost one was dropped): hold the frame and ask for its
        // depth; once a held frame has its own depth, the map starts there and every held
        // frame is tracked in order.
        if let Some(given_up) = h.hold(hdr, pixels) {
            ctx.stats.add("frames_held_given_up", 1);
            p.process(ctx, &given_up.header, &given_up.pixels, DepthUse::Withheld)?;
            h.recycle(given_up);
        }
        ctx.stats.add("frames_held", 1);
        if let Some(d) = p.demand.as_mut() {
            d.request_init(ctx, &p.ring, h, &hdr, pixels)?;
        }
        release_held(ctx, p, h)
    }

    /// End of the run: frames still held are tracked with what depth there is.
    pub fn finish(&mut self, ctx: &mut ServiceContext, p: &mut Pipeline) -> anyhow::Result<()> {
        let Some(h) = self.held.as_mut() else {
            return Ok(());
        };
        p.ring.drain(&mut p.ports.depth)?;
        release_held(ctx, p, h)?;
        while let Some(f) = h.pop() {
            p.process(ctx, &f.header, &f.pixels, DepthUse::Normal)?;
            h.recycle(f);
        }
        Ok(())
    }

    fn ack(&mut self, seq: u64) -> anyhow::Result<()> {
        if let Some(a) = self.acker.as_mut() {
            a.ack(seq)?;
        }
        Ok(())
    }

    /// Lockstep: waits for frame `seq`'s depth map ([`depth_wait_is_over`]), up to the timeout.
    fn wait_for_depth(
        &self,
        ctx: &mut ServiceContext,
        p: &mut Pipeline,
        seq: u64,
    ) -> anyhow::Result<()> {
        let deadline = Instant::now() + self.depth_timeout;
        while Instant::now() < deadline && ctx.running() {
            if let Some(d) = p.ports.depth.recv_timeout(ctx.poll_interval())? {
                let got = d.header().frame_seq;
                p.ring.push(d.header(), d.payload());
                if depth_wait_is_over(got, seq) {
                    break;
                }
            }
        }
        Ok(())
    }
}

/// Tracks the held frames once one has its own depth: the older ones without depth (no
/// pose), that one (it starts the map) and the newer ones in order.
fn release_held(
    ctx: &mut ServiceContext,
    p: &mut Pipeline,
    held: &mut HeldFrames,
) -> anyhow::Result<()> {
    let Some(first) = held.first_with_depth(&p.ring) else {
        return Ok(());
    };
    for i in 0.. {
        let Some(f) = held.pop() else {
            break;
        };
        let depth_use = if i < first {
            DepthUse::Withheld
        } else {
            DepthUse::Normal
        };
        p.process(ctx, &f.header, &f.pixels, depth_use)?;
        held.recycle(f);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A resend (the same or an older frame) is not new; the first and every later frame are.
    #[test]
    fn resent_frames_are_recognised() {
        let mut f = ResendFilter::default();
        assert!(f.is_new(0));
        assert!(!f.is_new(0), "the same frame again");
        assert!(f.is_new(1));
        assert!(f.is_new(5), "a gap is not a resend");
        assert!(!f.is_new(3), "older than the newest");
        assert!(!f.is_new(5));
        assert!(f.is_new(6));
    }

    /// The lockstep wait ends at the frame's own map or a later one, never at an earlier one.
    #[test]
    fn the_depth_wait_ends_at_this_or_a_later_frame() {
        assert!(!depth_wait_is_over(4, 5));
        assert!(depth_wait_is_over(5, 5));
        assert!(
            depth_wait_is_over(9, 5),
            "a later map: this frame's was lost"
        );
    }
}
