//! Delivery modes and per-topic options.

use std::time::Duration;

/// How a topic trades freshness against completeness.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeliveryMode {
    /// Safe overflow, subscriber buffer 1, history 1: a slow consumer never blocks the producer
    /// and always gets the newest sample; a late subscriber gets the last one. For realtime runs.
    Latest,
    /// No overflow, bounded buffer: the producer waits while a subscriber's buffer is full.
    /// A dead subscriber is cleaned up while waiting, so it never blocks forever. For lockstep runs.
    Lossless {
        /// Subscriber buffer in samples.
        buffer: usize,
    },
    /// Safe overflow with a bounded buffer: never blocks, keeps the newest `buffer` samples.
    /// For control messages and heartbeats.
    Queue {
        /// Subscriber buffer in samples.
        buffer: usize,
    },
}

impl DeliveryMode {
    pub(crate) fn safe_overflow(self) -> bool {
        !matches!(self, DeliveryMode::Lossless { .. })
    }

    pub(crate) fn buffer(self) -> usize {
        match self {
            DeliveryMode::Latest => 1,
            DeliveryMode::Lossless { buffer } | DeliveryMode::Queue { buffer } => buffer.max(1),
        }
    }

    pub(crate) fn history(self) -> usize {
        match self {
            DeliveryMode::Latest => 1,
            _ => 0,
        }
    }
}

/// Options of one topic. Every process opening the topic must use the same values
/// (iceoryx2 rejects incompatible settings with [`crate::IpcError::Service`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopicOptions {
    /// Delivery mode.
    pub mode: DeliveryMode,
    /// Maximum simultaneous subscribers (each reserves `buffer + 2` samples of shared memory).
    pub max_subscribers: usize,
    /// Maximum simultaneous publishers (≥ 2 so a restarted publisher can open while the dead one
    /// is not yet cleaned up).
    pub max_publishers: usize,
    /// Initial maximum payload elements per sample (slices grow by power of two beyond this).
    pub max_slice_len: usize,
    /// Lossless only: give up on a full subscriber after this long (`None` = wait until it
    /// reads or dies).
    pub max_block: Option<Duration>,
}

impl TopicOptions {
    /// Options for a data topic in `mode` with the default limits.
    pub fn new(mode: DeliveryMode) -> Self {
        Self {
            mode,
            max_subscribers: 4,
            max_publishers: 2,
            max_slice_len: 640 * 480 * 3,
            max_block: None,
        }
    }

    /// Options of the depth-request topic (`topics::DEPTH_REQUESTS`) given the data topics':
    /// a never-blocking queue of 4 frames (a request is never overwritten by the next frame,
    /// unlike [`DeliveryMode::Latest`]; the SLAM asks for a few frames per second at most).
    pub fn requests(data: TopicOptions) -> Self {
        Self {
            mode: DeliveryMode::Queue { buffer: 4 },
            ..data
        }
    }

    /// Options of an event topic (`topics::KEYFRAMES`) given the data topics': every event
    /// matters, not only the newest, so where data topics keep only the newest sample
    /// ([`DeliveryMode::Latest`], realtime) events get a never-blocking queue of 8 (a keyframe
    /// or two per second against a consumer busy for a second at most); lossless data topics
    /// (lockstep) stay lossless.
    pub fn events(data: TopicOptions) -> Self {
        match data.mode {
            DeliveryMode::Latest => Self {
                mode: DeliveryMode::Queue { buffer: 8 },
                ..data
            },
            _ => data,
        }
    }

    /// Options of the control / heartbeat / ack topics: a never-blocking queue of 64, up to 16
    /// publishers and subscribers.
    pub fn control() -> Self {
        Self {
            mode: DeliveryMode::Queue { buffer: 64 },
            max_subscribers: 16,
            max_publishers: 16,
            max_slice_len: 1,
            max_block: None,
        }
    }

    /// Options of the calibration topic (`topics::CAMERA_INFO`): newest sample only, history 1
    /// (a late subscriber gets the last calibration once the camera updates its connections),
    /// never blocking the camera; up to 16 subscribers, 2 publishers (a restarted camera opens
    /// while the dead one is not yet cleaned up).
    pub fn camera_info() -> Self {
        Self {
            mode: DeliveryMode::Latest,
            max_subscribers: 16,
            max_publishers: 2,
            max_slice_len: 1,
            max_block: None,
        }
    }

    /// Sets the initial maximum slice length.
    pub fn with_max_slice_len(mut self, len: usize) -> Self {
        self.max_slice_len = len.max(1);
        self
    }
}
