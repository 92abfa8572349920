//! Image undistortion and re-distortion by a precomputed remap table
//! (`cv::initUndistortRectifyMap` + `cv::remap`): the per-pixel lens math runs once, when the
//! table is built; each frame is then one bilinear (images) or nearest (depth) gather into a
//! caller-owned buffer.
//!
//! ```
//! use sol_geometry::{Distortion, PinholeCamera, RemapTable};
//! let cam = PinholeCamera::new(460.0, 460.0, 320.0, 240.0, 640, 480)
//!     .unwrap()
//!     .with_distortion(Distortion { k1: -0.28, k2: 0.07, ..Distortion::default() });
//! let undistort = RemapTable::undistort(&cam); // ideal image ← raw image
//! let raw = vec![128u8; 640 * 480];
//! let mut ideal = vec![0u8; 640 * 480];
//! undistort.remap_u8(&raw, 1, &mut ideal).unwrap();
//! assert_eq!(ideal[240 * 640 + 320], 128);
//! ```

use crate::camera::PinholeCamera;

/// Fixed-point bits of the bilinear weights.
const WEIGHT_BITS: u32 = 8;
const WEIGHT_ONE: u32 = 1 << WEIGHT_BITS;

/// A buffer handed to [`RemapTable`] has the wrong length.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("remap {what}: {len} values, expected {expected} ({width}×{height}×{channels})")]
pub struct RemapError {
    /// Which buffer (`source` or `destination`).
    pub what: &'static str,
    /// Its length.
    pub len: usize,
    /// The length the table needs.
    pub expected: usize,
    /// Image width of the table.
    pub width: u32,
    /// Image height of the table.
    pub height: u32,
    /// Channels per pixel.
    pub channels: usize,
}

/// For every destination pixel, where to read in the source image (same size): the top-left
/// neighbour's index and the bilinear weights, or nothing when it falls outside.
#[derive(Debug, Clone, PartialEq)]
pub struct RemapTable {
    width: u32,
    height: u32,
    /// Source pixel index of the top-left neighbour (`u32::MAX` = outside the source image).
    index: Vec<u32>,
    /// Fractional offsets (x, y) of the sample within its 2×2 neighbourhood, in 1/256.
    frac: Vec<(u8, u8)>,
}

impl RemapTable {
    /// The table that undistorts a raw image of `cam` into the ideal pinhole image with the same
    /// K and size ([`PinholeCamera::undistorted`]): destination pixel p reads the raw image at
    /// `cam.distort_pixel(p)`.
    pub fn undistort(cam: &PinholeCamera) -> Self {
        Self::build(cam.width, cam.height, |u, v| Some(cam.distort_pixel(u, v)))
    }

    /// The inverse table: maps an ideal image (e.g. a depth map predicted from an undistorted
    /// image) back onto the raw image grid; destination pixel p reads at
    /// `cam.undistort_pixel(p)`.
    pub fn distort(cam: &PinholeCamera) -> Self {
        Self::build(cam.width, cam.height, |u, v| cam.try_undistort_pixel(u, v))
    }

    fn build(width: u32, height: u32, source: impl Fn(f64, f64) -> Option<(f64, f64)>) -> Self {
        let n = width as usize * height as usize;
        let mut index = Vec::with_capacity(n);
        let mut frac = Vec::with_capacity(n);
        let (w, h) = (width as f64, height as f64);
        for v in 0..height {
            for u in 0..width {
                let s = source(u as f64, v as f64)
                    .filter(|&(x, y)| x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= h - 1.0);
                let Some((x, y)) = s else {
                    index.push(u32::MAX);
                    frac.push((0, 0));
                    continue;
                };
                // Clamp the neighbourhood inside the image; the weight then sits at the edge.
                let x0 = (x.floor() as u32).min(width.saturating_sub(2));
                let y0 = (y.floor() as u32).min(height.saturating_sub(2));
                let fx = ((x - x0 as f64) * WEIGHT_ONE as f64).round() as u32;
                let fy = ((y - y0 as f64) * WEIGHT_ONE as f64).round() as u32;
                index.push(y0 * width + x0);
                frac.push((fx.min(255) as u8, fy.min(255) as u8));
            }
        }
        Self {
            width,
            height,
            index,
            frac,
        }
    }

    /// Image width and height of the table.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Fraction of destination pixels that read inside the source image.
    pub fn coverage(&self) -> f64 {
        let inside = self.index.iter().filter(|&&i| i != u32::MAX).count();
        inside as f64 / self.index.len().max(1) as f64
    }

    fn check(&self, what: &'static str, len: usize, channels: usize) -> Result<(), RemapError> {
        let expected = self.index.len() * channels;
        if len == expected && self.width >= 2 && self.height >= 2 {
            return Ok(());
        }
        Err(RemapError {
            what,
            len,
            expected,
            width: self.width,
            height: self.height,
            channels,
        })
    }

    /// Bilinear remap of an interleaved 8-bit image with `channels` per pixel (tightly packed);
    /// pixels that read outside the source become 0.
    pub fn remap_u8(&self, src: &[u8], channels: usize, dst: &mut [u8]) -> Result<(), RemapError> {
        self.check("source", src.len(), channels)?;
        self.check("destination", dst.len(), channels)?;
        let row = self.width as usize * channels;
        for (i, (&idx, &(fx, fy))) in self.index.iter().zip(&self.frac).enumerate() {
            let out = &mut dst[i * channels..(i + 1) * channels];
            if idx == u32::MAX {
                out.fill(0);
                continue;
            }
            let (fx, fy) = (fx as u32, fy as u32);
            let w00 = (WEIGHT_ONE - fx) * (WEIGHT_ONE - fy);
            let w10 = fx * (WEIGHT_ONE - fy);
            let w01 = (WEIGHT_ONE - fx) * fy;
            let w11 = fx * fy;
            let a = idx as usize * channels;
            for (c, o) in out.iter_mut().enumerate() {
                let p = a + c;
                let s = w00 * src[p] as u32
                    + w10 * src[p + channels] as u32
                    + w01 * src[p + row] as u32
                    + w11 * src[p + row + channels] as u32;
                *o = ((s + (1 << (2 * WEIGHT_BITS - 1))) >> (2 * WEIGHT_BITS)) as u8;
            }
        }
        Ok(())
    }

    /// Nearest-neighbour remap of a one-channel float map (depth: no blending across depth
    /// edges or with invalid zeros); pixels that read outside the source become 0.
    pub fn remap_f32_nearest(&self, src: &[f32], dst: &mut [f32]) -> Result<(), RemapError> {
        self.check("source", src.len(), 1)?;
        self.check("destination", dst.len(), 1)?;
        let w = self.width as usize;
        for ((o, &idx), &(fx, fy)) in dst.iter_mut().zip(&self.index).zip(&self.frac) {
            if idx == u32::MAX {
                *o = 0.0;
                continue;
            }
            let mut p = idx as usize;
            if fx as u32 >= WEIGHT_ONE / 2 {
                p += 1;
            }
            if fy as u32 >= WEIGHT_ONE / 2 {
                p += w;
            }
            *o = src[p];
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Distortion;

    fn cam() -> PinholeCamera {
        PinholeCamera::new(460.0, 458.0, 321.0, 243.0, 640, 480)
            .unwrap()
            .with_distortion(Distortion {
                k1: -0.2834,
                k2: 0.0740,
                p1: 1.9e-4,
                p2: 1.8e-5,
                k3: 0.0,
            })
    }

    /// A smooth ideal image, distorted into the raw image by one table and undistorted back by
    /// the other, comes back (two bilinear resamplings: a few grey levels).
    #[test]
    fn distort_then_undistort_recovers_an_ideal_pattern() {
        let cam = cam();
        let ideal: Vec<u8> = (0..640 * 480)
            .map(|i| {
                let (x, y) = ((i % 640) as f64, (i / 640) as f64);
                (128.0 + 60.0 * (x / 23.0).sin() * (y / 17.0).cos()) as u8
            })
            .collect();
        let mut raw = vec![0u8; 640 * 480];
        RemapTable::distort(&cam)
            .remap_u8(&ideal, 1, &mut raw)
            .unwrap();
        let table = RemapTable::undistort(&cam);
        let mut back = vec![0u8; 640 * 480];
        table.remap_u8(&raw, 1, &mut back).unwrap();
        let worst = (40..440)
            .step_by(7)
            .flat_map(|v| (40..600).step_by(7).map(move |u| v * 640 + u))
            .map(|i| (back[i] as i32 - ideal[i] as i32).abs())
            .max()
            .unwrap();
        assert!(worst <= 4, "worst grey error {worst}");
        // Barrel lens: the raw image sees more than the ideal one, so every ideal pixel has a
        // source, while the raw corners lie outside the ideal image.
        assert_eq!(table.coverage(), 1.0);
        assert_eq!(raw[0], 0);
        let c = RemapTable::distort(&cam).coverage();
        assert!(c > 0.6 && c < 1.0, "{c}");
    }

    #[test]
    fn distort_then_undistort_round_trips_depth() {
        let cam = cam();
        let ideal: Vec<f32> = (0..640 * 480)
            .map(|i| 1.0 + (i % 640) as f32 * 0.01)
            .collect();
        let mut raw = vec![0f32; 640 * 480];
        RemapTable::distort(&cam)
            .remap_f32_nearest(&ideal, &mut raw)
            .unwrap();
        // Raw pixel (u, v) holds the ideal depth at undistort(u, v) (nearest column).
        for (u, v) in [(100usize, 100usize), (320, 240), (560, 400)] {
            let (x, _) = cam.undistort_pixel(u as f64, v as f64);
            let want = 1.0 + x.round() as f32 * 0.01;
            assert!((raw[v * 640 + u] - want).abs() < 0.011, "{u} {v}");
        }
    }

    #[test]
    fn wrong_buffer_sizes_are_errors() {
        let table = RemapTable::undistort(&cam());
        let mut dst = vec![0u8; 10];
        assert!(table.remap_u8(&[0u8; 640 * 480], 1, &mut dst).is_err());
        let mut dst = vec![0u8; 640 * 480 * 3];
        assert!(table.remap_u8(&[0u8; 640 * 480], 3, &mut dst).is_err());
    }
}
