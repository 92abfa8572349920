//! The process's liveness counters: the main loop's progress, its last finished sequence
//! number and its life phase, which the service runtime's heartbeat thread sends.
//!
//! They are process-wide (one service per process) and live in the transport so that code
//! with no service at hand can mark progress: a publish held back by a full lossless
//! subscriber calls [`mark_progress`] on every retry, since the service then waits for that
//! consumer rather than hanging.

use sol_messages::{ServicePhase, NO_SEQ};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

static PROGRESS: AtomicU64 = AtomicU64::new(0);
static LAST_SEQ: AtomicU64 = AtomicU64::new(NO_SEQ);
static PHASE: AtomicU32 = AtomicU32::new(ServicePhase::Starting as u32);

/// Counts one turn of the main loop (or one unit of work inside a long step of it).
pub fn mark_progress() {
    PROGRESS.fetch_add(1, Ordering::Relaxed);
}

/// Main-loop turns counted so far.
pub fn progress() -> u64 {
    PROGRESS.load(Ordering::Relaxed)
}

/// Records the last finished sequence number (sent with every heartbeat).
pub fn set_last_seq(seq: u64) {
    LAST_SEQ.store(seq, Ordering::Relaxed);
}

/// Last finished sequence number ([`NO_SEQ`] if none yet).
pub fn last_seq() -> u64 {
    LAST_SEQ.load(Ordering::Relaxed)
}

/// Records the service's life phase (sent with every heartbeat).
pub fn set_phase(phase: ServicePhase) {
    PHASE.store(phase as u32, Ordering::Relaxed);
}

/// The service's life phase.
pub fn phase() -> ServicePhase {
    ServicePhase::from_u32(PHASE.load(Ordering::Relaxed))
}
