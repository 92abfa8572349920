//! sol-messages: the fixed-layout message types that sol's services exchange over iceoryx2.
//!
//! Every topic carries a `#[repr(C)]` + [`ZeroCopySend`] *user header* and, for images, a dynamically
//! sized payload slice (`[u8]` pixels, `[f32]` depth in metres, `[FeatureMatch]`). Small messages
//! (pose, loss report, heartbeat, control, camera calibration) are fixed-size and carry no slice.
//!
//! Layout rules, checked by the tests at the bottom of each module:
//! - fields ordered 8-byte first, then 4-byte, with explicit `reserved` padding, so no header has
//!   implicit padding bytes (shared memory is read by other processes; no uninitialised bytes);
//! - enums are `#[repr(C)]` fieldless (4 bytes) with explicit discriminants;
//! - every header carries a sequence number, a publish time (`publish_ns`, CLOCK_MONOTONIC, so it
//!   is comparable across processes on one machine) and an `origin`: a random `u64` chosen when the
//!   publisher is created, so a restarted publisher is recognised although its sequence restarts.
//!
//! The [`Header`] trait gives `sol-ipc` uniform access to `seq`, `origin` and `publish_ns`, which the
//! transport stamps itself on send and uses for latency statistics and restart detection.
//!
//! ```
//! use sol_messages::{FrameHeader, PixelFormat, Header};
//! let mut h = FrameHeader { width: 640, height: 480, stride: 640 * 3, format: PixelFormat::Rgb8, ..Default::default() };
//! h.seq = 7;
//! assert_eq!(h.payload_len(), 640 * 480 * 3);
//! assert_eq!(Header::seq(&h), 7);
//! ```
#![warn(missing_docs)]

mod camera_info;
mod control;
mod images;
mod slam;

pub use camera_info::{CameraInfo, DistortionModel, SourceKind, SOURCE_BYTES};
pub use control::{Control, ControlCommand, Heartbeat, ServiceKind, ServicePhase};
pub use images::{DepthHeader, FrameHeader, LabelKind, LabelsHeader, PixelFormat};
pub use slam::{FeatureMatch, KeyframeHeader, LossReport, LossTerms, PoseMsg, TrackingState};

/// Re-export so downstream crates can name the trait without depending on iceoryx2 directly.
pub use iceoryx2::prelude::ZeroCopySend;

/// Names of the SLAM service's latency histograms in its stats file: written by the service,
/// read by the supervisor's run report, so both sides name them from here.
pub mod slam_histograms {
    /// Camera publish → pose publish of one frame.
    pub const GLASS_TO_POSE: &str = "glass_to_pose";
    /// The tracker's own time on one frame (`sol_slam::TrackResult::tracking_s`: extraction
    /// to keyframe decision), without the lockstep wait below.
    pub const TRACKING_TIME: &str = "tracking_time";
    /// Lockstep runs only: the wait for local mapping after each frame
    /// (`sol_slam::TrackResult::mapping_wait_s`), which a realtime run does not have; the
    /// report gives it as `tracking.lockstep_mapping_wait_ms`.
    pub const LOCKSTEP_MAPPING_WAIT: &str = "tracking_lockstep_mapping_wait";
    /// The tracker's stages (`sol_slam::TrackTimings`): histogram name and the key the report
    /// gives it under `tracking.stage_ms`.
    pub const TRACKING_STAGES: [(&str, &str); 4] = [
        ("tracking_extract", "extract"),
        ("tracking_prepare", "prepare"),
        ("tracking_pose", "pose"),
        ("tracking_keyframe", "keyframe"),
    ];
}

/// Names of the depth service's latency histograms in its stats file (end-to-end paths of
/// `report.json` `realtime.latency_paths`), written by the service, read by the report.
pub mod depth_histograms {
    /// Camera publish of a frame → publish of its depth map.
    pub const FRAME_TO_DEPTH: &str = "frame_to_depth";
    /// Publish of a keyframe event → the first inference whose refiners learned from it.
    pub const KEYFRAME_TO_REFINED: &str = "keyframe_to_refined_inference";
}

/// Sentinel for "no sequence number" (e.g. a heartbeat before the first frame).
pub const NO_SEQ: u64 = u64::MAX;

/// Uniform access to the transport-relevant fields of every message header.
///
/// `sol-ipc` stamps `origin` and `publish_ns` on send, so services only fill the domain fields.
pub trait Header: Copy + Default + core::fmt::Debug + ZeroCopySend + 'static {
    /// The sequence number the message refers to (frame seq, keyframe seq, step, counter…).
    fn seq(&self) -> u64;
    /// Random id of the publisher instance that sent the message.
    fn origin(&self) -> u64;
    /// Sets the publisher instance id (done by the transport).
    fn set_origin(&mut self, origin: u64);
    /// CLOCK_MONOTONIC nanoseconds at publish.
    fn publish_ns(&self) -> u64;
    /// Sets the publish time (done by the transport right before sending).
    fn set_publish_ns(&mut self, ns: u64);
}

/// Implements [`Header`] for a struct with fields `origin`, `publish_ns` and the given seq field.
macro_rules! impl_header {
    ($t:ty, $seq:ident) => {
        impl $crate::Header for $t {
            fn seq(&self) -> u64 {
                self.$seq
            }
            fn origin(&self) -> u64 {
                self.origin
            }
            fn set_origin(&mut self, origin: u64) {
                self.origin = origin;
            }
            fn publish_ns(&self) -> u64 {
                self.publish_ns
            }
            fn set_publish_ns(&mut self, ns: u64) {
                self.publish_ns = ns;
            }
        }
    };
}
pub(crate) use impl_header;

/// A 3×4 row-major rigid transform `[R | t]`; the identity.
pub const IDENTITY_3X4: [f64; 12] = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];

#[cfg(test)]
mod tests {
    use super::*;

    fn is_zero_copy<T: ZeroCopySend>() {}

    #[test]
    fn all_types_are_zero_copy_send() {
        is_zero_copy::<FrameHeader>();
        is_zero_copy::<DepthHeader>();
        is_zero_copy::<LabelsHeader>();
        is_zero_copy::<PoseMsg>();
        is_zero_copy::<KeyframeHeader>();
        is_zero_copy::<FeatureMatch>();
        is_zero_copy::<LossReport>();
        is_zero_copy::<LossTerms>();
        is_zero_copy::<Heartbeat>();
        is_zero_copy::<Control>();
        is_zero_copy::<CameraInfo>();
    }

    #[test]
    fn type_names_are_stable() {
        // SAFETY: `type_name` is only unsafe because iceoryx2 uses it for type matching.
        let name = unsafe { <FrameHeader as ZeroCopySend>::type_name() };
        assert_eq!(name, "sol::FrameHeader");
    }
}
