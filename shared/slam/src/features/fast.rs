//! FAST-9 corner detection (16-pixel Bresenham circle of radius 3, 9 contiguous pixels all
//! brighter than `centre + t` or all darker than `centre − t`).
//!
//! Scores are the largest threshold at which the pixel is still a corner, so a pixel is a
//! corner for threshold `t` exactly when its score is at least `t`.
//!
//! On x86-64 sixteen pixels are processed at once with SSE2 (always available there): first the
//! rejection test on circle pixels 1, 5, 9, 13 (an arc of 9 covers two neighbouring ones of
//! them), the same test on the other three residue classes mod 4 of the circle, then the scores of all 16 lanes together (saturating differences, sliding minima over
//! arcs of 9, maximum over arcs). Elsewhere a scalar path computes the same values. (A 32-lane
//! AVX2 variant of the earlier run-length test measured slower here — about 15 vs 9 ms per
//! frame under the same load — so only the SSE2 path exists.)

/// Minimum distance (px) of a detected corner to the level edge.
pub(crate) const FAST_EDGE: usize = 3;

/// A corner candidate in level pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Corner {
    /// Column.
    pub x: u16,
    /// Row.
    pub y: u16,
    /// FAST score.
    pub score: u8,
}

const CIRCLE: [(isize, isize); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// Buffer offsets of the 16 circle pixels for rows `stride` bytes apart.
pub(crate) fn circle_offsets(stride: usize) -> [isize; 16] {
    CIRCLE.map(|(dx, dy)| dy * stride as isize + dx)
}

/// Largest `t` for which the pixel at `idx` is a FAST-9 corner with threshold `t` (0 if none).
#[inline(always)]
pub(crate) fn corner_score(img: &[u8], idx: usize, offs: &[isize; 16]) -> u8 {
    let c = img[idx] as i16;
    let mut e = [0i16; 32];
    for k in 0..16 {
        let v = c - img[idx.wrapping_add_signed(offs[k])] as i16;
        e[k] = v;
        e[k + 16] = v;
    }
    // Sliding minima/maxima over arcs of 2, 4, 8 and then 9 pixels.
    let (mut n2, mut x2) = ([0i16; 30], [0i16; 30]);
    for k in 0..30 {
        n2[k] = e[k].min(e[k + 1]);
        x2[k] = e[k].max(e[k + 1]);
    }
    let (mut n4, mut x4) = ([0i16; 26], [0i16; 26]);
    for k in 0..26 {
        n4[k] = n2[k].min(n2[k + 2]);
        x4[k] = x2[k].max(x2[k + 2]);
    }
    let (mut dark, mut bright) = (i16::MIN, i16::MIN);
    for s in 0..16 {
        let n9 = n4[s].min(n4[s + 4]).min(e[s + 8]);
        let x9 = x4[s].max(x4[s + 4]).max(e[s + 8]);
        dark = dark.max(n9);
        bright = bright.max(-x9);
    }
    (dark.max(bright) - 1).clamp(0, 255) as u8
}

/// Scalar version of the rejection test (some neighbouring pair of pixels 1/5/9/13 both
/// brighter or both darker than the threshold band).
#[inline]
fn quick_reject(img: &[u8], idx: usize, offs: &[isize; 16], t: u8) -> bool {
    let c = img[idx];
    let hi = c.saturating_add(t);
    let lo = c.saturating_sub(t);
    let p = |k: usize| img[idx.wrapping_add_signed(offs[k])];
    let (p0, p1, p2, p3) = (p(0), p(4), p(8), p(12));
    let b = [p0 > hi, p1 > hi, p2 > hi, p3 > hi];
    let d = [p0 < lo, p1 < lo, p2 < lo, p3 < lo];
    let pair = |m: [bool; 4]| (m[0] || m[2]) && (m[1] || m[3]);
    !(pair(b) || pair(d))
}

/// Detects corners with threshold `t` in rows `ys` and columns `xs` of the level whose pixel
/// (0, 0) is at `origin`. Pixels whose `scores` entry is already non-zero are skipped; every
/// new corner gets its score written there and is appended to `out`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn detect(
    img: &[u8],
    stride: usize,
    origin: usize,
    xs: (usize, usize),
    ys: (usize, usize),
    t: u8,
    scores: &mut [u8],
    out: &mut Vec<Corner>,
) {
    detect_impl::<true>(img, stride, origin, xs, ys, t, scores, out, wide_simd());
}

/// [`detect`] with the SIMD width chosen by the caller (`wide` is ignored without AVX2), and
/// the plain per-pixel reference, for tests comparing the paths.
#[cfg(test)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn detect_with_width(
    img: &[u8],
    stride: usize,
    origin: usize,
    xs: (usize, usize),
    ys: (usize, usize),
    t: u8,
    scores: &mut [u8],
    out: &mut Vec<Corner>,
    wide: bool,
) {
    detect_impl::<true>(
        img,
        stride,
        origin,
        xs,
        ys,
        t,
        scores,
        out,
        wide && wide_simd(),
    );
}

/// True when the 32-lane AVX2 path can run (detected at run time; the result is cached by
/// `std`). The 16-lane SSE2 path and the scalar path give the same corners.
#[inline]
fn wide_simd() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// [`detect`] for a range whose `scores` entries are all zero (the first pass over a level:
/// the suppression clears every entry it set): the score map is only written, never read, so
/// a corner costs a store instead of a load that misses the cache (20 % of `detect`'s samples
/// on 7-Scenes were that load).
#[allow(clippy::too_many_arguments)]
pub(crate) fn detect_unscored(
    img: &[u8],
    stride: usize,
    origin: usize,
    xs: (usize, usize),
    ys: (usize, usize),
    t: u8,
    scores: &mut [u8],
    out: &mut Vec<Corner>,
) {
    debug_assert!((ys.0..ys.1).all(|y| scores
        [origin + y * stride + xs.0..origin + y * stride + xs.1]
        .iter()
        .all(|&s| s == 0)));
    detect_impl::<false>(img, stride, origin, xs, ys, t, scores, out, wide_simd());
}

/// Row loop of [`detect`] (`SKIP_SCORED`: skip pixels whose score entry is non-zero) and of
/// [`detect_unscored`]; `wide`: use the 32-lane AVX2 kernel (the caller checked the CPU has
/// AVX2), else the 16-lane SSE2 one.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn detect_impl<const SKIP_SCORED: bool>(
    img: &[u8],
    stride: usize,
    origin: usize,
    xs: (usize, usize),
    ys: (usize, usize),
    t: u8,
    scores: &mut [u8],
    out: &mut Vec<Corner>,
    wide: bool,
) {
    #[cfg(not(target_arch = "x86_64"))]
    let _ = wide;
    let offs = circle_offsets(stride);
    let reach = 3 * stride + 3;
    for y in ys.0..ys.1 {
        let row = origin + y * stride;
        let push = |x: usize, scores: &mut [u8], out: &mut Vec<Corner>| {
            let idx = row + x;
            if SKIP_SCORED && scores[idx] != 0 {
                return;
            }
            let s = corner_score(img, idx, &offs);
            if s >= t {
                scores[idx] = s;
                out.push(Corner {
                    x: x as u16,
                    y: y as u16,
                    score: s,
                });
            }
        };
        let mut x = xs.0;
        #[cfg(target_arch = "x86_64")]
        // A range narrower than 32 px (a fallback cell: 30 px by default) in one 32-lane call
        // over the columns from its start when the buffer holds them, the lanes past its end
        // dropped: half the kernel calls of two overlapping 16-lane ones, for the same corners.
        if wide
            && xs.1 > xs.0
            && xs.1 - xs.0 < 32
            && row + xs.0 >= reach
            && row + xs.0 + 32 + reach <= img.len()
        {
            let start = xs.0;
            let p = img.as_ptr().wrapping_add(row + start);
            let mut lane_scores = [0u8; 32];
            // SAFETY: every load of the kernel is within `reach` of the columns
            // `[start, start + 32)` of this row, inside `img` by the check above; `wide` only
            // when the caller detected AVX2.
            let m = unsafe { simd::corner_scores32(p, &offs, t, &mut lane_scores) };
            let m = m & ((1u32 << (xs.1 - start)) - 1);
            take_lanes::<SKIP_SCORED>(m, (row, start, y), &lane_scores, scores, out);
            x = xs.1;
        }
        #[cfg(target_arch = "x86_64")]
        if x < xs.1 {
            let fits = row + xs.0 >= reach && row + xs.1 + reach <= img.len();
            let wide = wide && xs.1 >= xs.0 + 32;
            let lanes = if wide { 32 } else { 16 };
            if xs.1 >= xs.0 + lanes && fits {
                while x < xs.1 {
                    let start = x.min(xs.1 - lanes);
                    let p = img.as_ptr().wrapping_add(row + start);
                    let mut lane_scores = [0u8; 32];
                    // SAFETY: `start ≥ xs.0` and `start + lanes ≤ xs.1`, and `fits` checked that
                    // every byte within `reach` of the columns `[xs.0, xs.1)` of this row is
                    // inside `img`, which covers all loads of the kernels; `wide` only when
                    // the caller detected AVX2.
                    let m = unsafe {
                        if wide {
                            simd::corner_scores32(p, &offs, t, &mut lane_scores)
                        } else {
                            simd::corner_scores16(p, &offs, t, &mut lane_scores)
                        }
                    };
                    let m = m & !((1u32 << (x - start)) - 1);
                    take_lanes::<SKIP_SCORED>(m, (row, start, y), &lane_scores, scores, out);
                    x = start + lanes;
                }
            }
        }
        while x < xs.1 {
            if !quick_reject(img, row + x, &offs, t) {
                push(x, scores, out);
            }
            x += 1;
        }
    }
}

/// The corners of one kernel call: lane `i` of `m` set is pixel `start + i` of the row at
/// buffer index `row` (level row `y`), score `lane_scores[i]`; with `SKIP_SCORED` a pixel whose
/// score entry is non-zero is skipped. Writes the score entries and appends the corners.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn take_lanes<const SKIP_SCORED: bool>(
    mut m: u32,
    (row, start, y): (usize, usize, usize),
    lane_scores: &[u8; 32],
    scores: &mut [u8],
    out: &mut Vec<Corner>,
) {
    while m != 0 {
        let lane = m.trailing_zeros() as usize;
        m &= m - 1;
        let idx = row + start + lane;
        if !SKIP_SCORED || scores[idx] == 0 {
            let s = lane_scores[lane];
            scores[idx] = s;
            out.push(Corner {
                x: (start + lane) as u16,
                y: y as u16,
                score: s,
            });
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    /// The body of [`corner_scores16`] and [`corner_scores32`], one definition for both lane
    /// widths: `$v` is the vector type and the other arguments its intrinsics; evaluates to the
    /// corner mask (`$lanes`: the mask of the lanes that exist). Expands inside an `unsafe` block
    /// of a function whose safety contract covers the loads and the instruction set.
    macro_rules! corner_scores_body {
        ($p:ident, $offs:ident, $t:ident, $out:ident, $lanes:expr, $v:ty, $set1:ident, $load:ident,
         $store:ident, $xor:ident, $and:ident, $or:ident, $adds:ident, $subs:ident,
         $cmpgt:ident, $cmpeq:ident, $min:ident, $max:ident, $zero:ident, $movemask:ident) => {{
            let (p, offs, t, out) = ($p, $offs, $t, $out);
            let delta = $set1(i8::MIN);
            let tv = $set1(t as i8);
            let c = $load(p as *const $v);
            let hi = $xor($adds(c, tv), delta);
            let lo = $xor($subs(c, tv), delta);
            let ld = |k: usize| $load(p.offset(offs[k]) as *const $v);
            let b = |x| $cmpgt($xor(x, delta), hi);
            let d = |x| $cmpgt(lo, $xor(x, delta));
            // An arc of 9 holds two neighbouring pixels of every residue class mod 4 of the
            // circle; test classes 0 (pixels 1, 5, 9, 13) and 2 first, then 1 and 3.
            let class = |r: usize| {
                let (x0, x1, x2, x3) = (ld(r), ld(r + 4), ld(r + 8), ld(r + 12));
                let qb = $and($or(b(x0), b(x2)), $or(b(x1), b(x3)));
                let qd = $and($or(d(x0), d(x2)), $or(d(x1), d(x3)));
                (qb, qd)
            };
            let (b0, d0) = class(0);
            if $movemask($or(b0, d0)) == 0 {
                return 0;
            }
            let (b2, d2) = class(2);
            let (qb, qd) = ($and(b0, b2), $and(d0, d2));
            if $movemask($or(qb, qd)) == 0 {
                return 0;
            }
            let (b1, d1) = class(1);
            let (b3, d3) = class(3);
            let qb = $and(qb, $and(b1, b3));
            let qd = $and(qd, $and(d1, d3));
            if $movemask($or(qb, qd)) == 0 {
                return 0;
            }
            let best = |up: bool| {
                let mut e = [$zero(); 24];
                for k in 0..16 {
                    let x = ld(k);
                    let v = if up { $subs(x, c) } else { $subs(c, x) };
                    e[k] = v;
                    if k < 8 {
                        e[k + 16] = v;
                    }
                }
                let mut n2 = [$zero(); 23];
                for k in 0..23 {
                    n2[k] = $min(e[k], e[k + 1]);
                }
                let mut n4 = [$zero(); 21];
                for k in 0..21 {
                    n4[k] = $min(n2[k], n2[k + 2]);
                }
                let mut m = $zero();
                for s in 0..16 {
                    let n9 = $min($min(n4[s], n4[s + 4]), e[s + 8]);
                    m = $max(m, n9);
                }
                m
            };
            // score + 1 = largest arc minimum; corner ⇔ score + 1 > t.
            let s1 = $max(best(true), best(false));
            let score = $subs(s1, $set1(1));
            $store(out.as_mut_ptr() as *mut $v, score);
            let not_corner = $cmpeq($subs(s1, tv), $zero());
            (!($movemask(not_corner) as u32)) & $lanes
        }};
    }

    /// FAST scores of the 16 pixels at `p` (written to `out[..16]`, valid where the returned
    /// bit is set) and the mask of those that are corners with threshold `t`. Uses saturating
    /// differences `max(p_k − c, 0)` and `max(c − p_k, 0)`, sliding minima over arcs of 9 and
    /// the maximum over arcs — the same value as [`super::corner_score`], for 16 lanes at once.
    ///
    /// # Safety
    /// Every byte `p + i + o` for `i ∈ [0, 16)` and `o ∈ offs` must be readable.
    #[inline]
    pub(super) unsafe fn corner_scores16(
        p: *const u8,
        offs: &[isize; 16],
        t: u8,
        out: &mut [u8; 32],
    ) -> u32 {
        // SAFETY: SSE2 is part of the x86-64 baseline; the loads are covered by the caller's
        // contract.
        unsafe {
            corner_scores_body!(
                p,
                offs,
                t,
                out,
                0xffff,
                __m128i,
                _mm_set1_epi8,
                _mm_loadu_si128,
                _mm_storeu_si128,
                _mm_xor_si128,
                _mm_and_si128,
                _mm_or_si128,
                _mm_adds_epu8,
                _mm_subs_epu8,
                _mm_cmpgt_epi8,
                _mm_cmpeq_epi8,
                _mm_min_epu8,
                _mm_max_epu8,
                _mm_setzero_si128,
                _mm_movemask_epi8
            )
        }
    }

    /// [`corner_scores16`] for the 32 pixels at `p` with AVX2: FAST scores (written to `out`,
    /// valid where the returned bit is set) and the mask of those that are corners with threshold `t`. Uses saturating
    /// differences `max(p_k − c, 0)` and `max(c − p_k, 0)`, sliding minima over arcs of 9 and
    /// the maximum over arcs — the same value as [`super::corner_score`], for 32 lanes at once.
    ///
    /// # Safety
    /// Every byte `p + i + o` for `i ∈ [0, 32)` and `o ∈ offs` must be readable, and the CPU
    /// must support AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn corner_scores32(
        p: *const u8,
        offs: &[isize; 16],
        t: u8,
        out: &mut [u8; 32],
    ) -> u32 {
        // SAFETY: AVX2 and the loads are covered by the caller's contract.
        unsafe {
            corner_scores_body!(
                p,
                offs,
                t,
                out,
                u32::MAX,
                __m256i,
                _mm256_set1_epi8,
                _mm256_loadu_si256,
                _mm256_storeu_si256,
                _mm256_xor_si256,
                _mm256_and_si256,
                _mm256_or_si256,
                _mm256_adds_epu8,
                _mm256_subs_epu8,
                _mm256_cmpgt_epi8,
                _mm256_cmpeq_epi8,
                _mm256_min_epu8,
                _mm256_max_epu8,
                _mm256_setzero_si256,
                _mm256_movemask_epi8
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The SIMD and scalar paths find exactly the same corners.
    #[test]
    fn simd_equals_scalar() {
        let (w, h) = (97usize, 41usize);
        let mut img = vec![0u8; w * h];
        let mut s = 12345u32;
        for p in img.iter_mut() {
            s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
            *p = (s >> 24) as u8;
        }
        for t in [7u8, 20, 40] {
            let mut scores = vec![0u8; w * h];
            let mut fast = Vec::new();
            detect(
                &img,
                w,
                0,
                (3, w - 3),
                (3, h - 3),
                t,
                &mut scores,
                &mut fast,
            );
            let offs = circle_offsets(w);
            let mut slow = Vec::new();
            for y in 3..h - 3 {
                for x in 3..w - 3 {
                    let sc = corner_score(&img, y * w + x, &offs);
                    if sc >= t {
                        slow.push(Corner {
                            x: x as u16,
                            y: y as u16,
                            score: sc,
                        });
                    }
                }
            }
            assert!(!slow.is_empty());
            assert_eq!(fast, slow, "threshold {t}");
        }
    }

    /// The SIMD masks flag exactly the corners (no false positives left to the score check).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn simd_masks_are_exact() {
        let (w, h) = (128usize, 16usize);
        let mut img = vec![0u8; w * h];
        let mut s = 777u32;
        for p in img.iter_mut() {
            s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
            *p = (s >> 24) as u8 / 4 + 100;
        }
        let offs = circle_offsets(w);
        for t in [7u8, 20] {
            for y in 3..h - 3 {
                for x0 in [3usize, 40, 60, 90] {
                    let idx = y * w + x0;
                    let exact: u32 = (0..16)
                        .filter(|&i| corner_score(&img, idx + i, &offs) >= t)
                        .map(|i| 1u32 << i)
                        .sum();
                    let mut sc = [0u8; 32];
                    // SAFETY: rows 3..h-3 and columns x0-3..x0+19 keep every load inside `img`.
                    let m =
                        unsafe { simd::corner_scores16(img.as_ptr().add(idx), &offs, t, &mut sc) };
                    assert_eq!(m, exact);
                    for (i, &v) in sc.iter().enumerate().take(16) {
                        if m >> i & 1 == 1 {
                            assert_eq!(v, corner_score(&img, idx + i, &offs));
                        }
                    }
                    if !std::arch::is_x86_feature_detected!("avx2") {
                        continue;
                    }
                    let exact: u32 = (0..32)
                        .filter(|&i| corner_score(&img, idx + i, &offs) >= t)
                        .map(|i| 1u32 << i)
                        .sum();
                    // SAFETY: columns x0-3..x0+35 are inside the 128-pixel rows; AVX2 detected.
                    let m =
                        unsafe { simd::corner_scores32(img.as_ptr().add(idx), &offs, t, &mut sc) };
                    assert_eq!(m, exact);
                    for (i, &v) in sc.iter().enumerate() {
                        if m >> i & 1 == 1 {
                            assert_eq!(v, corner_score(&img, idx + i, &offs));
                        }
                    }
                }
            }
        }
    }

    /// A bright square's corner is a FAST corner, a flat region is not, and the score is the
    /// largest passing threshold.
    #[test]
    fn score_is_largest_threshold() {
        let w = 20;
        let mut img = vec![50u8; w * w];
        for y in 10..20 {
            for x in 10..20 {
                img[y * w + x] = 150;
            }
        }
        let offs = circle_offsets(w);
        // Pixel (10,10) is the square's corner: 11 of 16 circle pixels are dark (50 < 150 - t).
        assert_eq!(corner_score(&img, 10 * w + 10, &offs), 99);
        assert_eq!(corner_score(&img, 4 * w + 4, &offs), 0);
    }
}
