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
    rows: Vec<f32>,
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
            rows: Vec::new(),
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
        let (ow, plane) = (self.out_w, self.out_w * self.out_h);
        let (off, sc) = (self.norm.offset, self.norm.scale);
        // Separable: each source row a tap needs is resampled horizontally once (the same
        // arithmetic as a per-pixel bilinear blend: top/bottom lerps, then the vertical one).
        self.rows.resize(2 * 3 * ow, 0.0);
        let (top, bot) = self.rows.split_at_mut(3 * ow);
        let mut cached = [usize::MAX; 2];
        for (oy, ty) in self.ys.iter().enumerate() {
            let src = |i: usize| &img.data[i * img.stride..];
            if cached[0] != ty.i0 {
                if cached[1] == ty.i0 {
                    top.copy_from_slice(bot);
                } else {
                    horizontal(src(ty.i0), ch, &self.xs, ow, top);
                }
                cached[0] = ty.i0;
            }
            if cached[1] != ty.i1 {
                if cached[0] == ty.i1 {
                    bot.copy_from_slice(top);
                } else {
                    horizontal(src(ty.i1), ch, &self.xs, ow, bot);
                }
                cached[1] = ty.i1;
            }
            for c in 0..3 {
                let (t, b) = (&top[c * ow..(c + 1) * ow], &bot[c * ow..(c + 1) * ow]);
                let dst = &mut self.buffer[c * plane + oy * ow..c * plane + (oy + 1) * ow];
                for ((d, &t), &b) in dst.iter_mut().zip(t).zip(b) {
                    *d = (t + ty.f * (b - t) - off) * sc;
                }
            }
        }
        Ok(&self.buffer)
    }
}

/// Horizontal bilinear resample of one 8-bit row (`ch` = 1 or 3 bytes per pixel) into three
/// planar rows of `ow` values (greyscale replicated).
fn horizontal(row: &[u8], ch: usize, xs: &[Tap], ow: usize, out: &mut [f32]) {
    for c in 0..3 {
        let cc = if ch == 1 { 0 } else { c };
        for (d, tx) in out[c * ow..(c + 1) * ow].iter_mut().zip(xs) {
            let a = f32::from(row[tx.i0 * ch + cc]);
            let b = f32::from(row[tx.i1 * ch + cc]);
            *d = a + tx.f * (b - a);
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-pixel definition: bilinear blend of the four taps, then normalisation.
    fn naive(img: &ImageRef<'_>, ow: usize, oh: usize, norm: Normalization) -> Vec<f32> {
        let xs = bilinear_taps(img.width, ow, false);
        let ys = bilinear_taps(img.height, oh, false);
        let ch = img.channels();
        let mut out = vec![0.0; 3 * ow * oh];
        for (oy, ty) in ys.iter().enumerate() {
            for (ox, tx) in xs.iter().enumerate() {
                for c in 0..3 {
                    let cc = if ch == 1 { 0 } else { c };
                    let p = |y: usize, x: usize| f32::from(img.data[y * img.stride + x * ch + cc]);
                    let top = p(ty.i0, tx.i0) + tx.f * (p(ty.i0, tx.i1) - p(ty.i0, tx.i0));
                    let bot = p(ty.i1, tx.i0) + tx.f * (p(ty.i1, tx.i1) - p(ty.i1, tx.i0));
                    let v = top + ty.f * (bot - top);
                    out[c * ow * oh + oy * ow + ox] = (v - norm.offset) * norm.scale;
                }
            }
        }
        out
    }

    #[test]
    fn separable_resize_equals_per_pixel_blend_bit_for_bit() {
        let norm = Normalization {
            offset: 128.0,
            scale: 1.0 / 128.0,
        };
        for (layout, ch) in [(PixelLayout::Rgb8, 3), (PixelLayout::Gray8, 1)] {
            let (w, h, stride) = (37, 23, 37 * ch + 5);
            let data: Vec<u8> = (0..stride * h)
                .map(|i: usize| (i.wrapping_mul(2654435761) >> 11) as u8)
                .collect();
            let img = ImageRef {
                width: w,
                height: h,
                stride,
                layout,
                data: &data,
            };
            for (ow, oh) in [(16, 11), (50, 40), (37, 23)] {
                let mut pre = Preprocessor::new(ow, oh, norm);
                let got = pre.run(&img).unwrap().to_vec();
                let want = naive(&img, ow, oh, norm);
                assert!(
                    got.iter()
                        .zip(&want)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{layout:?} {ow}x{oh}"
                );
            }
        }
    }
}
