//! Depthwise (groups = channels) convolution, forward and input-gradient, NCHW, plus the
//! direct dense conv for few input channels that reuses the same block kernel.
//!
//! Each (image, channel) plane is independent, so planes are split over the worker threads;
//! each plane is copied once into a zero-padded (stride-phase-split) scratch and then computed
//! in register blocks of output rows × SIMD lanes (internals in `kernels/dw_block.rs`).

#[cfg(target_arch = "x86_64")]
use super::dw_block::plane_forward_avx512;
use super::dw_block::{
    fill_plane, has_avx2_fma, plane_forward, prepare, rows_avx512, simd_level, BlockGeo, Simd, Src,
    MAX_TAPS, SCRATCH,
};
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
/// AVX2 + FMA build of [`plane_backward`].
unsafe fn plane_backward_avx2(s: &DwShape, go: &[f32], wt: &[f32], gi: &mut [f32]) {
    plane_backward::<true>(s, go, wt, gi)
}

/// `out = act(dwconv(input, weight) + bias)`; `weight` is `[C, kh*kw]`, `out` is `planes × ho × wo`.
///
/// Planes are split into one contiguous run per worker thread; each thread reuses its own
/// padded scratch across calls, so no memory is allocated per call once warm.
pub fn forward(
    s: &DwShape,
    input: &[f32],
    weight: &[f32],
    bias: &[f32],
    act: Activation,
    out: &mut [f32],
) {
    forward_impl(s, input, None, weight, bias, act, out);
}

/// [`forward`] on the input `nearest×2(low) + skip` (FastDepth's decoder: resize, additive
/// skip, then this depthwise conv), formed plane by plane while padding, so the
/// full-resolution sum is never written out. `s` describes the full-resolution input; `low` is
/// `planes × h/2 × w/2`, `skip` `planes × h × w`. Bit for bit [`crate::kernels::resize::nearest_add`]
/// followed by [`forward`]. Returns `false` (nothing written) unless the stride is 1, `h` and
/// `w` are even and the operands are long enough.
#[allow(clippy::too_many_arguments)]
pub fn forward_upsampled_add(
    s: &DwShape,
    low: &[f32],
    skip: &[f32],
    weight: &[f32],
    bias: &[f32],
    act: Activation,
    out: &mut [f32],
) -> bool {
    let (ho, wo) = s.win.output_size(s.h, s.w);
    let n = s.planes * s.h * s.w;
    if s.win.stride != 1
        || !s.h.is_multiple_of(2)
        || !s.w.is_multiple_of(2)
        || low.len() < n / 4
        || skip.len() < n
        || out.len() < s.planes * ho * wo
    {
        return false;
    }
    forward_impl(s, low, Some(skip), weight, bias, act, out);
    true
}

/// Shared body of [`forward`] (`skip = None`) and [`forward_upsampled_add`].
fn forward_impl(
    s: &DwShape,
    input: &[f32],
    skip: Option<&[f32]>,
    weight: &[f32],
    bias: &[f32],
    act: Activation,
    out: &mut [f32],
) {
    let g = BlockGeo::new(s, act);
    let plane_out = g.ho * g.wo;
    let plane_in = if skip.is_some() {
        (s.h / 2) * (s.w / 2)
    } else {
        s.h * s.w
    };
    let kk = s.win.kh * s.win.kw;
    let short = input.len() < s.planes * plane_in
        || out.len() < s.planes * plane_out
        || weight.len() < s.channels * kk
        || bias.len() < s.channels
        || skip.is_some_and(|k| k.len() < s.planes * s.h * s.w);
    if plane_out == 0 || s.planes == 0 || s.channels == 0 || short {
        return;
    }
    let simd = simd_level();
    let run = |p0: usize, o: &mut [f32]| {
        SCRATCH.with(|cell| {
            let mut scratch = cell.borrow_mut();
            for (i, o) in o.chunks_mut(plane_out).enumerate() {
                let p = p0 + i;
                let c = p % s.channels;
                let wt = &weight[c * kk..(c + 1) * kk];
                let x = &input[p * plane_in..(p + 1) * plane_in];
                let src = match skip {
                    Some(k) => Src::UpAdd(x, &k[p * s.h * s.w..(p + 1) * s.h * s.w]),
                    None => Src::Plain(x),
                };
                #[cfg(target_arch = "x86_64")]
                if simd == Simd::Avx512 {
                    // SAFETY: AVX-512F was detected at runtime (`simd_level`).
                    unsafe { plane_forward_avx512(s, &g, src, wt, bias[c], o, &mut scratch) };
                    continue;
                }
                plane_forward(s, &g, src, wt, bias[c], o, &mut scratch, simd);
            }
        })
    };
    let out = &mut out[..s.planes * plane_out];
    let threads = super::threads().min(s.planes);
    if threads <= 1 {
        run(0, out);
        return;
    }
    let per = s.planes.div_ceil(threads);
    out.par_chunks_mut(per * plane_out)
        .enumerate()
        .for_each(|(i, o)| run(i * per, o));
}

/// Whether [`dense_small_forward`] runs a dense conv of `cin` input channels with window
/// `win` on this CPU (AVX-512 and `cin·kh·kw <= 64`).
pub fn dense_small_supported(cin: usize, win: &Window) -> bool {
    simd_level() == Simd::Avx512 && cin * win.kh * win.kw <= MAX_TAPS && win.kw <= 32
}

/// Dense convolution with few input channels (an RGB stem: `cin·kh·kw <= 64`), computed
/// directly instead of through im2col + GEMM: the `cin` input planes are padded once (split
/// into column phases for strides > 1) and every output plane sums its `cin·kh·kw` taps in
/// registers with the depthwise block kernel. `weight` is `[cout, cin·kh·kw]`; `input` one
/// image `cin × h × w`; `out` `cout × ho × wo`. Returns `false` (nothing written) when
/// unsupported ([`dense_small_supported`]) or an operand is too short.
#[allow(clippy::too_many_arguments)]
pub fn dense_small_forward(
    cin: usize,
    cout: usize,
    (h, w): (usize, usize),
    win: Window,
    input: &[f32],
    weight: &[f32],
    bias: &[f32],
    act: Activation,
    out: &mut [f32],
) -> bool {
    let s = DwShape {
        planes: cin,
        channels: cin,
        h,
        w,
        win,
    };
    let mut g = BlockGeo::new(&s, act);
    let kk = win.kh * win.kw;
    let nt = cin * kk;
    let plane_out = g.ho * g.wo;
    if !dense_small_supported(cin, &win)
        || g.ho == 0
        || (g.ho - 1) * g.st + (g.kh - 1) * g.dil >= g.ph
        || input.len() < cin * h * w
        || weight.len() < cout * nt
        || bias.len() < cout
        || out.len() < cout * plane_out
    {
        return false;
    }
    let pl = g.plane_len();
    let base = g.offs;
    for ci in 0..cin {
        for (t, &b) in base.iter().enumerate().take(kk) {
            g.offs[ci * kk + t] = ci * pl + b;
        }
    }
    g.nt = nt;
    SCRATCH.with(|cell| {
        let mut sc = cell.borrow_mut();
        prepare(&s, cin * pl, &mut sc);
        for ci in 0..cin {
            let x = &input[ci * h * w..(ci + 1) * h * w];
            fill_plane(
                &s,
                &g,
                Src::Plain(x),
                &mut sc.buf[ci * pl..(ci + 1) * pl],
                true,
            );
        }
        let buf: &[f32] = &sc.buf;
        let one = |co: usize, o: &mut [f32]| {
            dense_plane(buf, &g, &weight[co * nt..(co + 1) * nt], bias[co], o);
        };
        let out = &mut out[..cout * plane_out];
        if super::threads() > 1 {
            out.par_chunks_mut(plane_out)
                .enumerate()
                .for_each(|(co, o)| one(co, o));
        } else {
            out.chunks_mut(plane_out)
                .enumerate()
                .for_each(|(co, o)| one(co, o));
        }
    });
    true
}

/// One output plane of [`dense_small_forward`]: all rows, in register blocks.
fn dense_plane(buf: &[f32], g: &BlockGeo, wt: &[f32], bias: f32, o: &mut [f32]) {
    let mut oy = 0;
    while oy < g.ho {
        let r = match g.ho - oy {
            8.. if g.wo <= 16 => 8,
            4.. => 4,
            l => l,
        };
        // SAFETY: AVX-512F is available (`dense_small_supported`, checked by the caller); the
        // tap offsets address the `cin` padded planes of `buf` exactly as the depthwise kernel
        // addresses one (rows below `ph` checked by the caller, columns within SLACK), and the
        // stores stay inside this output plane (`o` has `ho · wo` values).
        #[cfg(target_arch = "x86_64")]
        unsafe {
            match r {
                8 => rows_avx512::<8>(buf, g, &[], wt, bias, oy, o),
                4 => rows_avx512::<4>(buf, g, &[], wt, bias, oy, o),
                3 => rows_avx512::<3>(buf, g, &[], wt, bias, oy, o),
                2 => rows_avx512::<2>(buf, g, &[], wt, bias, oy, o),
                _ => rows_avx512::<1>(buf, g, &[], wt, bias, oy, o),
            }
        }
        oy += r;
    }
}

/// Input gradient: `grad_in = dwconv^T(grad_out)`; `grad_in` is overwritten.
///
/// This is a forward depthwise conv of `grad_out` (with `stride − 1` zeros inserted between
/// samples) with the flipped kernel and the complementary padding, so it runs on the fast
/// forward kernel.
pub fn backward_input(s: &DwShape, grad_out: &[f32], weight: &[f32], grad_in: &mut [f32]) {
    if backward_as_forward(s, grad_out, weight, grad_in) {
        return;
    }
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

/// Input gradient through [`forward`]; `false` when the geometry does not allow it.
fn backward_as_forward(s: &DwShape, grad_out: &[f32], weight: &[f32], grad_in: &mut [f32]) -> bool {
    let win = s.win;
    let st = win.stride;
    let (ey, ex) = ((win.kh - 1) * win.dilation, (win.kw - 1) * win.dilation);
    let p = win.pad;
    let (ho, wo) = win.output_size(s.h, s.w);
    if ho == 0 || wo == 0 {
        return false;
    }
    // The output gradient with `st − 1` zeros inserted between samples (itself at stride 1).
    let (lh, lw) = ((ho - 1) * st + 1, (wo - 1) * st + 1);
    if p.top > ey || p.left > ex || s.h + p.top < lh || s.w + p.left < lw {
        return false;
    }
    let flipped = Window {
        stride: 1,
        pad: super::Pad2d {
            top: ey - p.top,
            bottom: s.h + p.top - lh,
            left: ex - p.left,
            right: s.w + p.left - lw,
        },
        ..win
    };
    let kk = win.kh * win.kw;
    if flipped.output_size(lh, lw) != (s.h, s.w)
        || weight.len() < s.channels * kk
        || grad_out.len() < s.planes * ho * wo
        || grad_in.len() < s.planes * s.h * s.w
    {
        return false;
    }
    let mut wf = vec![0.0f32; s.channels * kk];
    for (dst, src) in wf.chunks_mut(kk).zip(weight.chunks(kk)) {
        for (t, d) in dst.iter_mut().enumerate() {
            *d = src[kk - 1 - t];
        }
    }
    let zero = vec![0.0f32; s.channels];
    let sh = DwShape {
        h: lh,
        w: lw,
        win: flipped,
        ..*s
    };
    if st == 1 {
        forward(&sh, grad_out, &wf, &zero, Activation::None, grad_in);
        return true;
    }
    let mut spread = vec![0.0f32; s.planes * lh * lw];
    for (dst, src) in spread.chunks_mut(lh * lw).zip(grad_out.chunks(ho * wo)) {
        for (oy, srow) in src.chunks(wo).enumerate() {
            let drow = &mut dst[oy * st * lw..];
            for (ox, &v) in srow.iter().enumerate() {
                drow[ox * st] = v;
            }
        }
    }
    forward(&sh, &spread, &wf, &zero, Activation::None, grad_in);
    true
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
