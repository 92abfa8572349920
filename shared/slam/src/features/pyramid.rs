//! The image pyramid: levels in preallocated, bordered buffers that share one row stride.

use super::{blur, FeatureError, GrayImageView};

/// Border (px) of reflected pixels around every pyramid level, enough for the orientation
/// disc (radius 15) and the rotated BRIEF pattern (≤ 14 px) around a keypoint at least 3 px
/// inside the level, and for the 7×7 blur that feeds the pattern.
pub const BORDER: usize = 16;

/// Smallest level side accepted (a level must hold a FAST cell and its reflection).
pub(crate) const MIN_LEVEL_SIDE: usize = 2 * BORDER + 8;

/// Geometry of one level.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LevelGeom {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Index of pixel (0, 0) in the level buffer.
    pub origin: usize,
    /// Level-0 pixels per level pixel, horizontally (`w0 / w`).
    pub map_x: f32,
    /// Level-0 pixels per level pixel, vertically (`h0 / h`).
    pub map_y: f32,
}

impl LevelGeom {
    /// Level-0 coordinates of level pixel `(x, y)` (inverse of the pixel-centre resampling map).
    #[inline]
    pub fn to_level0(self, x: f32, y: f32) -> (f32, f32) {
        ((x + 0.5) * self.map_x - 0.5, (y + 0.5) * self.map_y - 0.5)
    }
}

/// Horizontal resampling table of one level: source column and weight (of 128) per column.
#[derive(Debug, Clone, Default)]
struct ResizeTable {
    /// Largest entry of `x0`.
    max_x0: u32,
    /// `(128 − wx) | wx << 16` per column: the two weights as packed i16 for `madd`.
    wpair: Vec<u32>,
    x0: Vec<u32>,
    wx: Vec<u16>,
    y0: Vec<u32>,
    wy: Vec<u16>,
    /// Row-wise taps for [`hresample_shuffle_avx2`]: per block of 8 columns, the first source
    /// column of each half (4 columns) and the byte shuffle that picks both taps of every
    /// column from the 8 source values loaded there; only the leading blocks that fit.
    shuffle: ShuffleTaps,
}

/// Per 8-column block of a resampling table: the source column each 4-column half loads 8
/// values from, and the `pshufb` control that turns those 16 bytes into the `(x0, x0 + 1)` tap
/// pair of each of its columns (pairs of i16 for `madd`). Built for the leading blocks whose taps lie within their half's 8 values and whose
/// loads stay inside the source row; the remaining columns go through the scalar loop.
#[derive(Debug, Clone, Default)]
struct ShuffleTaps {
    bases: Vec<[u32; 2]>,
    controls: Vec<[u8; 32]>,
}

impl ShuffleTaps {
    /// The blocks of `x0` (taps into a source row of `src_len` values) that fit.
    fn new(x0: &[u32], src_len: usize) -> Self {
        let mut t = Self::default();
        for block in x0.chunks_exact(8) {
            let mut control = [0u8; 32];
            let mut bases = [0u32; 2];
            let mut fits = true;
            for (h, half) in block.chunks_exact(4).enumerate() {
                let base = half[0];
                bases[h] = base;
                fits &= base as usize + 8 <= src_len;
                for (j, &x) in half.iter().enumerate() {
                    let rel = x.saturating_sub(base) as usize;
                    fits &= 2 * rel + 3 < 16;
                    for b in 0..4 {
                        control[16 * h + 4 * j + b] = (2 * rel + b).min(15) as u8;
                    }
                }
            }
            if !fits {
                break;
            }
            t.bases.push(bases);
            t.controls.push(control);
        }
        t
    }
}

/// Pyramid buffers for one input size.
#[derive(Debug, Default)]
pub(crate) struct Pyramid {
    width: usize,
    height: usize,
    stride: usize,
    geoms: Vec<LevelGeom>,
    images: Vec<Vec<u8>>,
    tables: Vec<ResizeTable>,
    row_tmp: Vec<u16>,
}

/// Source coordinate and 7-bit weight of destination pixel `d` (OpenCV's pixel-centre map).
fn tap(d: usize, ratio: f64, src_len: usize) -> (u32, u16) {
    let s = ((d as f64 + 0.5) * ratio - 0.5).max(0.0);
    let i = (s.floor() as usize).min(src_len - 2);
    let w = ((s - i as f64) * 128.0).round().clamp(0.0, 128.0) as u16;
    (i as u32, w)
}

impl Pyramid {
    /// (Re)allocates every buffer for `width × height` input if the size changed.
    pub fn ensure(
        &mut self,
        width: usize,
        height: usize,
        n_levels: usize,
        scale: f32,
    ) -> Result<(), FeatureError> {
        if self.width == width && self.height == height && self.geoms.len() == n_levels {
            return Ok(());
        }
        let stride = width + 2 * BORDER;
        let mut geoms = Vec::with_capacity(n_levels);
        for l in 0..n_levels {
            let s = (scale as f64).powi(l as i32);
            let w = (width as f64 / s).round() as usize;
            let h = (height as f64 / s).round() as usize;
            if w < MIN_LEVEL_SIDE || h < MIN_LEVEL_SIDE {
                return Err(FeatureError::ImageTooSmall {
                    width,
                    height,
                    level: l,
                    level_width: w,
                    level_height: h,
                    min: MIN_LEVEL_SIDE,
                });
            }
            geoms.push(LevelGeom {
                width: w,
                height: h,
                origin: BORDER * stride + BORDER,
                map_x: (width as f64 / w as f64) as f32,
                map_y: (height as f64 / h as f64) as f32,
            });
        }
        self.tables = (0..n_levels)
            .map(|l| {
                if l == 0 {
                    return ResizeTable::default();
                }
                let (src, dst) = (geoms[l - 1], geoms[l]);
                let rx = src.width as f64 / dst.width as f64;
                let ry = src.height as f64 / dst.height as f64;
                let (x0, wx): (Vec<u32>, Vec<u16>) =
                    (0..dst.width).map(|d| tap(d, rx, src.width)).unzip();
                let (y0, wy) = (0..dst.height).map(|d| tap(d, ry, src.height)).unzip();
                let max_x0 = x0.iter().copied().max().unwrap_or(0);
                let shuffle = ShuffleTaps::new(&x0, src.width);
                let wpair = wx
                    .iter()
                    .map(|&w| (128 - w as u32) | (w as u32) << 16)
                    .collect();
                ResizeTable {
                    max_x0,
                    wpair,
                    x0,
                    wx,
                    y0,
                    wy,
                    shuffle,
                }
            })
            .collect();
        self.images = geoms
            .iter()
            .map(|g| vec![0u8; stride * (g.height + 2 * BORDER)])
            .collect();
        self.row_tmp = vec![0u16; width];
        self.width = width;
        self.height = height;
        self.stride = stride;
        self.geoms = geoms;
        Ok(())
    }

    /// Row stride shared by every level buffer.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Geometry of level `l`.
    pub fn geom(&self, l: usize) -> LevelGeom {
        self.geoms[l]
    }

    /// Level `l` buffer (bordered).
    pub fn image(&self, l: usize) -> &[u8] {
        &self.images[l]
    }

    /// Fills every level from `image` (which must have the size given to `ensure`).
    pub fn build(&mut self, image: &GrayImageView<'_>) {
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        #[cfg(not(target_arch = "x86_64"))]
        let avx2 = false;
        let (stride, g0) = (self.stride, self.geoms[0]);
        for y in 0..g0.height {
            let o = g0.origin + y * stride;
            self.images[0][o..o + g0.width].copy_from_slice(image.row(y));
        }
        reflect_border(&mut self.images[0], stride, g0.width, g0.height);
        for l in 1..self.geoms.len() {
            let (src_g, dst_g) = (self.geoms[l - 1], self.geoms[l]);
            let (before, after) = self.images.split_at_mut(l);
            let (src, dst) = (&before[l - 1], &mut after[0]);
            let t = &self.tables[l];
            let tmp = &mut self.row_tmp[..src_g.width];
            for (y, (&y0, &wy)) in t.y0.iter().zip(&t.wy).enumerate() {
                let r0 = src_g.origin + y0 as usize * stride;
                let (a, b) = (
                    &src[r0..r0 + src_g.width],
                    &src[r0 + stride..r0 + stride + src_g.width],
                );
                lerp_rows_best(a, b, wy, tmp, avx2);
                let o = dst_g.origin + y * stride;
                let out = &mut dst[o..o + dst_g.width];
                #[cfg(target_arch = "x86_64")]
                if avx2 && (t.max_x0 as usize) + 1 < tmp.len() {
                    // SAFETY: AVX2 was detected at run time, every `x0 + 1 < tmp.len()`, and
                    // `ShuffleTaps::new` checked each block's loads against this row length.
                    unsafe { hresample_shuffle_avx2(tmp, &t.x0, &t.wpair, &t.shuffle, out) };
                    continue;
                }
                hresample(tmp, &t.x0, &t.wx, t.max_x0, out);
            }
            reflect_border(dst, stride, dst_g.width, dst_g.height);
        }
    }
}

/// Smooths the bordered extent (minus the outer 3 px) of a level `g` held in `src` into `dst`,
/// using `tmp` for the row pass; all three have the level's buffer length (rows `stride`
/// apart). A free function so that levels can be smoothed on different threads.
pub(crate) fn blur_level(
    src: &[u8],
    tmp: &mut [u8],
    dst: &mut [u8],
    stride: usize,
    g: LevelGeom,
    k: &[u16; 7],
) {
    let (w, h) = (g.width + 2 * BORDER, g.height + 2 * BORDER);
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected at run time.
        unsafe { blur_avx2(src, tmp, dst, stride, w, h, k) };
        return;
    }
    blur_generic(src, tmp, dst, stride, w, h, k);
}

/// Both blur passes over a `w × h` bordered level (rows `stride` apart).
#[inline(always)]
fn blur_generic(
    src: &[u8],
    tmp: &mut [u8],
    dst: &mut [u8],
    stride: usize,
    w: usize,
    h: usize,
    k: &[u16; 7],
) {
    for y in 0..h {
        let r = y * stride;
        blur::row_pass(&src[r..r + w], &mut tmp[r..r + w], k);
    }
    for y in 3..h - 3 {
        let rows: [&[u8]; 7] = std::array::from_fn(|j| {
            let r = (y + j - 3) * stride;
            &tmp[r..r + w]
        });
        let r = y * stride;
        blur::column_pass(rows, &mut dst[r..r + w], k);
    }
}

/// [`blur_generic`] compiled for AVX2 (twice the u16 lanes).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn blur_avx2(
    src: &[u8],
    tmp: &mut [u8],
    dst: &mut [u8],
    stride: usize,
    w: usize,
    h: usize,
    k: &[u16; 7],
) {
    blur_generic(src, tmp, dst, stride, w, h, k)
}

/// Horizontal interpolation: `out[i] = round((tmp[x0[i]]·(128 − wx[i]) + tmp[x0[i] + 1]·wx[i]) / 2¹⁴)`.
#[inline]
fn hresample(tmp: &[u16], x0: &[u32], wx: &[u16], max_x0: u32, out: &mut [u8]) {
    let n = out.len().min(x0.len()).min(wx.len());
    let (x0, wx, out) = (&x0[..n], &wx[..n], &mut out[..n]);
    if (max_x0 as usize) + 1 < tmp.len() {
        for i in 0..n {
            let (a, w) = (x0[i] as usize, wx[i] as u32);
            // SAFETY: `a ≤ max_x0` and `max_x0 + 1 < tmp.len()` (checked above).
            let (p, q) = unsafe {
                (
                    *tmp.get_unchecked(a) as u32,
                    *tmp.get_unchecked(a + 1) as u32,
                )
            };
            out[i] = ((p * (128 - w) + q * w + 8192) >> 14) as u8;
        }
    } else {
        for i in 0..n {
            let (a, w) = (x0[i] as usize, wx[i] as u32);
            let (p, q) = (tmp[a] as u32, tmp[(a + 1).min(tmp.len() - 1)] as u32);
            out[i] = ((p * (128 - w) + q * w + 8192) >> 14) as u8;
        }
    }
}

/// [`hresample`] with AVX2, row-wise: per 8 columns two 16-byte loads at the halves' first
/// source columns and one `pshufb` pick both taps of each column (all values fit i16: taps ≤
/// 32640, weights ≤ 128), `madd` weighs them. Columns past the table's fitting blocks go
/// through the scalar loop. (It replaced a 32-bit gather per 8 columns, which took 8 % of
/// extraction's samples on 7-Scenes — the vertical pass over the same pixels 1 %.)
///
/// # Safety
/// The CPU must support AVX2, every `x0[i] + 1 < tmp.len()`, and `taps` must have been built
/// from `x0` for rows of `tmp.len()` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn hresample_shuffle_avx2(
    tmp: &[u16],
    x0: &[u32],
    wpair: &[u32],
    taps: &ShuffleTaps,
    out: &mut [u8],
) {
    use std::arch::x86_64::*;
    let n = out.len().min(x0.len()).min(wpair.len());
    let blocks = taps.bases.len().min(taps.controls.len()).min(n / 8);
    // SAFETY: block `b` reads 8 values at each of its bases, inside `tmp` by `ShuffleTaps::new`
    // (base + 8 ≤ row length); `wpair` loads and `out` stores stay below `8 · blocks ≤ n`.
    unsafe {
        let round = _mm256_set1_epi32(8192);
        for b in 0..blocks {
            let [a, c] = taps.bases[b];
            let lo = _mm_loadu_si128(tmp.as_ptr().add(a as usize) as *const __m128i);
            let hi = _mm_loadu_si128(tmp.as_ptr().add(c as usize) as *const __m128i);
            let v = _mm256_inserti128_si256::<1>(_mm256_castsi128_si256(lo), hi);
            let ctl = _mm256_loadu_si256(taps.controls[b].as_ptr() as *const __m256i);
            let pairs = _mm256_shuffle_epi8(v, ctl);
            let i = 8 * b;
            let w = _mm256_loadu_si256(wpair.as_ptr().add(i) as *const __m256i);
            let v = _mm256_srli_epi32::<14>(_mm256_add_epi32(_mm256_madd_epi16(pairs, w), round));
            let p16 = _mm256_packus_epi32(v, v);
            let p8 = _mm256_packus_epi16(p16, p16);
            let lo = _mm_cvtsi128_si32(_mm256_castsi256_si128(p8));
            let hi = _mm_cvtsi128_si32(_mm256_extracti128_si256::<1>(p8));
            let o = out.as_mut_ptr().add(i);
            (o as *mut i32).write_unaligned(lo);
            (o.add(4) as *mut i32).write_unaligned(hi);
        }
    }
    for j in 8 * blocks..n {
        let (a, w) = (x0[j] as usize, wpair[j]);
        let v = tmp[a] as u32 * (w & 0xffff) + tmp[a + 1] as u32 * (w >> 16);
        out[j] = ((v + 8192) >> 14) as u8;
    }
}

/// Vertical interpolation of two rows: `tmp[i] = a[i]·(128 − wy) + b[i]·wy`.
#[inline(always)]
fn lerp_rows(a: &[u8], b: &[u8], wy: u16, tmp: &mut [u16]) {
    let n = tmp.len().min(a.len()).min(b.len());
    let (a, b, tmp) = (&a[..n], &b[..n], &mut tmp[..n]);
    let w0 = 128 - wy;
    for i in 0..n {
        tmp[i] = a[i] as u16 * w0 + b[i] as u16 * wy;
    }
}

/// [`lerp_rows`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn lerp_rows_avx2(a: &[u8], b: &[u8], wy: u16, tmp: &mut [u16]) {
    lerp_rows(a, b, wy, tmp)
}

/// [`lerp_rows`] with the best instruction set available.
#[inline]
fn lerp_rows_best(a: &[u8], b: &[u8], wy: u16, tmp: &mut [u16], avx2: bool) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is only true when AVX2 was detected at run time.
        unsafe { lerp_rows_avx2(a, b, wy, tmp) };
        return;
    }
    let _ = avx2;
    lerp_rows(a, b, wy, tmp)
}

/// Fills the border of a level with a reflect-101 copy of its interior (`gfedcb|abcdefgh|gfedcba`).
fn reflect_border(buf: &mut [u8], stride: usize, w: usize, h: usize) {
    let b = BORDER;
    for y in b..b + h {
        let r = y * stride;
        for k in 1..=b {
            buf[r + b - k] = buf[r + b + k];
            buf[r + b + w - 1 + k] = buf[r + b + w - 1 - k];
        }
    }
    let row_len = w + 2 * b;
    for k in 1..=b {
        let (dst, src) = ((b - k) * stride, (b + k) * stride);
        buf.copy_within(src..src + row_len, dst);
        let (dst, src) = ((b + h - 1 + k) * stride, (b + h - 1 - k) * stride);
        buf.copy_within(src..src + row_len, dst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 and scalar horizontal resampling give identical bytes, at the pyramid's
    /// ratios (7-Scenes and KITTI widths, scale 1.2), at 2 and at a ratio where no block fits
    /// the shuffle (all columns scalar).
    #[test]
    fn resample_paths_agree() {
        for (src_w, dst_w) in [
            (640usize, 533usize),
            (533, 444),
            (1226, 1022),
            (91, 76),
            (100, 50),
            (100, 26),
        ] {
            let ratio = src_w as f64 / dst_w as f64;
            let (x0, wx): (Vec<u32>, Vec<u16>) = (0..dst_w).map(|d| tap(d, ratio, src_w)).unzip();
            let wpair: Vec<u32> = wx
                .iter()
                .map(|&w| (128 - w as u32) | (w as u32) << 16)
                .collect();
            let max_x0 = *x0.iter().max().unwrap();
            let mut s = 3u32;
            let tmp: Vec<u16> = (0..src_w)
                .map(|_| {
                    s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
                    ((s >> 16) % 32641) as u16
                })
                .collect();
            let mut a = vec![0u8; dst_w];
            hresample(&tmp, &x0, &wx, max_x0, &mut a);
            assert!(a.iter().any(|&v| v > 200) && a.iter().any(|&v| v < 50));
            let taps = ShuffleTaps::new(&x0, src_w);
            if ratio < 1.3 {
                assert!(
                    taps.bases.len() + 2 >= dst_w / 8,
                    "{} blocks",
                    taps.bases.len()
                );
            }
            if ratio > 3.0 {
                assert!(taps.bases.is_empty());
            }
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                let mut c = vec![0u8; dst_w];
                // SAFETY: AVX2 detected; `taps` built from `x0` for rows of `src_w` values.
                unsafe { hresample_shuffle_avx2(&tmp, &x0, &wpair, &taps, &mut c) };
                assert_eq!(a, c, "{src_w} -> {dst_w}");
            }
        }
    }
}
