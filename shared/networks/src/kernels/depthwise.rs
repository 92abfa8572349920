//! Depthwise (groups = channels) convolution, forward and input-gradient, NCHW.
//!
//! Each (image, channel) plane is independent, so planes are processed in parallel; inside a
//! plane the loops run over output rows, kernel taps and a contiguous range of output columns
//! (clipped to the valid input range, so no per-pixel bounds checks).

use super::{activation::Activation, Window};
use rayon::prelude::*;

/// Shape of one depthwise problem.
#[derive(Debug, Clone, Copy)]
pub struct DwShape {
    /// Number of planes (batch × channels).
    pub planes: usize,
    /// Channels (weights are per channel).
    pub channels: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Window geometry.
    pub win: Window,
}

/// `d += w · s` elementwise; `FMA` selects fused multiply-add (only when the CPU has it).
#[inline(always)]
fn axpy<const FMA: bool>(d: &mut [f32], s: &[f32], w: f32) {
    for (d, &s) in d.iter_mut().zip(s) {
        *d = if FMA { s.mul_add(w, *d) } else { *d + w * s };
    }
}

/// Lanes of the register-blocked forward kernel.
const LANES: usize = 8;

/// Scratch of one forward plane: the zero-padded input (split into column phases for
/// strides > 1) so that the inner loop has no bounds logic.
#[derive(Default)]
struct PadScratch {
    buf: Vec<f32>,
}

/// Forward pass over one plane: pads the plane once, then for each block of `LANES` output
/// columns accumulates all taps in registers and stores once.
#[inline(always)]
fn plane_forward<const FMA: bool>(
    s: &DwShape,
    x: &[f32],
    wt: &[f32],
    bias: f32,
    act: Activation,
    o: &mut [f32],
    scratch: &mut PadScratch,
) {
    let (ho, wo) = s.win.output_size(s.h, s.w);
    let (h, w, win) = (s.h, s.w, s.win);
    let st = win.stride;
    let ph = h + win.pad.top + win.pad.bottom;
    let pw = w + win.pad.left + win.pad.right;
    // Column phase q holds padded columns q, q+st, q+2st, ...; each phase row is `cols` long
    // (plus LANES of slack so a full lane block never reads past the end).
    let cols = pw.div_ceil(st) + LANES;
    let plane_len = st * ph * cols;
    // Every plane of a layer writes the same interior positions, so the zero borders survive
    // from one plane to the next: zero only when the geometry changes.
    if scratch.buf.len() != plane_len {
        scratch.buf.clear();
        scratch.buf.resize(plane_len, 0.0);
    }
    let buf = &mut scratch.buf;
    for y in 0..h {
        let py = y + win.pad.top;
        let src = &x[y * w..(y + 1) * w];
        if st == 1 {
            let start = py * cols + win.pad.left;
            buf[start..start + w].copy_from_slice(src);
            continue;
        }
        let (mut q, mut c) = (win.pad.left % st, win.pad.left / st);
        for &v in src {
            buf[(q * ph + py) * cols + c] = v;
            q += 1;
            if q == st {
                q = 0;
                c += 1;
            }
        }
    }
    let buf = &scratch.buf;
    // Per kernel column: (phase, column offset within the phase row).
    let mut taps = [(0usize, 0usize); 32];
    let kw = win.kw.min(taps.len());
    for (kx, t) in taps.iter_mut().enumerate().take(kw) {
        let off = kx * win.dilation;
        *t = (off % st, off / st);
    }
    #[cfg(target_arch = "x86_64")]
    if FMA {
        let geo = BlockGeo {
            cols,
            ph,
            st,
            dil: win.dilation,
            kh: win.kh,
            kw,
            wo,
            ho,
            act,
        };
        let max_idx = ((st - 1) * ph + ph - 1) * cols + cols;
        if max_idx <= buf.len() && (ho - 1) * st + (win.kh - 1) * win.dilation < ph {
            let mut oy = 0;
            while oy < ho {
                // SAFETY: this build runs only on CPUs with AVX2 + FMA (FMA is true only in
                // `plane_forward_avx2`), and every load stays inside `buf`: rows are below `ph`
                // (checked above) and columns below `cols` (LANES of slack).
                unsafe {
                    if oy + 4 <= ho {
                        row_block_avx2::<4>(buf, &geo, &taps[..kw], wt, bias, oy, o);
                        oy += 4;
                    } else {
                        row_block_avx2::<1>(buf, &geo, &taps[..kw], wt, bias, oy, o);
                        oy += 1;
                    }
                }
            }
            return;
        }
    }
    for oy in 0..ho {
        let orow = &mut o[oy * wo..(oy + 1) * wo];
        let mut ox0 = 0;
        while ox0 < wo {
            let n = LANES.min(wo - ox0);
            let mut acc = [bias; LANES];
            for ky in 0..win.kh {
                let py = oy * st + ky * win.dilation;
                for (kx, &(q, c)) in taps.iter().enumerate().take(kw) {
                    let row = &buf[(q * ph + py) * cols + ox0 + c..][..LANES];
                    let wv = wt[ky * win.kw + kx];
                    for j in 0..LANES {
                        acc[j] = if FMA {
                            row[j].mul_add(wv, acc[j])
                        } else {
                            acc[j] + wv * row[j]
                        };
                    }
                }
            }
            orow[ox0..ox0 + n].copy_from_slice(&acc[..n]);
            ox0 += LANES;
        }
    }
    act.apply(o);
}

/// Geometry of the padded plane used by the AVX2 block kernel.
struct BlockGeo {
    cols: usize,
    ph: usize,
    st: usize,
    dil: usize,
    kh: usize,
    kw: usize,
    wo: usize,
    ho: usize,
    act: Activation,
}

/// Computes `R` consecutive output rows starting at `oy0`, 8 columns at a time, with `R`
/// independent accumulators; applies the activation before storing.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn row_block_avx2<const R: usize>(
    buf: &[f32],
    g: &BlockGeo,
    taps: &[(usize, usize)],
    wt: &[f32],
    bias: f32,
    oy0: usize,
    o: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (lo, hi) = match g.act {
        Activation::None => (f32::NEG_INFINITY, f32::INFINITY),
        Activation::Relu => (0.0, f32::INFINITY),
        Activation::Relu6 => (0.0, 6.0),
    };
    let (vlo, vhi) = (_mm256_set1_ps(lo), _mm256_set1_ps(hi));
    let p = buf.as_ptr();
    let mut ox0 = 0;
    while ox0 < g.wo {
        let mut acc = [_mm256_set1_ps(bias); R];
        for ky in 0..g.kh {
            for (kx, &(q, c)) in taps.iter().enumerate() {
                let wv = _mm256_set1_ps(wt[ky * g.kw + kx]);
                for (r, a) in acc.iter_mut().enumerate() {
                    let py = (oy0 + r) * g.st + ky * g.dil;
                    let idx = (q * g.ph + py) * g.cols + ox0 + c;
                    // SAFETY: see the caller: idx + 8 <= buf.len().
                    let v = _mm256_loadu_ps(p.add(idx));
                    *a = _mm256_fmadd_ps(v, wv, *a);
                }
            }
        }
        let n = LANES.min(g.wo - ox0);
        for (r, a) in acc.iter().enumerate() {
            let v = _mm256_min_ps(_mm256_max_ps(*a, vlo), vhi);
            let mut tmp = [0.0f32; LANES];
            _mm256_storeu_ps(tmp.as_mut_ptr(), v);
            let oy = oy0 + r;
            debug_assert!(oy < g.ho);
            o[oy * g.wo + ox0..oy * g.wo + ox0 + n].copy_from_slice(&tmp[..n]);
        }
        ox0 += LANES;
    }
}

/// Input-gradient pass over one plane (`gi` overwritten).
#[inline(always)]
fn plane_backward<const FMA: bool>(s: &DwShape, go: &[f32], wt: &[f32], gi: &mut [f32]) {
    let (ho, wo) = s.win.output_size(s.h, s.w);
    let (h, w, win) = (s.h, s.w, s.win);
    gi.fill(0.0);
    for oy in 0..ho {
        let grow = &go[oy * wo..(oy + 1) * wo];
        for ky in 0..win.kh {
            let iy = (oy * win.stride + ky * win.dilation) as isize - win.pad.top as isize;
            if iy < 0 || iy >= h as isize {
                continue;
            }
            let irow = &mut gi[iy as usize * w..(iy as usize + 1) * w];
            for kx in 0..win.kw {
                let wv = wt[ky * win.kw + kx];
                let (lo, hi) =
                    Window::valid_out_range(kx, win.dilation, win.stride, win.pad.left, w, wo);
                if lo >= hi {
                    continue;
                }
                let ix0 = lo * win.stride + kx * win.dilation - win.pad.left;
                if win.stride == 1 {
                    axpy::<FMA>(&mut irow[ix0..ix0 + (hi - lo)], &grow[lo..hi], wv);
                } else {
                    for (j, &g) in grow[lo..hi].iter().enumerate() {
                        irow[ix0 + j * win.stride] += wv * g;
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
/// AVX2 + FMA build of [`plane_forward`].
unsafe fn plane_forward_avx2(
    s: &DwShape,
    x: &[f32],
    wt: &[f32],
    bias: f32,
    act: Activation,
    o: &mut [f32],
    scratch: &mut PadScratch,
) {
    plane_forward::<true>(s, x, wt, bias, act, o, scratch)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
/// AVX2 + FMA build of [`plane_backward`].
unsafe fn plane_backward_avx2(s: &DwShape, go: &[f32], wt: &[f32], gi: &mut [f32]) {
    plane_backward::<true>(s, go, wt, gi)
}

/// Whether the AVX2 + FMA builds may run on this CPU.
fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `out = act(dwconv(input, weight) + bias)`; `weight` is `[C, kh*kw]`, `out` is `planes × ho × wo`.
pub fn forward(
    s: &DwShape,
    input: &[f32],
    weight: &[f32],
    bias: &[f32],
    act: Activation,
    out: &mut [f32],
) {
    let (ho, wo) = s.win.output_size(s.h, s.w);
    let kk = s.win.kh * s.win.kw;
    let simd = has_avx2_fma();
    out.par_chunks_mut(ho * wo)
        .zip(input.par_chunks(s.h * s.w))
        .enumerate()
        .for_each_init(PadScratch::default, |scratch, (p, (o, x))| {
            let c = p % s.channels;
            let wt = &weight[c * kk..(c + 1) * kk];
            #[cfg(target_arch = "x86_64")]
            if simd {
                // SAFETY: the CPU supports AVX2 and FMA (checked at runtime just above).
                unsafe { plane_forward_avx2(s, x, wt, bias[c], act, o, scratch) };
                return;
            }
            let _ = simd;
            plane_forward::<false>(s, x, wt, bias[c], act, o, scratch);
        });
}

/// Input gradient: `grad_in = dwconv^T(grad_out)`; `grad_in` is overwritten.
pub fn backward_input(s: &DwShape, grad_out: &[f32], weight: &[f32], grad_in: &mut [f32]) {
    let (ho, wo) = s.win.output_size(s.h, s.w);
    let kk = s.win.kh * s.win.kw;
    let simd = has_avx2_fma();
    grad_in
        .par_chunks_mut(s.h * s.w)
        .zip(grad_out.par_chunks(ho * wo))
        .enumerate()
        .for_each(|(p, (gi, go))| {
            let c = p % s.channels;
            let wt = &weight[c * kk..(c + 1) * kk];
            #[cfg(target_arch = "x86_64")]
            if simd {
                // SAFETY: the CPU supports AVX2 and FMA (checked at runtime just above).
                unsafe { plane_backward_avx2(s, go, wt, gi) };
                return;
            }
            let _ = simd;
            plane_backward::<false>(s, go, wt, gi);
        });
}

/// Naive reference (direct definition, bounds-checked per tap), for tests.
pub fn reference(s: &DwShape, input: &[f32], weight: &[f32], bias: &[f32]) -> Vec<f32> {
    let (ho, wo) = s.win.output_size(s.h, s.w);
    let win = s.win;
    let mut out = vec![0.0; s.planes * ho * wo];
    for p in 0..s.planes {
        let c = p % s.channels;
        for oy in 0..ho {
            for ox in 0..wo {
                let mut acc = bias[c];
                for ky in 0..win.kh {
                    for kx in 0..win.kw {
                        let iy =
                            (oy * win.stride + ky * win.dilation) as isize - win.pad.top as isize;
                        let ix =
                            (ox * win.stride + kx * win.dilation) as isize - win.pad.left as isize;
                        if iy >= 0 && ix >= 0 && (iy as usize) < s.h && (ix as usize) < s.w {
                            acc += weight[c * win.kh * win.kw + ky * win.kw + kx]
                                * input[p * s.h * s.w + iy as usize * s.w + ix as usize];
                        }
                    }
                }
                out[p * ho * wo + oy * wo + ox] = acc;
            }
        }
    }
    out
}
