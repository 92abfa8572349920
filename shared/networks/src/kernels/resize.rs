//! Resizing kernels: TF nearest-neighbour (with backward), bilinear sampling tables, and the
//! fused bilinear-upsample + arg-max used by the segmenters.

/// TFLite `RESIZE_NEAREST_NEIGHBOR` source index (align_corners = false, half_pixel = false):
/// `src = min(floor(dst · in / out), in − 1)`.
#[inline]
fn nearest_src(dst: usize, in_len: usize, out_len: usize) -> usize {
    ((dst as f64 * in_len as f64 / out_len as f64).floor() as usize).min(in_len - 1)
}

/// Nearest-neighbour resize of `planes` planes `h×w → ho×wo`.
pub fn nearest_forward(
    planes: usize,
    (h, w): (usize, usize),
    (ho, wo): (usize, usize),
    input: &[f32],
    out: &mut [f32],
) {
    if ho == 2 * h && wo == 2 * w {
        // Exact ×2: duplicate each column, then each row.
        for p in 0..planes {
            let src = &input[p * h * w..(p + 1) * h * w];
            let dst = &mut out[p * ho * wo..(p + 1) * ho * wo];
            for y in 0..h {
                let (r0, r1) = dst[2 * y * wo..(2 * y + 2) * wo].split_at_mut(wo);
                for (pair, &v) in r0.chunks_exact_mut(2).zip(&src[y * w..(y + 1) * w]) {
                    pair[0] = v;
                    pair[1] = v;
                }
                r1.copy_from_slice(r0);
            }
        }
        return;
    }
    let xs: Vec<usize> = (0..wo).map(|x| nearest_src(x, w, wo)).collect();
    for p in 0..planes {
        let src = &input[p * h * w..(p + 1) * h * w];
        let dst = &mut out[p * ho * wo..(p + 1) * ho * wo];
        for oy in 0..ho {
            let iy = nearest_src(oy, h, ho);
            let srow = &src[iy * w..(iy + 1) * w];
            for (d, &ix) in dst[oy * wo..(oy + 1) * wo].iter_mut().zip(&xs) {
                *d = srow[ix];
            }
        }
    }
}

/// `out = nearest(x) + skip` (or just `nearest(x)` without a skip) in one pass and without
/// allocating: FastDepth's decoder resize followed by its additive skip.
pub fn nearest_add(
    planes: usize,
    (h, w): (usize, usize),
    (ho, wo): (usize, usize),
    input: &[f32],
    skip: Option<&[f32]>,
    out: &mut [f32],
) {
    for p in 0..planes {
        let src = &input[p * h * w..(p + 1) * h * w];
        let dst = &mut out[p * ho * wo..(p + 1) * ho * wo];
        let sk = skip.map(|s| &s[p * ho * wo..(p + 1) * ho * wo]);
        for oy in 0..ho {
            let iy = (oy * h / ho).min(h - 1);
            let srow = &src[iy * w..(iy + 1) * w];
            let drow = &mut dst[oy * wo..(oy + 1) * wo];
            if wo == 2 * w {
                match sk {
                    Some(sk) => {
                        let krow = &sk[oy * wo..(oy + 1) * wo];
                        for ((pair, kp), &v) in
                            drow.chunks_exact_mut(2).zip(krow.chunks_exact(2)).zip(srow)
                        {
                            pair[0] = v + kp[0];
                            pair[1] = v + kp[1];
                        }
                    }
                    None => {
                        for (pair, &v) in drow.chunks_exact_mut(2).zip(srow) {
                            pair[0] = v;
                            pair[1] = v;
                        }
                    }
                }
                continue;
            }
            for (ox, d) in drow.iter_mut().enumerate() {
                *d = srow[(ox * w / wo).min(w - 1)];
            }
            if let Some(sk) = sk {
                for (d, &k) in drow.iter_mut().zip(&sk[oy * wo..(oy + 1) * wo]) {
                    *d += k;
                }
            }
        }
    }
}

/// Backward of [`nearest_forward`]: each input pixel receives the sum of the gradients of
/// the output pixels that copied it (`grad_in` is overwritten).
pub fn nearest_backward(
    planes: usize,
    (h, w): (usize, usize),
    (ho, wo): (usize, usize),
    grad_out: &[f32],
    grad_in: &mut [f32],
) {
    grad_in.fill(0.0);
    if ho == 2 * h && wo == 2 * w {
        // Exact ×2: each input pixel collects its 2×2 block.
        for (gi, go) in grad_in
            .chunks_mut(h * w)
            .zip(grad_out.chunks(ho * wo))
            .take(planes)
        {
            for y in 0..h {
                let (r0, r1) = (
                    &go[2 * y * wo..(2 * y + 1) * wo],
                    &go[(2 * y + 1) * wo..(2 * y + 2) * wo],
                );
                for (x, d) in gi[y * w..(y + 1) * w].iter_mut().enumerate() {
                    *d = (r0[2 * x] + r0[2 * x + 1]) + (r1[2 * x] + r1[2 * x + 1]);
                }
            }
        }
        return;
    }
    let xs: Vec<usize> = (0..wo).map(|x| nearest_src(x, w, wo)).collect();
    for p in 0..planes {
        let go = &grad_out[p * ho * wo..(p + 1) * ho * wo];
        let gi = &mut grad_in[p * h * w..(p + 1) * h * w];
        for oy in 0..ho {
            let iy = nearest_src(oy, h, ho);
            let grow = &mut gi[iy * w..(iy + 1) * w];
            for (&g, &ix) in go[oy * wo..(oy + 1) * wo].iter().zip(&xs) {
                grow[ix] += g;
            }
        }
    }
}

/// One bilinear tap pair along an axis: `v = (1−f)·src[i0] + f·src[i1]`.
#[derive(Debug, Clone, Copy)]
pub struct Tap {
    /// Lower source index.
    pub i0: usize,
    /// Upper source index.
    pub i1: usize,
    /// Weight of `i1`.
    pub f: f32,
}

/// Bilinear sampling taps along one axis. `align_corners` maps the corner pixels onto each
/// other (TF `align_corners = true`); otherwise half-pixel centres are used (OpenCV/PIL style).
pub fn bilinear_taps(in_len: usize, out_len: usize, align_corners: bool) -> Vec<Tap> {
    (0..out_len)
        .map(|o| {
            let src = if align_corners {
                if out_len > 1 {
                    o as f64 * (in_len as f64 - 1.0) / (out_len as f64 - 1.0)
                } else {
                    0.0
                }
            } else {
                ((o as f64 + 0.5) * in_len as f64 / out_len as f64 - 0.5).max(0.0)
            };
            let i0 = (src.floor() as usize).min(in_len - 1);
            let i1 = (i0 + 1).min(in_len - 1);
            Tap {
                i0,
                i1,
                f: (src - i0 as f64) as f32,
            }
        })
        .collect()
}

/// Reusable buffers of [`upsample_argmax_with`].
#[derive(Debug, Default)]
pub struct ArgmaxScratch {
    prob: Vec<f32>,
    row: Vec<f32>,
    prow: Vec<f32>,
}

/// Bilinearly upsamples `[C, h, w]` logits to the taps' resolution and writes, per output
/// pixel, the arg-max class and its confidence: the softmax probability of that class,
/// computed at the logits' resolution and interpolated like the logits (one `exp` per
/// low-resolution value instead of C per output pixel).
pub fn upsample_argmax(
    logits: &[f32],
    classes: usize,
    hw: (usize, usize),
    ys: &[Tap],
    xs: &[Tap],
    class_out: &mut [u8],
    conf_out: &mut [f32],
) {
    let mut scratch = ArgmaxScratch::default();
    upsample_argmax_with(
        logits,
        classes,
        hw,
        ys,
        xs,
        class_out,
        conf_out,
        &mut scratch,
    );
}

/// [`upsample_argmax`] on caller-owned scratch (no allocation once warm).
#[allow(clippy::too_many_arguments)]
pub fn upsample_argmax_with(
    logits: &[f32],
    classes: usize,
    (h, w): (usize, usize),
    ys: &[Tap],
    xs: &[Tap],
    class_out: &mut [u8],
    conf_out: &mut [f32],
    scratch: &mut ArgmaxScratch,
) {
    let wo = xs.len();
    let plane = h * w;
    let prob = &mut scratch.prob;
    prob.clear();
    prob.resize(classes * plane, 0.0);
    for p in 0..plane {
        let m = (0..classes)
            .map(|c| logits[c * plane + p])
            .fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0.0;
        for c in 0..classes {
            let e = (logits[c * plane + p] - m).exp();
            prob[c * plane + p] = e;
            sum += e;
        }
        for c in 0..classes {
            prob[c * plane + p] /= sum;
        }
    }
    // Interpolated along y once per output row, pixel-major ([w][C]) so that the per-pixel
    // arg-max reads contiguous memory.
    let (row, prow) = (&mut scratch.row, &mut scratch.prow);
    row.clear();
    row.resize(w * classes, 0.0);
    prow.clear();
    prow.resize(w * classes, 0.0);
    for (oy, ty) in ys.iter().enumerate() {
        for c in 0..classes {
            let (l0, l1) = (
                &logits[c * plane + ty.i0 * w..],
                &logits[c * plane + ty.i1 * w..],
            );
            let (p0, p1) = (
                &prob[c * plane + ty.i0 * w..],
                &prob[c * plane + ty.i1 * w..],
            );
            for x in 0..w {
                row[x * classes + c] = l0[x] + ty.f * (l1[x] - l0[x]);
                prow[x * classes + c] = p0[x] + ty.f * (p1[x] - p0[x]);
            }
        }
        let cls = &mut class_out[oy * wo..(oy + 1) * wo];
        let conf = &mut conf_out[oy * wo..(oy + 1) * wo];
        argmax_row(row, prow, classes, xs, cls, conf);
    }
}

/// Per output pixel of one row: the arg-max class of the horizontally interpolated logits
/// (`row`, pixel-major `[w][C]`) and its interpolated probability (`prow`).
fn argmax_row(
    row: &[f32],
    prow: &[f32],
    classes: usize,
    xs: &[Tap],
    cls: &mut [u8],
    conf: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if (1..=32).contains(&classes) && std::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512F is available (checked just above) and 1 <= classes <= 32.
        unsafe { argmax_row_avx512(row, prow, classes, xs, cls, conf) };
        return;
    }
    argmax_row_scalar(row, prow, classes, xs, cls, conf);
}

/// Scalar [`argmax_row`]: the first class with the greatest value wins.
pub(crate) fn argmax_row_scalar(
    row: &[f32],
    prow: &[f32],
    classes: usize,
    xs: &[Tap],
    cls: &mut [u8],
    conf: &mut [f32],
) {
    for ((tx, c_out), p_out) in xs.iter().zip(cls.iter_mut()).zip(conf.iter_mut()) {
        let (a, b) = (
            &row[tx.i0 * classes..][..classes],
            &row[tx.i1 * classes..][..classes],
        );
        let mut best = 0usize;
        let mut best_v = f32::NEG_INFINITY;
        for c in 0..classes {
            let v = a[c] + tx.f * (b[c] - a[c]);
            if v > best_v {
                best_v = v;
                best = c;
            }
        }
        let (pa, pb) = (prow[tx.i0 * classes + best], prow[tx.i1 * classes + best]);
        *c_out = best as u8;
        *p_out = pa + tx.f * (pb - pa);
    }
}

/// AVX-512 [`argmax_row`] for up to 32 classes: the same interpolation arithmetic (no FMA), the
/// maximum by a vector reduction and the first class equal to it — the scalar result exactly.
///
/// # Safety
/// AVX-512F must be available and `1 <= classes <= 32`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn argmax_row_avx512(
    row: &[f32],
    prow: &[f32],
    classes: usize,
    xs: &[Tap],
    cls: &mut [u8],
    conf: &mut [f32],
) {
    use std::arch::x86_64::*;
    let m0: __mmask16 = ((1u32 << classes.min(16)) - 1) as __mmask16;
    let m1: __mmask16 = ((1u32 << classes.saturating_sub(16)) - 1) as __mmask16;
    let ninf = _mm512_set1_ps(f32::NEG_INFINITY);
    let lerp =
        |a: __m512, b: __m512, f: __m512| _mm512_add_ps(a, _mm512_mul_ps(f, _mm512_sub_ps(b, a)));
    for ((tx, c_out), p_out) in xs.iter().zip(cls.iter_mut()).zip(conf.iter_mut()) {
        let (pa, pb) = (
            &row[tx.i0 * classes..][..classes],
            &row[tx.i1 * classes..][..classes],
        );
        let f = _mm512_set1_ps(tx.f);
        let v0 = lerp(
            _mm512_maskz_loadu_ps(m0, pa.as_ptr()),
            _mm512_maskz_loadu_ps(m0, pb.as_ptr()),
            f,
        );
        let v0 = _mm512_mask_mov_ps(ninf, m0, v0);
        let v1 = if m1 != 0 {
            let v = lerp(
                _mm512_maskz_loadu_ps(m1, pa.as_ptr().add(16)),
                _mm512_maskz_loadu_ps(m1, pb.as_ptr().add(16)),
                f,
            );
            _mm512_mask_mov_ps(ninf, m1, v)
        } else {
            ninf
        };
        let mx = _mm512_set1_ps(_mm512_reduce_max_ps(_mm512_max_ps(v0, v1)));
        let e0 = _mm512_mask_cmp_ps_mask(m0, v0, mx, _CMP_EQ_OQ);
        let e1 = _mm512_mask_cmp_ps_mask(m1, v1, mx, _CMP_EQ_OQ);
        let best = if e0 != 0 {
            e0.trailing_zeros() as usize
        } else if e1 != 0 {
            16 + e1.trailing_zeros() as usize
        } else {
            0
        };
        let (qa, qb) = (prow[tx.i0 * classes + best], prow[tx.i1 * classes + best]);
        *c_out = best as u8;
        *p_out = qa + tx.f * (qb - qa);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simd_argmax_equals_scalar_including_ties() {
        let w = 9;
        for classes in [1, 5, 16, 19, 21, 32] {
            let mut row: Vec<f32> = (0..w * classes)
                .map(|i| ((i * 7919) % 101) as f32 * 0.37 - 17.0)
                .collect();
            // Ties: a repeated maximum in a few pixels.
            for x in (0..w).step_by(3) {
                let c = classes / 2;
                row[x * classes + c] = 100.0;
                row[x * classes + classes - 1] = 100.0;
            }
            let prow: Vec<f32> = (0..w * classes).map(|i| (i % 13) as f32 / 13.0).collect();
            let xs = bilinear_taps(w, 23, true);
            let (mut c1, mut p1) = (vec![0u8; 23], vec![0.0f32; 23]);
            let (mut c2, mut p2) = (vec![0u8; 23], vec![0.0f32; 23]);
            argmax_row(&row, &prow, classes, &xs, &mut c1, &mut p1);
            argmax_row_scalar(&row, &prow, classes, &xs, &mut c2, &mut p2);
            assert_eq!(c1, c2, "{classes} classes");
            assert!(p1.iter().zip(&p2).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }
}
