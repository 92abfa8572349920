//! The photometric error of [`super::fused::PhotoOp`] on f32 planes, forward and backward, with
//! the 3×3 window sums done separably (a row pass, then a column pass) instead of nine reads
//! per pixel and statistic, and the backward's scatter into the window written as the
//! transposed box filter of three per-pixel coefficient planes.
//!
//! The same formulas as the f64 path (`fused.rs`, which stays the reference and serves f64
//! tensors): `α·clamp((1 − SSIM)/2, 0, 1) + (1 − α)·min(|x − y|, 1)`, reflection padding,
//! gradient to `y` only. What differs is the arithmetic: f32 and another summation order, so
//! values agree with the f64 path to f32 rounding of the window statistics (the tests bound
//! the difference). Scratch planes are kept per thread and reused across calls and steps.

use std::cell::RefCell;

const C1: f32 = 0.01 * 0.01;
const C2: f32 = 0.03 * 0.03;
const NINTH: f32 = 1.0 / 9.0;
/// Offset taken off the values before their second moments (see [`means`]).
const SHIFT: f32 = 0.5;

thread_local! {
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` on a per-thread scratch buffer of at least `n` floats (contents unspecified).
fn with_scratch<R>(n: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    SCRATCH.with(|s| {
        let mut s = s.borrow_mut();
        if s.len() < n {
            s.resize(n, 0.0);
        }
        f(&mut s[..n])
    })
}

/// Row pass of the reflect-padded 3-tap sum: `d[c] = s[c−1] + s[c] + s[c+1]`, with
/// `s[−1] = s[1]` and `s[w] = s[w−2]` (w ≥ 2).
#[inline]
fn hsum(s: &[f32], d: &mut [f32]) {
    let w = s.len();
    d[0] = s[1] + s[0] + s[1];
    for c in 1..w - 1 {
        d[c] = s[c - 1] + s[c] + s[c + 1];
    }
    d[w - 1] = s[w - 2] + s[w - 1] + s[w - 2];
}

/// Adjoint of [`hsum`]: `r[j] = Σ_c c[c]·(times j is in c's reflected window)`.
#[inline]
fn hsum_t(c: &[f32], r: &mut [f32]) {
    let w = c.len();
    for j in 0..w {
        let l = if j > 0 { c[j - 1] } else { 0.0 };
        let rr = if j + 1 < w { c[j + 1] } else { 0.0 };
        r[j] = l + c[j] + rr;
    }
    r[1] += c[0];
    r[w - 2] += c[w - 1];
}

/// 3×3 reflect-padded box sum (not divided by 9) of an h×w plane; `tmp` holds h·w floats.
fn box3(src: &[f32], tmp: &mut [f32], dst: &mut [f32], (h, w): (usize, usize)) {
    for (s, t) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        hsum(s, t);
    }
    let row = |r: usize| &tmp[r * w..(r + 1) * w];
    for r in 0..h {
        let up = row(if r == 0 { 1 } else { r - 1 });
        let down = row(if r + 1 == h { h - 2 } else { r + 1 });
        let mid = row(r);
        let d = &mut dst[r * w..(r + 1) * w];
        for c in 0..w {
            d[c] = up[c] + mid[c] + down[c];
        }
    }
}

/// Adjoint of [`box3`]: the sum, over the windows a pixel belongs to, of their coefficients.
fn box3_t(src: &[f32], tmp: &mut [f32], dst: &mut [f32], (h, w): (usize, usize)) {
    for (s, t) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        hsum_t(s, t);
    }
    for r in 0..h {
        let d = &mut dst[r * w..(r + 1) * w];
        d.copy_from_slice(&tmp[r * w..(r + 1) * w]);
        let mut add = |k: usize| {
            for (dv, tv) in d.iter_mut().zip(&tmp[k * w..(k + 1) * w]) {
                *dv += tv;
            }
        };
        if r > 0 {
            add(r - 1);
        }
        if r + 1 < h {
            add(r + 1);
        }
        // Reflected rows: row 0's window reaches row 1 twice, row h−1's reaches row h−2 twice.
        if r == 1 {
            add(0);
        }
        if r + 2 == h {
            add(h - 1);
        }
    }
}

/// The five window means of one plane pair, each h·w: x, y, and (x − SHIFT)², (y − SHIFT)²,
/// (x − SHIFT)(y − SHIFT).
struct Means<'a> {
    mx: &'a [f32],
    my: &'a [f32],
    exx: &'a [f32],
    eyy: &'a [f32],
    exy: &'a [f32],
}

/// Fills the first 5·h·w floats of `buf` (≥ 7·h·w) with the window means of `x`, `y` and
/// returns them; `buf[5n..7n]` is its scratch, free for the caller afterwards.
fn means<'a>(x: &[f32], y: &[f32], buf: &'a mut [f32], (h, w): (usize, usize)) -> Means<'a> {
    let n = h * w;
    let (out, rest) = buf.split_at_mut(5 * n);
    let (prod, tmp) = rest.split_at_mut(n);
    let tmp = &mut tmp[..n];
    box3(x, tmp, &mut out[..n], (h, w));
    box3(y, tmp, &mut out[n..2 * n], (h, w));
    // The second moments of the values less SHIFT: the variances and covariance come out the
    // same in exact arithmetic and with less cancellation in f32 (images are in [0, 1]).
    for k in 0..3 {
        for ((p, &a), &b) in prod.iter_mut().zip(x).zip(y) {
            let (u, v) = (a - SHIFT, b - SHIFT);
            *p = match k {
                0 => u * u,
                1 => v * v,
                _ => u * v,
            };
        }
        box3(prod, tmp, &mut out[(k + 2) * n..(k + 3) * n], (h, w));
    }
    out.iter_mut().for_each(|v| *v *= NINTH);
    let (mx, r) = out.split_at(n);
    let (my, r) = r.split_at(n);
    let (exx, r) = r.split_at(n);
    let (eyy, exy) = r.split_at(n);
    Means {
        mx,
        my,
        exx,
        eyy,
        exy,
    }
}

/// SSIM pieces of one window from [`Means`]: numerator factors `a`, `b`, denominator factors
/// `cc`, `d` (the shifted moments give the variances and covariance).
#[inline(always)]
fn pieces(mx: f32, my: f32, exx: f32, eyy: f32, exy: f32) -> (f32, f32, f32, f32) {
    let (sx, sy) = (mx - SHIFT, my - SHIFT);
    (
        2.0 * mx * my + C1,
        2.0 * (exy - sx * sy) + C2,
        mx * mx + my * my + C1,
        (exx - sx * sx) + (eyy - sy * sy) + C2,
    )
}

/// Floats of scratch one plane pair needs.
pub(crate) fn scratch_len(h: usize, w: usize) -> usize {
    10 * h * w
}

/// Adds `scale · (α·dis + (1 − α)·l1)` of one h×w plane pair to `out`.
pub(crate) fn plane_fwd(
    x: &[f32],
    y: &[f32],
    (h, w): (usize, usize),
    alpha: f32,
    scale: f32,
    out: &mut [f32],
) {
    with_scratch(scratch_len(h, w), |buf| {
        let m = means(x, y, buf, (h, w));
        for i in 0..h * w {
            let (a, b, cc, d) = pieces(m.mx[i], m.my[i], m.exx[i], m.eyy[i], m.exy[i]);
            let dis = ((1.0 - a * b / (cc * d)) * 0.5).clamp(0.0, 1.0);
            let l1 = (x[i] - y[i]).abs().min(1.0);
            out[i] += scale * (alpha * dis + (1.0 - alpha) * l1);
        }
    })
}

/// Accumulates d(out)/dy of one plane pair into `gy` for the upstream gradient `g` (already
/// divided by the channel count).
pub(crate) fn plane_bwd(
    x: &[f32],
    y: &[f32],
    g: &[f32],
    (h, w): (usize, usize),
    alpha: f32,
    gy: &mut [f32],
) {
    let n = h * w;
    with_scratch(scratch_len(h, w), |buf| {
        let (stats, rest) = buf.split_at_mut(7 * n);
        let m = means(x, y, stats, (h, w));
        let coef = &mut rest[..3 * n];
        let (cm, r) = coef.split_at_mut(n);
        let (cyy, cxy) = r.split_at_mut(n);
        for i in 0..n {
            let gp = g[i];
            let d = x[i] - y[i];
            if gp != 0.0 && d != 0.0 && d.abs() < 1.0 {
                gy[i] -= (1.0 - alpha) * gp * d.signum();
            }
            let (mx, my) = (m.mx[i], m.my[i]);
            let (a, b, cc, dd) = pieces(mx, my, m.exx[i], m.eyy[i], m.exy[i]);
            let (num, q) = (a * b, cc * dd);
            let dis = (1.0 - num / q) * 0.5;
            if gp == 0.0 || dis <= 0.0 || dis >= 1.0 {
                (cm[i], cyy[i], cxy[i]) = (0.0, 0.0, 0.0);
                continue;
            }
            let k = -0.5 * alpha * gp / (q * q);
            // ∂a/∂μy = 2μx, ∂b/∂μy = −2(μx − SHIFT), ∂cc/∂μy = 2μy, ∂d/∂μy = −2(μy − SHIFT).
            let dn_dmy = 2.0 * mx * b - 2.0 * (mx - SHIFT) * a;
            let dq_dmy = 2.0 * my * dd - 2.0 * (my - SHIFT) * cc;
            cm[i] = k * (dn_dmy * q - num * dq_dmy) * NINTH;
            cyy[i] = k * (-num * cc) * NINTH;
            cxy[i] = k * (2.0 * a * q) * NINTH;
        }
        // `stats` is free now: its first planes take the transposed sums.
        let (tm, r) = stats.split_at_mut(n);
        let (tyy, r) = r.split_at_mut(n);
        let (txy, r) = r.split_at_mut(n);
        let tmp = &mut r[..n];
        box3_t(cm, tmp, tm, (h, w));
        box3_t(cyy, tmp, tyy, (h, w));
        box3_t(cxy, tmp, txy, (h, w));
        for i in 0..n {
            gy[i] += tm[i] + 2.0 * (y[i] - SHIFT) * tyy[i] + (x[i] - SHIFT) * txy[i];
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The separable box and its adjoint against the direct reflected 3×3 sum, and
    /// `⟨box(a), b⟩ = ⟨a, boxᵀ(b)⟩` on small and 2-wide planes.
    #[test]
    fn box_and_its_adjoint_match_the_direct_sums() {
        for (h, w) in [(2, 2), (2, 5), (3, 3), (5, 7), (9, 4)] {
            let n = h * w;
            let a: Vec<f32> = (0..n).map(|i| ((i * 37 % 11) as f32) * 0.1 - 0.3).collect();
            let b: Vec<f32> = (0..n).map(|i| ((i * 13 % 7) as f32) * 0.2 - 0.5).collect();
            let refl = |i: isize, n: usize| -> usize {
                if i < 0 {
                    (-i) as usize
                } else if i as usize >= n {
                    2 * n - 2 - i as usize
                } else {
                    i as usize
                }
            };
            let mut direct = vec![0f32; n];
            for py in 0..h {
                for px in 0..w {
                    for dy in -1..=1isize {
                        for dx in -1..=1isize {
                            let q = refl(py as isize + dy, h) * w + refl(px as isize + dx, w);
                            direct[py * w + px] += a[q];
                        }
                    }
                }
            }
            let (mut tmp, mut out, mut out_t) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
            box3(&a, &mut tmp, &mut out, (h, w));
            for (u, v) in out.iter().zip(&direct) {
                assert!((u - v).abs() < 1e-5, "{h}x{w}: {u} vs {v}");
            }
            box3_t(&b, &mut tmp, &mut out_t, (h, w));
            let lhs: f32 = out.iter().zip(&b).map(|(u, v)| u * v).sum();
            let rhs: f32 = a.iter().zip(&out_t).map(|(u, v)| u * v).sum();
            assert!((lhs - rhs).abs() < 1e-4, "{h}x{w}: {lhs} vs {rhs}");
        }
    }
}
