//! Fixed-size messages (pose, heartbeat, control, loss report): the same transport without a
//! payload slice.

use crate::error::IpcError;
use crate::node::IpcNode;
use crate::options::TopicOptions;
use crate::ports::{self, Waiter};
use crate::stats::LatencyHistogram;
use crate::subscriber::{Observation, OriginTracker};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use sol_messages::Header;
use std::time::Duration;

fn open_service<M: Header>(
    node: &IpcNode,
    topic: &str,
    opts: &TopicOptions,
) -> Result<(String, PubSubFactory<ipc::Service, M, ()>), IpcError> {
    let (full, sn) = node.service_name(topic)?;
    let service = ports::with_retry(&full, || {
        ports::with_topic_options(
            node.inner().service_builder(&sn).publish_subscribe::<M>(),
            opts,
        )
        .open_or_create()
    })?;
    Ok((full, service))
}

/// Publishes fixed-size messages `M` on one topic.
pub struct MsgPublisher<M: Header> {
    topic: String,
    origin: u64,
    service: PubSubFactory<ipc::Service, M, ()>,
    port: iceoryx2::port::publisher::Publisher<ipc::Service, M, ()>,
    notifier: Notifier<ipc::Service>,
    sent: u64,
    /// The same count, shared with the stats registry.
    sent_shared: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl<M: Header> MsgPublisher<M> {
    pub(crate) fn create(
        node: &IpcNode,
        topic: &str,
        opts: &TopicOptions,
    ) -> Result<Self, IpcError> {
        let (full, service) = open_service::<M>(node, topic, opts)?;
        let handler =
            ports::backpressure_handler(node.config().clone(), full.clone(), opts.max_block);
        let port = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(handler)
            .create()
            .map_err(|e| ports::port_error(&full, "publisher", e))?;
        let notifier = ports::notifier(node, topic, opts)?;
        let sent_shared = crate::stats::registry::register_sent(&full);
        Ok(Self {
            topic: full,
            origin: crate::clock::random_u64(),
            service,
            port,
            notifier,
            sent: 0,
            sent_shared,
        })
    }

    /// The full service name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// This publisher instance's origin id.
    pub fn origin(&self) -> u64 {
        self.origin
    }

    /// Number of subscribers attached.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Stamps `origin` and `publish_ns`, sends and notifies; returns the receiver count.
    pub fn send(&mut self, mut msg: M) -> Result<usize, IpcError> {
        msg.set_origin(self.origin);
        msg.set_publish_ns(crate::clock::monotonic_ns());
        let n = self.port.send_copy(msg).map_err(|e| IpcError::Send {
            topic: self.topic.clone(),
            message: format!("{e:?}"),
        })?;
        self.sent += 1;
        self.sent_shared
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if let Err(e) = self.notifier.notify() {
            tracing::debug!(topic = self.topic, error = ?e, "notify failed");
        }
        Ok(n)
    }

    /// Connects to subscribers that appeared since the last send and delivers the topic's
    /// history to them (iceoryx2 delivers it only when the publisher updates its connections:
    /// sends do, so call this while idle or a late subscriber waits for the next send).
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.port.update_connections().map_err(|e| IpcError::Send {
            topic: self.topic.clone(),
            message: format!("update_connections: {e:?}"),
        })
    }

    /// Messages sent so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }
}

/// Subscribes to fixed-size messages `M` on one topic.
pub struct MsgSubscriber<M: Header> {
    topic: String,
    port: MsgPort<M>,
    waiter: Waiter,
    tracker: OriginTracker,
    latency: crate::stats::registry::Shared,
}

impl<M: Header> MsgSubscriber<M> {
    pub(crate) fn create(
        node: &IpcNode,
        topic: &str,
        opts: &TopicOptions,
    ) -> Result<Self, IpcError> {
        let (full, service) = open_service::<M>(node, topic, opts)?;
        let port = service
            .subscriber_builder()
            .buffer_size(opts.mode.buffer())
            .create()
            .map_err(|e| ports::port_error(&full, "subscriber", e))?;
        let waiter = Waiter::new(node, topic, opts)?;
        let latency = crate::stats::registry::register(&full);
        Ok(Self {
            topic: full,
            port,
            waiter,
            tracker: OriginTracker::default(),
            latency,
        })
    }

    /// The full service name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Takes the next message if one is there, with its origin observation.
    pub fn try_recv_observed(&mut self) -> Result<Option<(M, Observation)>, IpcError> {
        take_msg(&self.port, &self.topic, &mut self.tracker, &self.latency)
    }

    /// Takes the next message if one is there.
    pub fn try_recv(&mut self) -> Result<Option<M>, IpcError> {
        Ok(self.try_recv_observed()?.map(|(m, _)| m))
    }

    /// Blocks on the topic's event until a message arrives or `timeout` passes.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<M>, IpcError> {
        let Self {
            topic,
            port,
            waiter,
            tracker,
            latency,
        } = self;
        ports::recv_with_deadline(waiter, timeout, || {
            Ok(take_msg(port, topic, tracker, latency)?.map(|(m, _)| m))
        })
    }

    /// publish→receive latency of the messages received so far.
    pub fn latency(&self) -> LatencyHistogram {
        self.latency.lock().map(|h| h.clone()).unwrap_or_default()
    }
}

type MsgPort<M> = iceoryx2::port::subscriber::Subscriber<ipc::Service, M, ()>;

fn take_msg<M: Header>(
    port: &MsgPort<M>,
    topic: &str,
    tracker: &mut OriginTracker,
    latency: &crate::stats::registry::Shared,
) -> Result<Option<(M, Observation)>, IpcError> {
    let sample = port.receive().map_err(|e| IpcError::Receive {
        topic: topic.to_string(),
        message: format!("{e:?}"),
    })?;
    Ok(sample.map(|s| {
        let m = *s.payload();
        if let Ok(mut l) = latency.lock() {
            l.record(crate::clock::monotonic_ns().saturating_sub(m.publish_ns()));
        }
        let obs = tracker.observe(m.origin(), m.seq());
        (m, obs)
    }))
}
