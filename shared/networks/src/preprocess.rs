//! Image → network input: one bilinear (half-pixel) resize per frame into a reusable buffer,
//! greyscale replicated to three channels, normalisation as `graph.json` states.

use crate::error::{NetError, Result};
use crate::graph::Normalization;
use crate::kernels::resize::{bilinear_taps, Tap};

/// Pixel layout of an input image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelLayout {
    /// One byte per pixel (replicated to R = G = B).
    Gray8,
    /// Three bytes per pixel, R G B.
    Rgb8,
}

/// A borrowed 8-bit image (e.g. a frame payload received over IPC, without a copy).
#[derive(Debug, Clone, Copy)]
pub struct ImageRef<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Bytes from one row to the next.
    pub stride: usize,
    /// Pixel layout.
    pub layout: PixelLayout,
    /// Pixel bytes (at least `stride · (height − 1) + width · channels`).
    pub data: &'a [u8],
}

impl<'a> ImageRef<'a> {
    /// A tightly packed image.
    pub fn packed(width: usize, height: usize, layout: PixelLayout, data: &'a [u8]) -> Self {
        let ch = if layout == PixelLayout::Rgb8 { 3 } else { 1 };
        Self {
            width,
            height,
            stride: width * ch,
            layout,
            data,
        }
    }

    /// Bytes per pixel.
    pub fn channels(&self) -> usize {
        match self.layout {
            PixelLayout::Gray8 => 1,
            PixelLayout::Rgb8 => 3,
        }
    }

    /// Checks the buffer covers the declared size.
    pub fn validate(&self) -> Result<()> {
        let ch = self.channels();
        if self.width == 0 || self.height == 0 {
            return Err(NetError::Input(format!(
                "empty image {}×{}",
                self.width, self.height
            )));
        }
        let need = self.stride * (self.height - 1) + self.width * ch;
        if self.stride < self.width * ch || self.data.len() < need {
            return Err(NetError::Input(format!(
                "image {}×{} stride {} needs {need} bytes, has {}",
                self.width,
                self.height,
                self.stride,
                self.data.len()
            )));
        }
        Ok(())
    }
}

/// Resizes images to the network input, reusing its sampling tables and output buffer.
pub struct Preprocessor {
    out_w: usize,
    out_h: usize,
    norm: Normalization,
    cached_in: (usize, usize),
    xs: Vec<Tap>,
    ys: Vec<Tap>,
    buffer: Vec<f32>,
}

impl Preprocessor {
    /// For a network input of `out_w × out_h` with normalisation `norm`.
    pub fn new(out_w: usize, out_h: usize, norm: Normalization) -> Self {
        Self {
            out_w,
            out_h,
            norm,
            cached_in: (0, 0),
            xs: Vec::new(),
            ys: Vec::new(),
            buffer: vec![0.0; 3 * out_w * out_h],
        }
    }

    /// The input normalisation this applies.
    pub fn normalization(&self) -> Normalization {
        self.norm
    }

    /// The buffer written by the last [`Self::run`].
    pub fn buffer(&self) -> &[f32] {
        &self.buffer
    }

    /// Resizes and normalises `img` into the internal `3 × H × W` planar buffer and returns it.
    pub fn run(&mut self, img: &ImageRef<'_>) -> Result<&[f32]> {
        img.validate()?;
        if self.cached_in != (img.width, img.height) {
            self.xs = bilinear_taps(img.width, self.out_w, false);
            self.ys = bilinear_taps(img.height, self.out_h, false);
            self.cached_in = (img.width, img.height);
        }
        let ch = img.channels();
        let plane = self.out_w * self.out_h;
        let (off, sc) = (self.norm.offset, self.norm.scale);
        for (oy, ty) in self.ys.iter().enumerate() {
            let r0 = &img.data[ty.i0 * img.stride..];
            let r1 = &img.data[ty.i1 * img.stride..];
            for (ox, tx) in self.xs.iter().enumerate() {
                for c in 0..3 {
                    let cc = if ch == 1 { 0 } else { c };
                    let p = |row: &[u8], x: usize| f32::from(row[x * ch + cc]);
                    let top = p(r0, tx.i0) + tx.f * (p(r0, tx.i1) - p(r0, tx.i0));
                    let bot = p(r1, tx.i0) + tx.f * (p(r1, tx.i1) - p(r1, tx.i0));
                    let v = top + ty.f * (bot - top);
                    self.buffer[c * plane + oy * self.out_w + ox] = (v - off) * sc;
                }
            }
        }
        Ok(&self.buffer)
    }
}

/// Bilinearly (half-pixel) resamples a `w × h` map to `out_w × out_h` into `out`; zero
/// (invalid) samples are not blended: a pixel any of whose taps is zero takes its nearest tap.
pub fn upsample_map(
    src: &[f32],
    (w, h): (usize, usize),
    (out_w, out_h): (usize, usize),
    out: &mut Vec<f32>,
) {
    let xs = bilinear_taps(w, out_w, false);
    let ys = bilinear_taps(h, out_h, false);
    out.clear();
    out.resize(out_w * out_h, 0.0);
    for (oy, ty) in ys.iter().enumerate() {
        for (ox, tx) in xs.iter().enumerate() {
            let a = src[ty.i0 * w + tx.i0];
            let b = src[ty.i0 * w + tx.i1];
            let c = src[ty.i1 * w + tx.i0];
            let d = src[ty.i1 * w + tx.i1];
            out[oy * out_w + ox] = if a > 0.0 && b > 0.0 && c > 0.0 && d > 0.0 {
                let top = a + tx.f * (b - a);
                let bot = c + tx.f * (d - c);
                top + ty.f * (bot - top)
            } else {
                let yy = if ty.f < 0.5 { ty.i0 } else { ty.i1 };
                let xx = if tx.f < 0.5 { tx.i0 } else { tx.i1 };
                src[yy * w + xx]
            };
        }
    }
}
