//! [`Publisher`]: header + slice payload, loaned uninitialised from shared memory and filled in
//! place (zero-copy), stamped and sent, then the paired event is notified.

use crate::error::IpcError;
use crate::node::IpcNode;
use crate::options::TopicOptions;
use crate::ports;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use sol_messages::Header;
use std::fmt::Debug;
use std::mem::MaybeUninit;
use std::time::{Duration, Instant};

/// Publishes `H` headers with `[T]` payloads on one topic.
pub struct Publisher<H: Header, T: ZeroCopySend + Copy + Debug + 'static> {
    topic: String,
    origin: u64,
    service: PubSubFactory<ipc::Service, [T], H>,
    port: iceoryx2::port::publisher::Publisher<ipc::Service, [T], H>,
    notifier: Notifier<ipc::Service>,
    sent: std::cell::Cell<u64>,
    /// The same count, shared with the stats registry.
    sent_shared: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// The pub-sub service of a slice topic.
pub(crate) type SliceService<H, T> = PubSubFactory<ipc::Service, [T], H>;

/// Opens the pub-sub service of a slice topic with the options every side must share.
pub(crate) fn open_service<H: Header, T: ZeroCopySend + Copy + Debug + 'static>(
    node: &IpcNode,
    topic: &str,
    opts: &TopicOptions,
) -> Result<(String, SliceService<H, T>), IpcError> {
    let (full, sn) = node.service_name(topic)?;
    let service = ports::with_retry(&full, || {
        ports::with_topic_options(
            node.inner()
                .service_builder(&sn)
                .publish_subscribe::<[T]>()
                .user_header::<H>(),
            opts,
        )
        .open_or_create()
    })?;
    Ok((full, service))
}

impl<H: Header, T: ZeroCopySend + Copy + Debug + 'static> Publisher<H, T> {
    pub(crate) fn create(
        node: &IpcNode,
        topic: &str,
        opts: &TopicOptions,
    ) -> Result<Self, IpcError> {
        let (full, service) = open_service::<H, T>(node, topic, opts)?;
        let handler =
            ports::backpressure_handler(node.config().clone(), full.clone(), opts.max_block);
        let port = service
            .publisher_builder()
            .initial_max_slice_len(opts.max_slice_len)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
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
            sent: std::cell::Cell::new(0),
            sent_shared,
        })
    }

    /// The full service name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// This publisher instance's origin id (stamped into every header).
    pub fn origin(&self) -> u64 {
        self.origin
    }

    /// Samples sent so far.
    pub fn sent(&self) -> u64 {
        self.sent.get()
    }

    /// Number of subscribers currently attached to the topic.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Connects to subscribers that appeared since the last send and delivers the history
    /// (newest sample in `Latest` mode) to them. Sends do this themselves; call it when idle, or
    /// a late subscriber waits for the next send.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.port.update_connections().map_err(|e| IpcError::Send {
            topic: self.topic.clone(),
            message: format!("update_connections: {e:?}"),
        })
    }

    /// Waits until at least `n` subscribers are attached (and connected), up to `timeout`.
    pub fn wait_for_subscribers(&self, n: usize, timeout: Duration) -> Result<(), IpcError> {
        let start = Instant::now();
        while self.subscriber_count() < n {
            if start.elapsed() > timeout || crate::signals::shutdown_requested() {
                return Err(IpcError::Timeout {
                    topic: self.topic.clone(),
                    what: format!("{n} subscriber(s)"),
                    waited_ms: start.elapsed().as_millis() as u64,
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        self.update_connections()
    }

    /// Loans an uninitialised sample of `len` payload elements from shared memory; the header
    /// starts as `H::default()`.
    pub fn loan(&self, len: usize) -> Result<Loan<'_, H, T>, IpcError> {
        let sample = self
            .port
            .loan_slice_uninit(len)
            .map_err(|e| IpcError::Loan {
                topic: self.topic.clone(),
                len,
                message: format!("{e:?}"),
            })?;
        Ok(Loan {
            publisher: self,
            sample,
            initialised: len == 0,
        })
    }

    /// Convenience: loans, copies `payload` and sends `header`. Returns the receiver count.
    pub fn publish_copy(&self, header: H, payload: &[T]) -> Result<usize, IpcError> {
        let mut loan = self.loan(payload.len())?;
        *loan.header_mut() = header;
        loan.write_from_fn(|i| payload[i]);
        loan.send_inner()
    }

    fn notify(&self) {
        if let Err(e) = self.notifier.notify() {
            tracing::debug!(topic = self.topic, error = ?e, "notify failed");
        }
    }
}

/// A loaned, not yet sent sample: fill the header and the payload in place, then [`Loan::send`].
pub struct Loan<'a, H: Header, T: ZeroCopySend + Copy + Debug + 'static> {
    publisher: &'a Publisher<H, T>,
    sample: SampleMutUninit<ipc::Service, [MaybeUninit<T>], H>,
    initialised: bool,
}

impl<H: Header, T: ZeroCopySend + Copy + Debug + 'static> Loan<'_, H, T> {
    /// The header, to fill in (`origin` and `publish_ns` are stamped on send).
    pub fn header_mut(&mut self) -> &mut H {
        self.sample.user_header_mut()
    }

    /// Number of payload elements.
    pub fn len(&self) -> usize {
        self.sample.payload().len()
    }

    /// Whether the payload is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The uninitialised payload in shared memory; after writing every element call
    /// [`Loan::assume_init`].
    pub fn payload_uninit_mut(&mut self) -> &mut [MaybeUninit<T>] {
        self.sample.payload_mut()
    }

    /// Marks the payload as fully written.
    ///
    /// # Safety
    /// Every element of [`Loan::payload_uninit_mut`] must have been written.
    pub unsafe fn assume_init(&mut self) {
        self.initialised = true;
    }

    /// Copies `src` into the payload; elements beyond `src.len()` are set to `T` from `fill`.
    pub fn write_from_slice_or(&mut self, src: &[T], fill: T) {
        let dst = self.sample.payload_mut();
        let n = src.len().min(dst.len());
        for (d, s) in dst[..n].iter_mut().zip(src) {
            d.write(*s);
        }
        for d in &mut dst[n..] {
            d.write(fill);
        }
        self.initialised = true;
    }

    /// Copies `src` into the payload (a missing tail is zero-filled when `T: Default`).
    pub fn write_from_slice(&mut self, src: &[T])
    where
        T: Default,
    {
        self.write_from_slice_or(src, T::default());
    }

    /// Writes every element from `f(index)`.
    pub fn write_from_fn(&mut self, mut f: impl FnMut(usize) -> T) {
        for (i, d) in self.sample.payload_mut().iter_mut().enumerate() {
            d.write(f(i));
        }
        self.initialised = true;
    }

    /// Gives the payload as an initialised slice, filling it with `fill` first.
    pub fn payload_filled(&mut self, fill: T) -> &mut [T] {
        if !self.initialised {
            self.write_from_fn(|_| fill);
        }
        let p = self.sample.payload_mut();
        // SAFETY: every element was written above (or before, `initialised` is only set after a
        // full write); MaybeUninit<T> has the layout of T.
        unsafe { &mut *(p as *mut [MaybeUninit<T>] as *mut [T]) }
    }

    fn send_inner(mut self) -> Result<usize, IpcError> {
        if !self.initialised {
            return Err(IpcError::Uninitialised {
                topic: self.publisher.topic.clone(),
            });
        }
        let origin = self.publisher.origin;
        let h = self.sample.user_header_mut();
        h.set_origin(origin);
        h.set_publish_ns(crate::clock::monotonic_ns());
        // SAFETY: `initialised` is only true after every payload element was written.
        let sample = unsafe { self.sample.assume_init() };
        let n = sample.send().map_err(|e| IpcError::Send {
            topic: self.publisher.topic.clone(),
            message: format!("{e:?}"),
        })?;
        self.publisher.notify();
        self.publisher.sent.set(self.publisher.sent.get() + 1);
        self.publisher
            .sent_shared
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Ok(n)
    }

    /// Stamps `origin` and `publish_ns`, sends, and notifies subscribers; returns how many
    /// subscribers received it. Fails if the payload was not written.
    pub fn send(self) -> Result<usize, IpcError> {
        self.send_inner()
    }
}
