//! Image-like topics: camera frames, depth maps, label/mask images.

use crate::impl_header;
use iceoryx2::prelude::ZeroCopySend;

/// Pixel layout of a [`FrameHeader`] payload.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("sol::PixelFormat")]
pub enum PixelFormat {
    /// One byte per pixel, grey.
    #[default]
    Gray8 = 0,
    /// Three bytes per pixel, R, G, B.
    Rgb8 = 1,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn channels(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Rgb8 => 3,
        }
    }
}

/// Header of a camera frame; payload `[u8]` of `stride * height` bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("sol::FrameHeader")]
pub struct FrameHeader {
    /// Index of the frame in the dataset (continues across a camera restart).
    pub seq: u64,
    /// Dataset timestamp in seconds (TUM timestamp or KITTI `times.txt`).
    pub dataset_time_s: f64,
    /// CLOCK_MONOTONIC ns when the image was read from disk / captured.
    pub capture_ns: u64,
    /// CLOCK_MONOTONIC ns at publish (stamped by the transport).
    pub publish_ns: u64,
    /// Random id of the publisher instance (stamped by the transport).
    pub origin: u64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Bytes per row (≥ width × channels).
    pub stride: u32,
    /// Pixel layout.
    pub format: PixelFormat,
    /// Which camera of a rig (0 for monocular).
    pub camera_id: u32,
    /// Explicit padding, keep 0.
    pub reserved: u32,
}
impl_header!(FrameHeader, seq);

impl FrameHeader {
    /// Payload length in bytes implied by the header (`stride * height`).
    pub fn payload_len(&self) -> usize {
        self.stride as usize * self.height as usize
    }
}

/// Header of a depth map; payload `[f32]` metres, `width * height`, row-major, 0 = invalid.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("sol::DepthHeader")]
pub struct DepthHeader {
    /// Sequence number of the frame this depth belongs to.
    pub frame_seq: u64,
    /// Dataset timestamp of that frame, seconds.
    pub dataset_time_s: f64,
    /// CLOCK_MONOTONIC ns at publish (stamped by the transport).
    pub publish_ns: u64,
    /// Random id of the publisher instance (stamped by the transport).
    pub origin: u64,
    /// Depth map width.
    pub width: u32,
    /// Depth map height.
    pub height: u32,
    /// Network weights version (incremented by adaptation); 0 = dataset (sensor) depth.
    pub model_version: u32,
    /// Explicit padding, keep 0.
    pub reserved: u32,
}
impl_header!(DepthHeader, frame_seq);

impl DepthHeader {
    /// Payload length in elements (`width * height`).
    pub fn payload_len(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// What a [`LabelsHeader`] payload holds.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("sol::LabelKind")]
pub enum LabelKind {
    /// Per-pixel semantic class ids.
    #[default]
    SemanticClasses = 0,
    /// Per-pixel instance ids (0 = none).
    Instances = 1,
    /// 1 = dynamic object pixel, 0 = static.
    DynamicMask = 2,
}

/// Header of a label / mask image; payload `[u8]`, `width * height`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("sol::LabelsHeader")]
pub struct LabelsHeader {
    /// Sequence number of the source frame.
    pub frame_seq: u64,
    /// Dataset timestamp of that frame, seconds.
    pub dataset_time_s: f64,
    /// CLOCK_MONOTONIC ns at publish (stamped by the transport).
    pub publish_ns: u64,
    /// Random id of the publisher instance (stamped by the transport).
    pub origin: u64,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// What the bytes mean.
    pub kind: LabelKind,
    /// Network version that produced it.
    pub model_version: u32,
}
impl_header!(LabelsHeader, frame_seq);

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn frame_header_layout_has_no_implicit_padding() {
        assert_eq!(size_of::<PixelFormat>(), 4);
        assert_eq!(size_of::<FrameHeader>(), 64);
        assert_eq!(align_of::<FrameHeader>(), 8);
        assert_eq!(offset_of!(FrameHeader, origin), 32);
        assert_eq!(offset_of!(FrameHeader, width), 40);
        assert_eq!(offset_of!(FrameHeader, format), 52);
        assert_eq!(offset_of!(FrameHeader, reserved), 60);
    }

    #[test]
    fn depth_and_labels_layout() {
        assert_eq!(size_of::<DepthHeader>(), 48);
        assert_eq!(offset_of!(DepthHeader, reserved), 44);
        assert_eq!(size_of::<LabelKind>(), 4);
        assert_eq!(size_of::<LabelsHeader>(), 48);
        assert_eq!(offset_of!(LabelsHeader, model_version), 44);
    }

    #[test]
    fn payload_lengths() {
        let f = FrameHeader {
            width: 10,
            height: 4,
            stride: 32,
            format: PixelFormat::Rgb8,
            ..Default::default()
        };
        assert_eq!(f.payload_len(), 128);
        assert_eq!(PixelFormat::Gray8.channels(), 1);
        let d = DepthHeader {
            width: 7,
            height: 3,
            ..Default::default()
        };
        assert_eq!(d.payload_len(), 21);
    }
}
