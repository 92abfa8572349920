//! [`Subscriber`]: receives header + slice samples, blocking on the paired event service,
//! recording publish→receive latency and detecting restarted publishers by origin.

use crate::error::IpcError;
use crate::node::IpcNode;
use crate::options::TopicOptions;
use crate::ports::{self, Waiter};
use crate::stats::LatencyHistogram;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use sol_messages::Header;
use std::fmt::Debug;
use std::time::Duration;

/// Tracks the publisher origin of a topic to tell a restarted publisher from a sequence gap.
#[derive(Debug, Clone, Default)]
pub struct OriginTracker {
    origin: Option<u64>,
    last_seq: Option<u64>,
    restarts: u64,
}

/// What [`OriginTracker::observe`] concluded about one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Observation {
    /// First sample ever seen on this topic.
    pub first: bool,
    /// The origin differs from the previous sample's: the publisher was restarted (its
    /// sequence numbers may restart or jump).
    pub restarted: bool,
    /// Samples skipped since the previous one of the same origin (0 when consecutive or unknown).
    pub skipped: u64,
}

impl OriginTracker {
    /// Observes a sample's `(origin, seq)`.
    pub fn observe(&mut self, origin: u64, seq: u64) -> Observation {
        let first = self.origin.is_none();
        let restarted = self.origin.is_some_and(|o| o != origin);
        if restarted {
            self.restarts += 1;
        }
        let skipped = match (restarted, self.last_seq) {
            (false, Some(last)) if seq > last => seq - last - 1,
            _ => 0,
        };
        self.origin = Some(origin);
        self.last_seq = Some(seq);
        Observation {
            first,
            restarted,
            skipped,
        }
    }

    /// Publisher restarts seen.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Origin of the last sample.
    pub fn origin(&self) -> Option<u64> {
        self.origin
    }
}

/// A received sample (still in shared memory; dropping it releases it to the publisher).
pub struct Received<H: Header, T: ZeroCopySend + Copy + Debug + 'static> {
    sample: Sample<ipc::Service, [T], H>,
    /// Origin / gap analysis of this sample.
    pub observation: Observation,
    /// publish→receive latency, ns.
    pub latency_ns: u64,
}

impl<H: Header, T: ZeroCopySend + Copy + Debug + 'static> Received<H, T> {
    /// The header.
    pub fn header(&self) -> &H {
        self.sample.user_header()
    }

    /// The payload, read in place from shared memory.
    pub fn payload(&self) -> &[T] {
        self.sample.payload()
    }
}

/// Subscribes to `H` headers with `[T]` payloads on one topic.
pub struct Subscriber<H: Header, T: ZeroCopySend + Copy + Debug + 'static> {
    topic: String,
    port: Port<H, T>,
    waiter: Waiter,
    tracker: OriginTracker,
    latency: crate::stats::registry::Shared,
    received: u64,
}

impl<H: Header, T: ZeroCopySend + Copy + Debug + 'static> Subscriber<H, T> {
    pub(crate) fn create(
        node: &IpcNode,
        topic: &str,
        opts: &TopicOptions,
    ) -> Result<Self, IpcError> {
        let (full, service) = crate::publisher::open_service::<H, T>(node, topic, opts)?;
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
            received: 0,
        })
    }

    /// The full service name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Takes the next sample if one is there (oldest first; in `Latest` mode the newest).
    pub fn try_recv(&mut self) -> Result<Option<Received<H, T>>, IpcError> {
        take(
            &self.port,
            &self.topic,
            &mut self.tracker,
            &self.latency,
            &mut self.received,
        )
    }

    /// Blocks on the topic's event until a sample arrives or `timeout` passes (`Ok(None)`; also
    /// returned early when a shutdown was requested). Never busy-polls.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Received<H, T>>, IpcError> {
        let Self {
            topic,
            port,
            waiter,
            tracker,
            latency,
            received,
        } = self;
        ports::recv_with_deadline(waiter, timeout, || {
            take(port, topic, tracker, latency, received)
        })
    }

    /// Takes every queued sample and returns only the newest (`None` if none was queued).
    pub fn recv_newest(&mut self) -> Result<Option<Received<H, T>>, IpcError> {
        let mut newest = None;
        while let Some(s) = self.try_recv()? {
            newest = Some(s);
        }
        Ok(newest)
    }

    /// publish→receive latency of every sample received so far.
    pub fn latency(&self) -> LatencyHistogram {
        self.latency.lock().map(|h| h.clone()).unwrap_or_default()
    }

    /// Samples received so far.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Origin tracking state (restarts seen).
    pub fn tracker(&self) -> &OriginTracker {
        &self.tracker
    }
}

type Port<H, T> = iceoryx2::port::subscriber::Subscriber<ipc::Service, [T], H>;

fn take<H: Header, T: ZeroCopySend + Copy + Debug + 'static>(
    port: &Port<H, T>,
    topic: &str,
    tracker: &mut OriginTracker,
    latency: &crate::stats::registry::Shared,
    received: &mut u64,
) -> Result<Option<Received<H, T>>, IpcError> {
    let sample = port.receive().map_err(|e| IpcError::Receive {
        topic: topic.to_string(),
        message: format!("{e:?}"),
    })?;
    Ok(sample.map(|sample| {
        let now = crate::clock::monotonic_ns();
        let h = *sample.user_header();
        let latency_ns = now.saturating_sub(h.publish_ns());
        if let Ok(mut l) = latency.lock() {
            l.record(latency_ns);
        }
        *received += 1;
        let observation = tracker.observe(h.origin(), h.seq());
        Received {
            sample,
            observation,
            latency_ns,
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracker_detects_restart_and_gaps() {
        let mut t = OriginTracker::default();
        assert!(t.observe(1, 0).first);
        assert_eq!(t.observe(1, 1).skipped, 0);
        assert_eq!(t.observe(1, 5).skipped, 3);
        let o = t.observe(2, 0);
        assert!(o.restarted && !o.first && o.skipped == 0);
        assert_eq!(t.restarts(), 1);
    }
}
