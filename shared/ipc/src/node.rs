//! [`IpcNode`]: one iceoryx2 node of one run, with run-scoped resource names.

use crate::error::IpcError;
use crate::fixed::{MsgPublisher, MsgSubscriber};
use crate::options::TopicOptions;
use crate::publisher::Publisher;
use crate::subscriber::Subscriber;
use iceoryx2::prelude::*;
use sol_messages::Header;
use std::fmt::Debug;

/// Checks that a run id is 1–40 characters of `[A-Za-z0-9_-]` (it becomes part of file names).
pub fn validate_run_id(run_id: &str) -> Result<(), IpcError> {
    let ok = !run_id.is_empty()
        && run_id.len() <= 40
        && run_id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if ok {
        Ok(())
    } else {
        Err(IpcError::InvalidName {
            name: run_id.to_string(),
            reason: "run id must be 1-40 characters of [A-Za-z0-9_-]",
        })
    }
}

/// A fresh run id: UTC-free, unique enough on one machine (`r` + 12 hex digits).
pub fn new_run_id() -> String {
    format!("r{:012x}", crate::clock::random_u64() & 0xffff_ffff_ffff)
}

/// The file prefix of every shared-memory segment and iceoryx2 file of a run.
pub fn run_prefix(run_id: &str) -> String {
    format!("sol_{run_id}_")
}

/// The iceoryx2 configuration of a run: default paths, file prefix `sol_<run_id>_`. Nodes of
/// different runs therefore never see each other, and a run's leftovers are found by prefix.
pub fn run_config(run_id: &str) -> Result<Config, IpcError> {
    validate_run_id(run_id)?;
    let mut cfg = Config::default();
    let prefix = run_prefix(run_id);
    cfg.global.prefix = FileName::new(prefix.as_bytes()).map_err(|_| IpcError::InvalidName {
        name: prefix.clone(),
        reason: "not a valid file name prefix",
    })?;
    Ok(cfg)
}

/// The full service name of a topic: `sol/<run_id>/<topic>`.
pub fn service_name(run_id: &str, topic: &str) -> String {
    format!("sol/{run_id}/{topic}")
}

/// One iceoryx2 node of a run. Create one per process (or per thread); ports are created from it.
pub struct IpcNode {
    run_id: String,
    name: String,
    config: Config,
    node: Node<ipc::Service>,
}

impl IpcNode {
    /// Creates a node named `node_name` in run `run_id`. Signal handling by iceoryx2 is disabled;
    /// services handle SIGINT/SIGTERM themselves (see [`crate::signals::shutdown_requested`]).
    pub fn new(run_id: &str, node_name: &str) -> Result<Self, IpcError> {
        let config = run_config(run_id)?;
        let node_err = |message: String| IpcError::Node {
            run_id: run_id.to_string(),
            node: node_name.to_string(),
            message,
        };
        let name = NodeName::new(node_name).map_err(|e| node_err(format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| node_err(format!("{e:?}")))?;
        Ok(Self {
            run_id: run_id.to_string(),
            name: node_name.to_string(),
            config,
            node,
        })
    }

    /// The run id.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The node name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The run's iceoryx2 config.
    pub fn config(&self) -> &Config {
        &self.config
    }

    pub(crate) fn inner(&self) -> &Node<ipc::Service> {
        &self.node
    }

    pub(crate) fn service_name(&self, topic: &str) -> Result<(String, ServiceName), IpcError> {
        let full = service_name(&self.run_id, topic);
        let sn = ServiceName::new(&full).map_err(|_| IpcError::InvalidName {
            name: full.clone(),
            reason: "not a valid iceoryx2 service name",
        })?;
        Ok((full, sn))
    }

    /// A publisher of `H` headers with `[T]` payload slices on `topic`.
    pub fn publisher<H: Header, T: ZeroCopySend + Copy + Debug + 'static>(
        &self,
        topic: &str,
        opts: &TopicOptions,
    ) -> Result<Publisher<H, T>, IpcError> {
        Publisher::create(self, topic, opts)
    }

    /// A subscriber of `H` headers with `[T]` payload slices on `topic`.
    pub fn subscriber<H: Header, T: ZeroCopySend + Copy + Debug + 'static>(
        &self,
        topic: &str,
        opts: &TopicOptions,
    ) -> Result<Subscriber<H, T>, IpcError> {
        Subscriber::create(self, topic, opts)
    }

    /// A publisher of fixed-size messages `M` (pose, heartbeat, control, loss report).
    pub fn msg_publisher<M: Header>(
        &self,
        topic: &str,
        opts: &TopicOptions,
    ) -> Result<MsgPublisher<M>, IpcError> {
        MsgPublisher::create(self, topic, opts)
    }

    /// A subscriber of fixed-size messages `M`.
    pub fn msg_subscriber<M: Header>(
        &self,
        topic: &str,
        opts: &TopicOptions,
    ) -> Result<MsgSubscriber<M>, IpcError> {
        MsgSubscriber::create(self, topic, opts)
    }

    /// Removes the stale resources of dead nodes of this run; returns how many were cleaned.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }
}
