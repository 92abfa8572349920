//! Local mapping, on its own thread: for each new keyframe, cull recent points, triangulate
//! points where depth is missing, fuse duplicate points with the covisible keyframes, run local
//! BA, cull redundant keyframes (ORB-SLAM3's `LocalMapping::Run` order).
//!
//! The tracker hands keyframe ids over a channel ([`LocalMapper::insert`]). Heavy work (BA)
//! runs on a copy of the local window outside the map lock; results are written back under the
//! lock. In lockstep mode the tracker calls [`LocalMapper::wait_idle`] after every frame, which
//! makes runs bit-for-bit reproducible (the mapper processes keyframes in order and never
//! races the tracker).

mod ba;
mod culling;
mod fuse;
mod triangulate;

pub use fuse::FuseCounts;

use crate::error::SlamError;
use crate::map::{KeyFrameId, Map, MapPointId};
use crate::tracking::TrackerParams;
use sol_geometry::PinholeCamera;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

enum Message {
    Keyframe(KeyFrameId),
    Shutdown,
}

/// Pending-work counter with a condition variable so `wait_idle` blocks without polling.
#[derive(Default)]
struct Pending {
    count: Mutex<usize>,
    cv: Condvar,
}

/// Handle to the local-mapping thread.
pub struct LocalMapper {
    tx: Option<Sender<Message>>,
    pending: Arc<Pending>,
    processed: Arc<AtomicUsize>,
    handle: Option<JoinHandle<()>>,
}

impl LocalMapper {
    /// Starts the thread working on `map`.
    pub fn spawn(map: Arc<Mutex<Map>>, cam: PinholeCamera, params: TrackerParams) -> Self {
        let (tx, rx) = channel();
        let pending = Arc::new(Pending::default());
        let processed = Arc::new(AtomicUsize::new(0));
        let (p2, c2) = (pending.clone(), processed.clone());
        let handle = std::thread::Builder::new()
            .name("sol-local-mapping".into())
            .spawn(move || run(rx, map, cam, params, p2, c2))
            .ok();
        Self {
            tx: Some(tx),
            pending,
            processed,
            handle,
        }
    }

    /// Queues a new keyframe.
    pub fn insert(&self, kf: KeyFrameId) -> Result<(), SlamError> {
        let tx = self.tx.as_ref().ok_or(SlamError::MapperGone)?;
        if let Ok(mut c) = self.pending.count.lock() {
            *c += 1;
        }
        tx.send(Message::Keyframe(kf)).map_err(|_| {
            if let Ok(mut c) = self.pending.count.lock() {
                *c = c.saturating_sub(1);
            }
            SlamError::MapperGone
        })
    }

    /// True when no keyframe is queued or being processed.
    pub fn is_idle(&self) -> bool {
        self.pending.count.lock().map(|c| *c == 0).unwrap_or(true)
    }

    /// Keyframes processed so far.
    pub fn processed(&self) -> usize {
        self.processed.load(Ordering::SeqCst)
    }

    /// Blocks until every queued keyframe is processed.
    pub fn wait_idle(&self) -> Result<(), SlamError> {
        if self.handle.as_ref().is_none_or(|h| h.is_finished()) && !self.is_idle() {
            return Err(SlamError::MapperGone);
        }
        let mut c = self
            .pending
            .count
            .lock()
            .map_err(|_| SlamError::MapperGone)?;
        while *c > 0 {
            c = self.pending.cv.wait(c).map_err(|_| SlamError::MapperGone)?;
        }
        Ok(())
    }

    /// Stops the thread after the queued work.
    pub fn shutdown(&mut self) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Message::Shutdown);
        }
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn run(
    rx: Receiver<Message>,
    map: Arc<Mutex<Map>>,
    cam: PinholeCamera,
    params: TrackerParams,
    pending: Arc<Pending>,
    processed: Arc<AtomicUsize>,
) {
    let mut state = MapperState::default();
    while let Ok(Message::Keyframe(kf)) = rx.recv() {
        // ORB-SLAM3 skips the fusion while more keyframes wait (never in lockstep: the tracker
        // waits for each keyframe).
        let queued = pending.count.lock().map(|c| *c > 1).unwrap_or(false);
        process_keyframe(&map, &cam, &params, &mut state, kf, !queued);
        processed.fetch_add(1, Ordering::SeqCst);
        if let Ok(mut c) = pending.count.lock() {
            *c = c.saturating_sub(1);
            pending.cv.notify_all();
        }
    }
    // Wake anyone waiting if we stopped with work queued.
    if let Ok(mut c) = pending.count.lock() {
        *c = 0;
        pending.cv.notify_all();
    }
}

/// State kept between keyframes by the mapper.
#[derive(Default)]
pub(crate) struct MapperState {
    /// Points created by triangulation, with the keyframe that created them.
    pub recent: Vec<(MapPointId, KeyFrameId)>,
    /// Buffers of the duplicate fusion.
    pub fuse: fuse::FuseScratch,
    /// What the fusions did so far, summed.
    pub fused: FuseCounts,
}

fn process_keyframe(
    map: &Mutex<Map>,
    cam: &PinholeCamera,
    params: &TrackerParams,
    state: &mut MapperState,
    kf: KeyFrameId,
    fuse_allowed: bool,
) {
    let frame_seq;
    {
        let Ok(mut m) = map.lock() else {
            return;
        };
        let Some(k) = m.keyframe(kf) else {
            return;
        };
        frame_seq = k.frame_seq;
        let _span = sol_trace::span("new points", frame_seq);
        if params.tracker.cull_new_depth_points {
            culling::add_keyframe_points(&m, state, kf);
        }
        culling::cull_recent_points(&mut m, state, kf, params.tracker.cull_new_depth_points);
        triangulate::create_new_points(&mut m, cam, params, state, kf);
        m.update_connections(kf);
        if params.tracker.fuse_duplicates && fuse_allowed {
            let c = fuse::search_in_neighbours(
                &mut m,
                cam,
                params.orb.matching.max_distance_low,
                params.orb.matching.grid_cell_px,
                kf,
                &mut state.fuse,
            );
            state.fused.targets += c.targets;
            state.fused.replaced += c.replaced;
            state.fused.added += c.added;
        }
    }
    let span = sol_trace::span("local BA", frame_seq);
    span.flow(frame_seq);
    ba::local_ba(map, cam, params, kf);
    drop(span);
    if let Ok(mut m) = map.lock() {
        culling::cull_keyframes(&mut m, params, kf);
    }
}
