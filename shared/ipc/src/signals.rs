//! Process-wide shutdown flag set by SIGINT / SIGTERM (or programmatically).
//!
//! iceoryx2's own signal handling is disabled on sol's nodes; this module installs a minimal
//! async-signal-safe handler that only stores to an atomic, so every blocking wait in `sol-ipc`
//! (bounded by its timeout, and woken by EINTR) returns and the service loop exits cleanly,
//! dropping its ports so no shared-memory resources are left behind.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static SHUTDOWN: AtomicBool = AtomicBool::new(false);
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    LAST_SIGNAL.store(sig, Ordering::SeqCst);
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// Installs the SIGINT/SIGTERM handler (idempotent). Without `SA_RESTART`, so blocking waits are
/// interrupted and notice the flag at once.
pub fn install_signal_handlers() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: `sigaction` is called with a zeroed, fully initialised struct whose handler is
        // an `extern "C"` function that only performs atomic stores (async-signal-safe).
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
            sa.sa_flags = 0;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

/// Whether a shutdown was requested (signal received or [`request_shutdown`] called).
pub fn shutdown_requested() -> bool {
    SHUTDOWN.load(Ordering::SeqCst)
}

/// Requests a shutdown of this process's loops.
pub fn request_shutdown() {
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// The last signal received (0 if none).
pub fn last_signal() -> i32 {
    LAST_SIGNAL.load(Ordering::SeqCst)
}
