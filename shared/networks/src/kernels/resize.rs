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
    let xs: Vec<usize> = (0..wo).map(|x| nearest_src(x, w, wo)).collect();
    grad_in.fill(0.0);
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
        for (ox, tx) in xs.iter().enumerate() {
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
            class_out[oy * wo + ox] = best as u8;
            conf_out[oy * wo + ox] = pa + tx.f * (pb - pa);
        }
    }
}
