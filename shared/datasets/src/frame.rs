//! The frame a [`crate::FrameSource`] fills: pixels, timestamp, optional dataset depth.

use std::path::PathBuf;

/// Pixel layout of [`Frame::pixels`]: rows are tightly packed (stride = width × bytes per pixel).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// One byte of luma per pixel.
    #[default]
    Gray8,
    /// Three bytes R, G, B per pixel.
    Rgb8,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
            PixelFormat::Rgb8 => 3,
        }
    }
}

/// Which pixel format a source should deliver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputFormat {
    /// Whatever the file holds: Gray8 for greyscale files, Rgb8 for colour (alpha dropped).
    #[default]
    Native,
    /// Always greyscale (colour converted with BT.601 luma weights).
    Gray8,
    /// Always RGB (greyscale replicated to three channels).
    Rgb8,
}

/// One camera frame. A caller keeps one `Frame` and passes it to
/// [`crate::FrameSource::read_next`] again and again: the pixel and depth buffers keep their
/// capacity, so steady-state reading does not allocate.
#[derive(Debug, Clone, Default)]
pub struct Frame {
    /// Sequence number: the frame's index in the dataset (stable across restarts and `seek`).
    pub seq: u64,
    /// Dataset timestamp in seconds (TUM/KITTI time, or index / rate for image folders).
    pub timestamp: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Layout of `pixels`.
    pub format: PixelFormat,
    /// Row-major pixels, `height × width × format.bytes_per_pixel()` bytes.
    pub pixels: Vec<u8>,
    /// The dataset's own depth in metres, row-major `height × width`, 0 = no measurement.
    /// Empty when the source has no depth for this frame or depth loading is off.
    pub depth: Vec<f32>,
    /// The image file the frame came from.
    pub image_path: PathBuf,
}

impl Frame {
    /// Row stride of `pixels` in bytes.
    pub fn stride(&self) -> usize {
        self.width as usize * self.format.bytes_per_pixel()
    }

    /// True when `depth` holds a depth map for this frame.
    pub fn has_depth(&self) -> bool {
        !self.depth.is_empty()
    }
}
