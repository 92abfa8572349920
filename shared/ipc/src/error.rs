//! Typed errors of the transport, each naming the topic or run it concerns.

/// Errors raised by `sol-ipc`.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A run id or topic name is not usable in a service name.
    #[error("invalid name {name:?}: {reason}")]
    InvalidName {
        /// The offending name.
        name: String,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// The iceoryx2 node could not be created.
    #[error("cannot create iceoryx2 node {node:?} for run {run_id}: {message}")]
    Node {
        /// Run id.
        run_id: String,
        /// Node name.
        node: String,
        /// iceoryx2's error.
        message: String,
    },
    /// A service could not be opened or created (e.g. another side uses other settings).
    #[error("cannot open topic {topic}: {message}")]
    Service {
        /// Full service name.
        topic: String,
        /// iceoryx2's error.
        message: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create {port} on topic {topic}: {message}")]
    Port {
        /// Full service name.
        topic: String,
        /// Which port.
        port: &'static str,
        /// iceoryx2's error.
        message: String,
    },
    /// A sample could not be loaned.
    #[error("cannot loan {len} elements on topic {topic}: {message}")]
    Loan {
        /// Full service name.
        topic: String,
        /// Requested slice length.
        len: usize,
        /// iceoryx2's error.
        message: String,
    },
    /// A loaned payload was sent without being initialised.
    #[error("payload on topic {topic} sent without being written")]
    Uninitialised {
        /// Full service name.
        topic: String,
    },
    /// Sending failed.
    #[error("cannot send on topic {topic}: {message}")]
    Send {
        /// Full service name.
        topic: String,
        /// iceoryx2's error.
        message: String,
    },
    /// Receiving or waiting failed.
    #[error("cannot receive on topic {topic}: {message}")]
    Receive {
        /// Full service name.
        topic: String,
        /// iceoryx2's error.
        message: String,
    },
    /// Listing or cleaning nodes failed.
    #[error("cannot list/clean iceoryx2 nodes of run {run_id}: {message}")]
    Cleanup {
        /// Run id.
        run_id: String,
        /// Error text.
        message: String,
    },
    /// Waiting for a peer timed out.
    #[error("timed out after {waited_ms} ms waiting for {what} on topic {topic}")]
    Timeout {
        /// Full service name.
        topic: String,
        /// What was awaited.
        what: String,
        /// How long.
        waited_ms: u64,
    },
}
