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

/// Bilinearly upsamples `[C, h, w]` logits to the taps' resolution and writes, per output
/// pixel, the arg-max class and its softmax probability.
pub fn upsample_argmax(
    logits: &[f32],
    classes: usize,
    (h, w): (usize, usize),
    ys: &[Tap],
    xs: &[Tap],
    class_out: &mut [u8],
    conf_out: &mut [f32],
) {
    let wo = xs.len();
    let mut row0 = vec![0.0f32; classes * w];
    let mut vals = vec![0.0f32; classes];
    for (oy, ty) in ys.iter().enumerate() {
        // Interpolate the two source rows once per output row for every class.
        for c in 0..classes {
            let plane = &logits[c * h * w..(c + 1) * h * w];
            let r0 = &plane[ty.i0 * w..(ty.i0 + 1) * w];
            let r1 = &plane[ty.i1 * w..(ty.i1 + 1) * w];
            for x in 0..w {
                row0[c * w + x] = r0[x] + ty.f * (r1[x] - r0[x]);
            }
        }
        for (ox, tx) in xs.iter().enumerate() {
            let mut best = 0usize;
            let mut best_v = f32::NEG_INFINITY;
            for (c, v) in vals.iter_mut().enumerate() {
                let a = row0[c * w + tx.i0];
                let b = row0[c * w + tx.i1];
                *v = a + tx.f * (b - a);
                if *v > best_v {
                    best_v = *v;
                    best = c;
                }
            }
            let denom: f32 = vals.iter().map(|&v| (v - best_v).exp()).sum();
            class_out[oy * wo + ox] = best as u8;
            conf_out[oy * wo + ox] = 1.0 / denom;
        }
    }
}
