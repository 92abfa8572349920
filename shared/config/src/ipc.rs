//! `[ipc]` section: shared-memory transport settings.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which delivery mode the data topics use.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum DeliveryChoice {
    /// `latest` for realtime runs, `lossless` for lockstep runs (default).
    #[default]
    Auto,
    /// Safe overflow, buffer 1, history 1: a slow consumer never blocks the producer.
    Latest,
    /// No overflow, bounded buffer (`lossless_buffer`), the producer waits.
    Lossless,
}

/// Settings of the `[ipc]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// Delivery mode of the data topics (default `auto`).
    pub delivery: DeliveryChoice,
    /// Subscriber buffer of lossless topics, samples (default 4).
    pub lossless_buffer: usize,
    /// Maximum subscribers per data topic (default 4; bounds shared memory: each subscriber
    /// reserves buffer + borrowed samples of the largest payload).
    pub max_subscribers: usize,
    /// Lockstep: re-send a frame when an acknowledgement is missing for this long, ms
    /// (default 2000; covers a consumer restarted mid-frame).
    pub lockstep_resend_ms: u64,
    /// How long the depth and SLAM services wait at start-up for the camera's calibration
    /// (`camera/info`) before they fail naming it, ms (default 30000; the camera publishes it
    /// right after opening its source, and the services start before the camera).
    pub camera_info_timeout_ms: u64,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            delivery: DeliveryChoice::Auto,
            lossless_buffer: 4,
            max_subscribers: 4,
            lockstep_resend_ms: 2_000,
            camera_info_timeout_ms: 30_000,
        }
    }
}

impl IpcConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        if self.lossless_buffer == 0 {
            return Err(crate::invalid(
                origin,
                "ipc.lossless_buffer",
                0,
                "must be >= 1",
            ));
        }
        if !(1..=64).contains(&self.max_subscribers) {
            return Err(crate::invalid(
                origin,
                "ipc.max_subscribers",
                self.max_subscribers,
                "must be in 1..=64",
            ));
        }
        if self.camera_info_timeout_ms == 0 {
            return Err(crate::invalid(
                origin,
                "ipc.camera_info_timeout_ms",
                0,
                "must be >= 1",
            ));
        }
        Ok(())
    }
}
