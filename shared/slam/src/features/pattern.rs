//! The project's BRIEF sampling pattern and its pre-rotated offsets.
//!
//! # Generator (deterministic, documented)
//!
//! 256 point pairs `((x1, y1), (x2, y2))` with integer coordinates, drawn as in BRIEF's
//! "G II" strategy: every coordinate i.i.d. from an isotropic Gaussian with σ = 31 / 5
//! (patch size 31), rounded to the nearest integer, rejecting points outside the disc of radius
//! [`PATTERN_RADIUS`] (so any rotation stays inside it), pairs with two equal points and pairs
//! already drawn (in either order).
//!
//! Random numbers come from SplitMix64 seeded with `seed` (default [`DEFAULT_SEED`]); a
//! uniform `u ∈ [0, 1)` is `(next() >> 11) · 2⁻⁵³`, and a standard normal is approximated by
//! the Irwin–Hall sum of 12 uniforms minus 6. Only integer operations and IEEE additions and
//! multiplications are involved, so the pattern is the same bit for bit on every platform.
//! `pattern_is_pinned` in the tests pins a checksum of the default pattern.

use crate::rng::SplitMix64;

/// Number of point pairs (descriptor bits).
pub const N_PAIRS: usize = 256;
/// Radius (px) of the disc that holds every sampling point.
pub const PATTERN_RADIUS: i32 = 13;
/// Default seed of the generator (the ASCII bytes of "sol-ORB1").
pub const DEFAULT_SEED: u64 = sol_config::orb::DEFAULT_PATTERN_SEED;

/// Generates the 256 sampling pairs `[x1, y1, x2, y2]` for `seed` (see the module docs).
pub fn generate(seed: u64) -> Vec<[i8; 4]> {
    let sigma = 31.0 / 5.0;
    let r2 = PATTERN_RADIUS * PATTERN_RADIUS;
    let mut rng = SplitMix64(seed);
    let point = |rng: &mut SplitMix64| loop {
        let x = (rng.normal() * sigma).round() as i32;
        let y = (rng.normal() * sigma).round() as i32;
        if x * x + y * y <= r2 {
            return (x as i8, y as i8);
        }
    };
    let mut pairs: Vec<[i8; 4]> = Vec::with_capacity(N_PAIRS);
    while pairs.len() < N_PAIRS {
        let (x1, y1) = point(&mut rng);
        let (x2, y2) = point(&mut rng);
        let p = [x1, y1, x2, y2];
        let dup = pairs.iter().any(|q| *q == p || *q == [x2, y2, x1, y1]);
        if (x1, y1) != (x2, y2) && !dup {
            pairs.push(p);
        }
    }
    pairs
}

/// The pattern rotated into `bins` orientations, as pixel offsets for one row stride.
#[derive(Debug, Clone)]
pub struct SteeredPattern {
    bins: usize,
    stride: usize,
    /// `bins × 2·N_PAIRS` offsets (first point, second point, interleaved).
    offsets: Vec<i32>,
    /// Largest `|offset|`.
    reach: usize,
}

impl SteeredPattern {
    /// Rotates `pairs` by `b · 360° / bins` for every bin `b` (rounded to whole pixels) and
    /// turns them into offsets for rows `stride` bytes apart.
    pub fn new(pairs: &[[i8; 4]], bins: usize, stride: usize) -> Self {
        let mut offsets = Vec::with_capacity(bins * 2 * pairs.len());
        for b in 0..bins {
            let theta = (b as f64) * std::f64::consts::TAU / bins as f64;
            let (s, c) = theta.sin_cos();
            let rot = |x: i8, y: i8| {
                let (x, y) = (x as f64, y as f64);
                let rx = (x * c - y * s).round() as i32;
                let ry = (x * s + y * c).round() as i32;
                ry * stride as i32 + rx
            };
            for p in pairs {
                offsets.push(rot(p[0], p[1]));
                offsets.push(rot(p[2], p[3]));
            }
        }
        let reach = offsets
            .iter()
            .map(|o| o.unsigned_abs() as usize)
            .max()
            .unwrap_or(0);
        Self {
            bins,
            stride,
            offsets,
            reach,
        }
    }

    /// Row stride the offsets were built for.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Bin of an angle in degrees (nearest bin centre, wrapping).
    #[inline]
    pub fn bin(&self, angle_deg: f32) -> usize {
        let b = (angle_deg * self.bins as f32 / 360.0).round() as i64;
        b.rem_euclid(self.bins as i64) as usize
    }

    /// Offsets of bin `bin` (`2·N_PAIRS` values).
    #[inline]
    pub fn offsets(&self, bin: usize) -> &[i32] {
        let n = 2 * N_PAIRS;
        &self.offsets[bin * n..(bin + 1) * n]
    }

    /// Steered BRIEF of the smoothed image `img` around buffer index `idx` with the pattern of
    /// orientation bin `bin`: bit `i` is set when the first point of pair `i` is darker.
    #[inline]
    pub fn describe(&self, img: &[u8], idx: usize, bin: usize) -> super::Descriptor {
        let offs = self.offsets(bin % self.bins);
        let mut d = [0u64; 4];
        if idx >= self.reach && idx + self.reach < img.len() {
            for (w, word) in d.iter_mut().enumerate() {
                let pairs = &offs[w * 128..(w + 1) * 128];
                for (j, pair) in pairs.chunks_exact(2).enumerate() {
                    // SAFETY: every offset has `|o| ≤ reach` (computed in `new`), and
                    // `[idx − reach, idx + reach]` lies inside `img` (checked above).
                    let (a, b) = unsafe {
                        (
                            *img.get_unchecked(idx.wrapping_add_signed(pair[0] as isize)),
                            *img.get_unchecked(idx.wrapping_add_signed(pair[1] as isize)),
                        )
                    };
                    *word |= ((a < b) as u64) << j;
                }
            }
        } else {
            // Near the buffer edge (not reached by the extractor, whose border is wider than the
            // pattern): checked reads, pixels outside count as 0.
            let px = |o: i32| {
                idx.checked_add_signed(o as isize)
                    .and_then(|i| img.get(i))
                    .copied()
                    .unwrap_or(0)
            };
            for (i, pair) in offs.chunks_exact(2).enumerate() {
                d[i >> 6] |= ((px(pair[0]) < px(pair[1])) as u64) << (i & 63);
            }
        }
        super::Descriptor(d)
    }
}
