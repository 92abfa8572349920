//! Service and port construction shared by the slice and fixed-size publishers/subscribers:
//! opening the pub-sub service and its paired event service, the backpressure handler with
//! dead-node cleanup, and the event wait used by subscribers.

use crate::error::IpcError;
use crate::node::IpcNode;
use crate::options::TopicOptions;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Retries `f` while another process is creating the same service (a start-up race).
pub(crate) fn with_retry<R, E: std::fmt::Debug>(
    topic: &str,
    mut f: impl FnMut() -> Result<R, E>,
) -> Result<R, IpcError> {
    let start = Instant::now();
    loop {
        match f() {
            Ok(r) => return Ok(r),
            Err(e) if start.elapsed() < Duration::from_secs(2) => {
                tracing::debug!(topic, error = ?e, "service open failed, retrying");
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => {
                return Err(IpcError::Service {
                    topic: topic.to_string(),
                    message: format!("{e:?}"),
                })
            }
        }
    }
}

/// Applies the topic options every side of a pub-sub service must agree on (overflow, history,
/// buffer and port limits); the slice and fixed-size transports differ only in payload type.
pub(crate) fn with_topic_options<P, U>(
    builder: iceoryx2::service::builder::publish_subscribe::Builder<P, U, ipc::Service>,
    opts: &TopicOptions,
) -> iceoryx2::service::builder::publish_subscribe::Builder<P, U, ipc::Service>
where
    P: std::fmt::Debug + IceoryxSend + ?Sized,
    U: std::fmt::Debug + ZeroCopySend,
{
    builder
        .enable_safe_overflow(opts.mode.safe_overflow())
        .history_size(opts.mode.history())
        .subscriber_max_buffer_size(opts.mode.buffer())
        .subscriber_max_borrowed_samples(2)
        .max_subscribers(opts.max_subscribers)
        .max_publishers(opts.max_publishers)
        .max_nodes(opts.max_subscribers + opts.max_publishers + 2)
}

/// The error of a port (publisher or subscriber) that could not be created on `topic`.
pub(crate) fn port_error(topic: &str, port: &'static str, e: impl std::fmt::Debug) -> IpcError {
    IpcError::Port {
        topic: topic.to_string(),
        port,
        message: format!("{e:?}"),
    }
}

/// Opens (or creates) the event service paired with a topic (same name, event pattern).
pub(crate) fn open_event(
    node: &IpcNode,
    topic: &str,
    opts: &TopicOptions,
) -> Result<EventFactory<ipc::Service>, IpcError> {
    let (full, sn) = node.service_name(topic)?;
    with_retry(&full, || {
        node.inner()
            .service_builder(&sn)
            .event()
            .max_listeners(opts.max_subscribers)
            .max_notifiers(opts.max_publishers + 1)
            .max_nodes(opts.max_subscribers + opts.max_publishers + 2)
            .open_or_create()
    })
}

/// The notifier a publisher triggers after each send.
pub(crate) fn notifier(
    node: &IpcNode,
    topic: &str,
    opts: &TopicOptions,
) -> Result<Notifier<ipc::Service>, IpcError> {
    let ev = open_event(node, topic, opts)?;
    ev.notifier_builder().create().map_err(|e| IpcError::Port {
        topic: topic.to_string(),
        port: "notifier",
        message: format!("{e:?}"),
    })
}

/// Blocks a subscriber on the paired event service instead of polling.
pub(crate) struct Waiter {
    listener: Listener<ipc::Service>,
    topic: String,
}

impl Waiter {
    pub(crate) fn new(node: &IpcNode, topic: &str, opts: &TopicOptions) -> Result<Self, IpcError> {
        let ev = open_event(node, topic, opts)?;
        let listener = ev.listener_builder().create().map_err(|e| IpcError::Port {
            topic: topic.to_string(),
            port: "listener",
            message: format!("{e:?}"),
        })?;
        Ok(Self {
            listener,
            topic: topic.to_string(),
        })
    }

    /// Waits until a notification arrives or `timeout` passes. A signal interrupting the wait
    /// counts as a wake-up (the caller re-checks its samples and its shutdown flag).
    pub(crate) fn wait(&self, timeout: Duration) -> Result<(), IpcError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(_) => Ok(()),
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(IpcError::Receive {
                topic: self.topic.clone(),
                message: format!("{e:?}"),
            }),
        }
    }
}

/// Receives with a deadline: tries `try_recv`, else blocks on the waiter and retries.
pub(crate) fn recv_with_deadline<R>(
    waiter: &Waiter,
    timeout: Duration,
    mut try_recv: impl FnMut() -> Result<Option<R>, IpcError>,
) -> Result<Option<R>, IpcError> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(r) = try_recv()? {
            return Ok(Some(r));
        }
        let now = Instant::now();
        if now >= deadline || crate::signals::shutdown_requested() {
            return Ok(None);
        }
        waiter.wait(deadline - now)?;
    }
}

/// How often a blocked lossless publisher looks for dead subscribers.
const DEAD_NODE_CHECK: Duration = Duration::from_millis(50);

/// The lossless backpressure handler: keep retrying while the subscriber's buffer is full, but
/// every [`DEAD_NODE_CHECK`] remove stale resources of dead nodes of the run — a subscriber killed
/// with a full buffer is then disconnected and the send goes on — and give up after
/// `max_block` if set. Every retry counts as main-loop progress
/// ([`crate::liveness::mark_progress`]): the publisher is waiting for a consumer, which the
/// supervisor's watchdog follows on its own, not hanging.
pub(crate) fn backpressure_handler(
    config: Config,
    topic: String,
    max_block: Option<Duration>,
) -> impl Fn(&BackpressureInfo) -> BackpressureAction + Send + 'static {
    let last_slot = AtomicU64::new(0);
    move |info: &BackpressureInfo| {
        if let Some(limit) = max_block {
            if info.elapsed_time > limit {
                tracing::warn!(topic, waited = ?info.elapsed_time, "subscriber full for too long, dropping sample for it");
                return BackpressureAction::DiscardData;
            }
        }
        crate::liveness::mark_progress();
        let slot = (info.elapsed_time.as_millis() / DEAD_NODE_CHECK.as_millis()) as u64 + 1;
        if last_slot.swap(slot, Ordering::Relaxed) != slot {
            let cleaned = crate::cleanup::cleanup_dead_nodes(&config);
            if cleaned > 0 {
                tracing::warn!(
                    topic,
                    cleaned,
                    "removed dead node(s) while blocked on a full subscriber"
                );
            }
        }
        BackpressureAction::Retry
    }
}
