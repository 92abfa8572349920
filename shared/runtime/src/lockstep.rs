//! Lockstep pacing: consumers acknowledge each finished frame on the ack topic; the camera
//! waits until every expected consumer acknowledged before publishing the next frame.

use sol_ipc::topics;
use sol_ipc::IpcError;
use sol_ipc::IpcNode;
use sol_ipc::TopicOptions;
use sol_ipc::{MsgPublisher, MsgSubscriber};
use sol_messages::{Control, ControlCommand, ServiceKind};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Consumer side: sends `Control { Ack, arg = seq }` to the camera.
pub struct Acker {
    kind: ServiceKind,
    publisher: MsgPublisher<Control>,
}

impl Acker {
    /// An acker for service `kind`.
    pub fn new(node: &IpcNode, kind: ServiceKind) -> Result<Self, IpcError> {
        Ok(Self {
            kind,
            publisher: node.msg_publisher(topics::ACK, &TopicOptions::control())?,
        })
    }

    /// Acknowledges that frame `seq` is finished.
    pub fn ack(&mut self, seq: u64) -> Result<(), IpcError> {
        self.publisher
            .send(Control {
                command: ControlCommand::Ack,
                target: ServiceKind::Camera,
                sender: self.kind,
                arg: seq,
                ..Default::default()
            })
            .map(|_| ())
    }
}

/// Result of [`LockstepGate::wait`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GateResult {
    /// Every expected consumer acknowledged the frame (or a later one).
    Complete,
    /// Some consumers did not acknowledge in time (e.g. one was restarted and lost the frame):
    /// re-publish the frame and wait again.
    TimedOut {
        /// Consumers still missing.
        missing: Vec<ServiceKind>,
    },
    /// A shutdown was requested while waiting.
    Shutdown,
}

/// Camera side: waits for the acknowledgements of a frame.
pub struct LockstepGate {
    expected: Vec<ServiceKind>,
    last_acked: HashMap<ServiceKind, u64>,
    subscriber: MsgSubscriber<Control>,
}

impl LockstepGate {
    /// A gate waiting for acknowledgements from `expected` consumers.
    pub fn new(node: &IpcNode, expected: Vec<ServiceKind>) -> Result<Self, IpcError> {
        Ok(Self {
            expected,
            last_acked: HashMap::new(),
            subscriber: node.msg_subscriber(topics::ACK, &TopicOptions::control())?,
        })
    }

    /// The consumers of a configuration: every service of `run.services` except the camera.
    pub fn expected_from_config(cfg: &sol_config::SolConfig) -> Vec<ServiceKind> {
        cfg.run
            .services
            .iter()
            .filter_map(|s| ServiceKind::from_name(s))
            .filter(|k| *k != ServiceKind::Camera)
            .collect()
    }

    /// The consumers this gate waits for.
    pub fn expected(&self) -> &[ServiceKind] {
        &self.expected
    }

    fn record(&mut self, m: &Control) {
        if m.command == ControlCommand::Ack {
            let e = self.last_acked.entry(m.sender).or_insert(m.arg);
            *e = (*e).max(m.arg);
        }
    }

    fn missing(&self, seq: u64) -> Vec<ServiceKind> {
        self.expected
            .iter()
            .copied()
            .filter(|k| self.last_acked.get(k).is_none_or(|&a| a < seq))
            .collect()
    }

    /// Blocks until every expected consumer acknowledged `seq` (or later), for at most `timeout`.
    pub fn wait(&mut self, seq: u64, timeout: Duration) -> Result<GateResult, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            while let Some(m) = self.subscriber.try_recv()? {
                self.record(&m);
            }
            let missing = self.missing(seq);
            if missing.is_empty() {
                return Ok(GateResult::Complete);
            }
            if sol_ipc::signals::shutdown_requested() {
                return Ok(GateResult::Shutdown);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(GateResult::TimedOut { missing });
            }
            // Block on the ack topic's event until something arrives.
            if let Some(m) = self.subscriber.recv_timeout(deadline - now)? {
                self.record(&m);
            }
        }
    }
}
