//! Borrowed grey images and the RGB → grey conversion.

use super::FeatureError;

/// A borrowed 8-bit grey image (row-major, `stride` bytes per row).
#[derive(Debug, Clone, Copy)]
pub struct GrayImageView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> GrayImageView<'a> {
    /// Wraps a tightly packed buffer (`stride == width`).
    pub fn new(data: &'a [u8], width: usize, height: usize) -> Result<Self, FeatureError> {
        Self::with_stride(data, width, height, width)
    }

    /// Wraps a buffer whose rows are `stride` bytes apart (`stride >= width`).
    pub fn with_stride(
        data: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, FeatureError> {
        let needed = if height == 0 {
            0
        } else {
            (height - 1) * stride + width
        };
        if stride < width || data.len() < needed {
            return Err(FeatureError::ImageBuffer {
                width,
                height,
                stride,
                len: data.len(),
            });
        }
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row stride in bytes.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Row `y` (exactly `width` bytes). Panics if `y >= height` (internal use only).
    pub fn row(&self, y: usize) -> &'a [u8] {
        &self.data[y * self.stride..y * self.stride + self.width]
    }
}

/// Converts packed RGB (3 bytes per pixel) to grey into `out` (`width × height` bytes), with
/// OpenCV's fixed-point BT.601 weights (`Y = (4899 R + 9617 G + 1868 B + 2^13) >> 14`), so
/// both sides of a comparison with OpenCV see the same grey image.
pub fn rgb_to_gray(
    rgb: &[u8],
    width: usize,
    height: usize,
    out: &mut [u8],
) -> Result<(), FeatureError> {
    let n = width * height;
    if rgb.len() < 3 * n {
        return Err(FeatureError::ImageBuffer {
            width,
            height,
            stride: 3 * width,
            len: rgb.len(),
        });
    }
    if out.len() < n {
        return Err(FeatureError::ImageBuffer {
            width,
            height,
            stride: width,
            len: out.len(),
        });
    }
    for (o, p) in out[..n].iter_mut().zip(rgb[..3 * n].chunks_exact(3)) {
        let y = 4899 * p[0] as u32 + 9617 * p[1] as u32 + 1868 * p[2] as u32 + (1 << 13);
        *o = (y >> 14) as u8;
    }
    Ok(())
}
