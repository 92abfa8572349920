//! Heartbeats from a thread of their own, and the main loop's progress they carry.
//!
//! A service's heartbeats used to come from its main loop, so a long item (an inference, a
//! learning wait) and a hang looked the same until `run.heartbeat_timeout_ms` (15 s). Now a
//! [`HeartbeatThread`] sends one every `run.heartbeat_interval_ms` whatever the main loop does:
//! silence means the *process* is stopped or dead. What the main loop does is carried as
//! progress: [`mark_progress`] counts its turns (the service context calls it on every
//! `running()` check, long loops call it per unit of work, and a publish held back by a full
//! lossless subscriber calls it on every retry, since it then waits for that consumer); the
//! supervisor sees a hung main loop when the count stops while a frame waits for the service.
//!
//! The counters are process-wide (one service per process), so code that has no service
//! context at hand (the transport's backpressure handler) can mark progress too.

pub use sol_ipc::liveness::{last_seq, mark_progress, phase, progress, set_last_seq, set_phase};
use sol_ipc::{topics, IpcError, IpcNode, MsgPublisher, TopicOptions};
use sol_messages::{Heartbeat, ServiceKind};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Name of the heartbeat thread (`comm` in `/proc`; the supervisor leaves it out when it looks
/// at what a service's threads do).
pub const THREAD_NAME: &str = "sol-heartbeat";

/// The thread that sends this process's heartbeats; stopped and joined on drop.
pub struct HeartbeatThread {
    stop: Option<mpsc::Sender<()>>,
    handle: Option<JoinHandle<()>>,
}

impl HeartbeatThread {
    /// Starts sending a heartbeat of `kind` every `interval` on run `run_id`'s heartbeat
    /// topic, the first at once. The thread has its own iceoryx2 node (`<service>-heartbeat`);
    /// this returns once its publisher exists, or the error that prevented it.
    pub fn start(run_id: &str, kind: ServiceKind, interval: Duration) -> Result<Self, IpcError> {
        let (stop_tx, stop_rx) = mpsc::channel::<()>();
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), IpcError>>();
        let node_err = |message: String| IpcError::Node {
            run_id: run_id.to_string(),
            node: format!("{}-heartbeat", kind.name()),
            message,
        };
        let thread_run_id = run_id.to_string();
        let handle = std::thread::Builder::new()
            .name(THREAD_NAME.into())
            .spawn(move || {
                let publisher = IpcNode::new(&thread_run_id, &format!("{}-heartbeat", kind.name()))
                    .and_then(|node| {
                        let p: MsgPublisher<Heartbeat> =
                            node.msg_publisher(topics::HEARTBEAT, &TopicOptions::control())?;
                        Ok((node, p))
                    });
                match publisher {
                    Ok((_node, mut p)) => {
                        let _ = ready_tx.send(Ok(()));
                        beat_until_stopped(&mut p, kind, interval, &stop_rx);
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                    }
                }
            })
            .map_err(|e| node_err(format!("cannot start the heartbeat thread: {e}")))?;
        let mut thread = Self {
            stop: Some(stop_tx),
            handle: Some(handle),
        };
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(thread),
            Ok(Err(e)) => {
                thread.stop_and_join();
                Err(e)
            }
            Err(_) => {
                thread.stop_and_join();
                Err(node_err(
                    "the heartbeat thread ended before it was ready".into(),
                ))
            }
        }
    }

    fn stop_and_join(&mut self) {
        self.stop.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for HeartbeatThread {
    fn drop(&mut self) {
        self.stop_and_join();
    }
}

fn beat_until_stopped(
    p: &mut MsgPublisher<Heartbeat>,
    kind: ServiceKind,
    interval: Duration,
    stop: &mpsc::Receiver<()>,
) {
    let pid = std::process::id();
    let mut counter = 0u64;
    let mut warned = false;
    loop {
        counter += 1;
        let hb = Heartbeat {
            counter,
            time_ns: sol_ipc::clock::monotonic_ns(),
            last_seq: last_seq(),
            service: kind,
            pid,
            progress: progress(),
            phase: phase(),
            ..Default::default()
        };
        match p.send(hb) {
            Ok(_) => warned = false,
            Err(e) if !warned => {
                warned = true;
                tracing::warn!(error = %e, "heartbeat failed");
            }
            Err(_) => {}
        }
        match stop.recv_timeout(interval) {
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            // A message or the sender dropped: stop.
            Ok(()) | Err(mpsc::RecvTimeoutError::Disconnected) => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sol_messages::ServicePhase;

    #[test]
    fn progress_counts_and_phase_round_trips() {
        let before = progress();
        mark_progress();
        mark_progress();
        assert!(progress() >= before + 2);
        for ph in [
            ServicePhase::Running,
            ServicePhase::Stopping,
            ServicePhase::Starting,
        ] {
            set_phase(ph);
            assert_eq!(phase(), ph);
        }
    }
}
