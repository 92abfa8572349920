//! Raw CPU kernels on contiguous NCHW `f32` slices. Each writes into a caller-owned output.
//!
//! They are wrapped as candle custom ops in [`crate::ops`]; keeping them free of candle makes
//! them easy to test against naive references.

pub mod activation;
pub mod depthwise;
mod dw_block;
pub mod im2col;
pub mod pointwise;
pub mod resize;

/// Zero padding applied on each side of a feature map, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pad2d {
    /// Rows added above.
    pub top: usize,
    /// Rows added below.
    pub bottom: usize,
    /// Columns added on the left.
    pub left: usize,
    /// Columns added on the right.
    pub right: usize,
}

/// Geometry of a 2-D convolution window, shared by the dense and depthwise kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride (same along both axes).
    pub stride: usize,
    /// Dilation (same along both axes).
    pub dilation: usize,
    /// Zero padding.
    pub pad: Pad2d,
}

impl Window {
    /// Output size for an `h × w` input.
    pub fn output_size(&self, h: usize, w: usize) -> (usize, usize) {
        let eff_h = (self.kh - 1) * self.dilation + 1;
        let eff_w = (self.kw - 1) * self.dilation + 1;
        let ph = h + self.pad.top + self.pad.bottom;
        let pw = w + self.pad.left + self.pad.right;
        (
            (ph.saturating_sub(eff_h)) / self.stride + 1,
            (pw.saturating_sub(eff_w)) / self.stride + 1,
        )
    }

    /// For kernel column `kx`, the range of output columns whose input column lies inside
    /// `0..w`: `ix = ox*stride + kx*dilation - left`.
    #[inline]
    pub(crate) fn valid_out_range(
        k: usize,
        dilation: usize,
        stride: usize,
        pad_before: usize,
        in_len: usize,
        out_len: usize,
    ) -> (usize, usize) {
        let off = k * dilation;
        // ox*stride + off >= pad_before
        let lo = if off >= pad_before {
            0
        } else {
            (pad_before - off).div_ceil(stride)
        };
        // ox*stride + off - pad_before <= in_len - 1
        let lim = in_len + pad_before;
        let hi = if off >= lim {
            0
        } else {
            ((lim - off - 1) / stride + 1).min(out_len)
        };
        (lo.min(hi), hi)
    }
}

/// TensorFlow `SAME` padding for one axis: total = max((ceil(n/s)-1)*s + (k-1)*d + 1 - n, 0),
/// the smaller half before.
pub fn tf_same_pad(n: usize, k: usize, stride: usize, dilation: usize) -> (usize, usize) {
    let out = n.div_ceil(stride);
    let need = (out - 1) * stride + (k - 1) * dilation + 1;
    let total = need.saturating_sub(n);
    (total / 2, total - total / 2)
}

/// Number of worker threads the kernels may use (the current rayon pool's size).
pub fn threads() -> usize {
    rayon::current_num_threads()
}
