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

/// Column slack after each padded row, so that a full block of SIMD lanes (two 16-lane
/// vectors) never reads past the end of a row.
const SLACK: usize = 32;

/// Scratch of the forward pass: one zero-padded input plane (split into column phases for
/// strides > 1) so that the inner loop has no bounds logic. Every plane of a layer writes the
/// same interior positions, so the zero borders survive from one plane (and one call) to the
/// next: the buffer is re-zeroed only when the geometry changes.
#[derive(Default)]
struct PadScratch {
    key: Option<(usize, usize, Window)>,
    buf: Vec<f32>,
}

thread_local! {
    /// Per-thread forward scratch, reused across calls (no allocation per frame).
    static SCRATCH: std::cell::RefCell<PadScratch> = std::cell::RefCell::new(PadScratch::default());
}

/// Geometry of the padded plane used by the block kernels.
#[derive(Clone, Copy)]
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
    /// Offset of each tap `ky·kw + kx` in the padded plane, relative to the output position
    /// (valid for the first `min(kh·kw, MAX_TAPS)` taps).
    offs: [usize; MAX_TAPS],
    /// Per kernel column: (phase, column offset within the phase row).
    taps: [(usize, usize); 32],
    /// Taps summed per output (kh·kw; cin·kh·kw for the small dense conv).
    nt: usize,
}

impl BlockGeo {
    fn new(s: &DwShape, act: Activation) -> Self {
        let (ho, wo) = s.win.output_size(s.h, s.w);
        let win = s.win;
        let st = win.stride;
        let ph = s.h + win.pad.top + win.pad.bottom;
        let pw = s.w + win.pad.left + win.pad.right;
        let cols = pw.div_ceil(st) + SLACK;
        let mut offs = [0usize; MAX_TAPS];
        for ky in 0..win.kh {
            for kx in 0..win.kw {
                let (t, off) = (ky * win.kw + kx, kx * win.dilation);
                if t < MAX_TAPS {
                    offs[t] = ((off % st) * ph + ky * win.dilation) * cols + off / st;
                }
            }
        }
        Self {
            cols,
            ph,
            st,
            dil: win.dilation,
            kh: win.kh,
            kw: win.kw,
            wo,
            ho,
            act,
            offs,
            taps: tap_offsets(&win),
            nt: win.kh * win.kw,
        }
    }

    fn plane_len(&self) -> usize {
        self.st * self.ph * self.cols
    }

    fn clamp(&self) -> (f32, f32) {
        match self.act {
            Activation::None => (f32::NEG_INFINITY, f32::INFINITY),
            Activation::Relu => (0.0, f32::INFINITY),
            Activation::Relu6 => (0.0, 6.0),
        }
    }
}

/// The input of one plane: the plane itself, or FastDepth's decoder input `nearest×2(low) +
/// skip`, formed while padding (the full-resolution sum is never stored).
#[derive(Clone, Copy)]
enum Src<'a> {
    Plain(&'a [f32]),
    UpAdd(&'a [f32], &'a [f32]),
}

/// Copies one plane into the padded (phase-split) scratch.
#[inline(always)]
fn fill_padded(s: &DwShape, g: &BlockGeo, x: Src<'_>, scratch: &mut PadScratch, avx512: bool) {
    prepare(s, g.plane_len(), scratch);
    fill_plane(s, g, x, &mut scratch.buf, avx512);
}

/// Sizes `scratch` to `len` values for the geometry of `s`, zeroing it when that changed.
#[inline(always)]
fn prepare(s: &DwShape, len: usize, scratch: &mut PadScratch) {
    let key = (s.h, s.w, s.win);
    if scratch.key != Some(key) || scratch.buf.len() != len {
        scratch.buf.clear();
        scratch.buf.resize(len, 0.0);
        scratch.key = Some(key);
    }
}

/// Writes the interior of one padded plane `buf` (`plane_len` values) from `x`.
#[inline(always)]
fn fill_plane(s: &DwShape, g: &BlockGeo, x: Src<'_>, buf: &mut [f32], avx512: bool) {
    let (h, w, win, st) = (s.h, s.w, s.win, g.st);
    let x = match x {
        Src::Plain(x) => x,
        Src::UpAdd(low, skip) => {
            // Stride 1, exact ×2 (checked by `forward_upsampled_add`): the arithmetic of
            // `resize::nearest_add`.
            let lw = w / 2;
            for y in 0..h {
                let start = (y + win.pad.top) * g.cols + win.pad.left;
                let dst = &mut buf[start..start + w];
                let lrow = &low[(y / 2) * lw..(y / 2 + 1) * lw];
                let krow = &skip[y * w..(y + 1) * w];
                for ((pair, kp), &v) in dst.chunks_exact_mut(2).zip(krow.chunks_exact(2)).zip(lrow)
                {
                    pair[0] = v + kp[0];
                    pair[1] = v + kp[1];
                }
            }
            return;
        }
    };
    for y in 0..h {
        let py = y + win.pad.top;
        let src = &x[y * w..(y + 1) * w];
        if st == 1 {
            let start = py * g.cols + win.pad.left;
            let dst = &mut buf[start..start + w];
            #[cfg(target_arch = "x86_64")]
            if avx512 {
                // SAFETY: AVX-512F is available (checked by the caller); both slices have `w`
                // elements.
                unsafe { copy_avx512(src, dst) };
                continue;
            }
            dst.copy_from_slice(src);
        } else if st == 2 {
            // Even input columns land in phase (left % 2), odd ones in the other phase.
            let left = win.pad.left;
            let (qe, ce) = (left % 2, left / 2);
            let (qo, co) = ((left + 1) % 2, left.div_ceil(2));
            let e0 = (qe * g.ph + py) * g.cols + ce;
            let o0 = (qo * g.ph + py) * g.cols + co;
            let (ne, no) = (w.div_ceil(2), w / 2);
            debug_assert!(e0 + ne <= buf.len() && o0 + no <= buf.len());
            #[cfg(target_arch = "x86_64")]
            if avx512 {
                // SAFETY: AVX-512F is available (checked by the caller); both destination
                // ranges lie inside `buf` (each phase row holds ceil(pw / 2) + SLACK columns).
                unsafe { deinterleave2_avx512(src, buf.as_mut_ptr(), e0, o0) };
                continue;
            }
            let _ = avx512;
            for j in 0..ne {
                buf[e0 + j] = src[2 * j];
            }
            for j in 0..no {
                buf[o0 + j] = src[2 * j + 1];
            }
        } else {
            let (mut q, mut c) = (win.pad.left % st, win.pad.left / st);
            for &v in src {
                buf[(q * g.ph + py) * g.cols + c] = v;
                q += 1;
                if q == st {
                    q = 0;
                    c += 1;
                }
            }
        }
    }
}

/// `dst.copy_from_slice(src)` inline (short rows: no `memcpy` call per row).
///
/// # Safety
/// AVX-512F must be available; `src` and `dst` must have the same length.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn copy_avx512(src: &[f32], dst: &mut [f32]) {
    use std::arch::x86_64::*;
    let n = src.len().min(dst.len());
    let (s, d) = (src.as_ptr(), dst.as_mut_ptr());
    let mut i = 0;
    while i + 16 <= n {
        _mm512_storeu_ps(d.add(i), _mm512_loadu_ps(s.add(i)));
        i += 16;
    }
    if i < n {
        let m = ((1u32 << (n - i)) - 1) as __mmask16;
        _mm512_mask_storeu_ps(d.add(i), m, _mm512_maskz_loadu_ps(m, s.add(i)));
    }
}

/// `dst[e0 + j] = src[2j]`, `dst[o0 + j] = src[2j + 1]`.
///
/// # Safety
/// AVX-512F must be available; `dst[e0..e0 + ceil(n/2)]` and `dst[o0..o0 + n/2]` must be valid.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn deinterleave2_avx512(src: &[f32], dst: *mut f32, e0: usize, o0: usize) {
    use std::arch::x86_64::*;
    let n = src.len();
    let ie = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    let io = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    let p = src.as_ptr();
    let mut j = 0;
    while 2 * j + 32 <= n {
        let a = _mm512_loadu_ps(p.add(2 * j));
        let b = _mm512_loadu_ps(p.add(2 * j + 16));
        _mm512_storeu_ps(dst.add(e0 + j), _mm512_permutex2var_ps(a, ie, b));
        _mm512_storeu_ps(dst.add(o0 + j), _mm512_permutex2var_ps(a, io, b));
        j += 16;
    }
    while 2 * j < n {
        *dst.add(e0 + j) = src[2 * j];
        if 2 * j + 1 < n {
            *dst.add(o0 + j) = src[2 * j + 1];
        }
        j += 1;
    }
}

/// Per kernel column: (phase, column offset within the phase row).
fn tap_offsets(win: &Window) -> [(usize, usize); 32] {
    let mut taps = [(0usize, 0usize); 32];
    for (kx, t) in taps.iter_mut().enumerate().take(win.kw.min(32)) {
        let off = kx * win.dilation;
        *t = (off % win.stride, off / win.stride);
    }
    taps
}

/// Which SIMD build of the forward kernel runs on this CPU.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Simd {
    Avx512,
    Avx2,
    Scalar,
}

fn simd_level() -> Simd {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return Simd::Avx512;
        }
        if has_avx2_fma() {
            return Simd::Avx2;
        }
    }
    Simd::Scalar
}

/// Forward pass over one plane: pads the plane, then computes blocks of output rows × SIMD
/// lanes with all taps accumulated in registers and the activation applied before the store.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn plane_forward(
    s: &DwShape,
    g: &BlockGeo,
    x: Src<'_>,
    wt: &[f32],
    bias: f32,
    o: &mut [f32],
    scratch: &mut PadScratch,
    simd: Simd,
) {
    fill_padded(s, g, x, scratch, simd == Simd::Avx512);
    let buf = &scratch.buf;
    let taps = &g.taps[..g.kw.min(32)];
    let fits = g.kw <= 32
        && g.ho > 0
        && (g.ho - 1) * g.st + (g.kh - 1) * g.dil < g.ph
        && wt.len() >= g.kh * g.kw
        && o.len() >= g.ho * g.wo;
    #[cfg(target_arch = "x86_64")]
    if fits && simd != Simd::Scalar {
        let mut oy = 0;
        while oy < g.ho {
            let left = g.ho - oy;
            // Enough independent accumulators to hide the FMA latency: up to 8 rows when a row
            // is one vector wide, else up to 4 rows of two vectors.
            let r = match left {
                8.. if g.wo <= 16 => 8,
                4.. => 4,
                l => l,
            };
            // SAFETY: the SIMD level was detected at runtime; every load stays inside `buf`:
            // rows are below `ph` (checked in `fits`) and a block reads at most `wo + c + 31 <
            // cols` columns of a phase row (SLACK); stores are masked to the `wo` columns of
            // rows `< ho` of `o` (length checked in `fits`).
            unsafe {
                match (simd, r) {
                    (Simd::Avx512, _) if g.kh * g.kw > MAX_TAPS => {
                        rows_avx2::<1>(buf, g, taps, wt, bias, oy, o)
                    }
                    (Simd::Avx512, 8) => rows_avx512::<8>(buf, g, taps, wt, bias, oy, o),
                    (Simd::Avx512, 4) => rows_avx512::<4>(buf, g, taps, wt, bias, oy, o),
                    (Simd::Avx512, 3) => rows_avx512::<3>(buf, g, taps, wt, bias, oy, o),
                    (Simd::Avx512, 2) => rows_avx512::<2>(buf, g, taps, wt, bias, oy, o),
                    (Simd::Avx512, _) => rows_avx512::<1>(buf, g, taps, wt, bias, oy, o),
                    (_, 4 | 8) => {
                        rows_avx2::<4>(buf, g, taps, wt, bias, oy, o);
                    }
                    _ => rows_avx2::<1>(buf, g, taps, wt, bias, oy, o),
                }
            }
            oy += match (simd, r) {
                (Simd::Avx512, _) if g.kh * g.kw <= MAX_TAPS => r,
                (_, 4 | 8) => 4,
                _ => 1,
            };
        }
        return;
    }
    let _ = fits;
    let (lo, hi) = g.clamp();
    for oy in 0..g.ho {
        for ox in 0..g.wo {
            let mut acc = bias;
            for ky in 0..g.kh {
                let py = oy * g.st + ky * g.dil;
                for (kx, &(q, c)) in taps.iter().enumerate() {
                    acc += wt[ky * g.kw + kx] * buf[(q * g.ph + py) * g.cols + ox + c];
                }
            }
            o[oy * g.wo + ox] = acc.max(lo).min(hi);
        }
    }
}

/// Most kernel taps (kh·kw) the AVX-512 kernel handles; larger windows take the AVX2 path.
const MAX_TAPS: usize = 64;

/// [`plane_forward`] compiled for AVX-512, so that its row copies and block kernels inline.
///
/// # Safety
/// AVX-512F must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn plane_forward_avx512(
    s: &DwShape,
    g: &BlockGeo,
    x: Src<'_>,
    wt: &[f32],
    bias: f32,
    o: &mut [f32],
    scratch: &mut PadScratch,
) {
    plane_forward(s, g, x, wt, bias, o, scratch, Simd::Avx512)
}

/// `R` consecutive output rows from `oy0`: 32 columns (two 16-lane vectors) per step, the
/// right edge masked; `2R` accumulators kept in registers, every tap one broadcast and `2R`
/// loads + FMAs at precomputed offsets.
///
/// # Safety
/// AVX-512F must be available and `kh·kw <= MAX_TAPS`; see the bounds argument at the call
/// site.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn rows_avx512<const R: usize>(
    buf: &[f32],
    g: &BlockGeo,
    taps: &[(usize, usize)],
    wt: &[f32],
    bias: f32,
    oy0: usize,
    o: &mut [f32],
) {
    use std::arch::x86_64::*;
    let _ = taps;
    let nt = g.nt.min(MAX_TAPS);
    let offs = &g.offs;
    let rows: [usize; R] = std::array::from_fn(|r| (oy0 + r) * g.st * g.cols);
    let orows: [usize; R] = std::array::from_fn(|r| (oy0 + r) * g.wo);
    let (lo, hi) = g.clamp();
    let k = BlockArgs {
        p: buf.as_ptr(),
        offs: &offs[..nt],
        wt,
        bias,
        lo: _mm512_set1_ps(lo),
        hi: _mm512_set1_ps(hi),
        op: o.as_mut_ptr(),
    };
    let mask = |n: usize| -> __mmask16 { ((1u32 << n.min(16)) - 1) as __mmask16 };
    let mut ox0 = 0;
    while ox0 + 32 <= g.wo {
        block_avx512::<R, 2>(&k, &rows, &orows, ox0, [0xFFFF, 0xFFFF]);
        ox0 += 32;
    }
    let rem = g.wo - ox0;
    if rem > 16 {
        block_avx512::<R, 2>(&k, &rows, &orows, ox0, [0xFFFF, mask(rem - 16)]);
    } else if rem > 0 {
        block_avx512::<R, 1>(&k, &rows, &orows, ox0, [mask(rem)]);
    }
}

/// Shared arguments of [`block_avx512`].
#[cfg(target_arch = "x86_64")]
struct BlockArgs<'a> {
    p: *const f32,
    offs: &'a [usize],
    wt: &'a [f32],
    bias: f32,
    lo: std::arch::x86_64::__m512,
    hi: std::arch::x86_64::__m512,
    op: *mut f32,
}

/// One block of `R` rows × `B` vectors of output columns starting at `ox0`.
///
/// # Safety
/// AVX-512F must be available; `p + rows[r] + offs[t] + ox0 + 16·B` must stay inside the
/// padded plane and the masked stores inside the output (see [`rows_avx512`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn block_avx512<const R: usize, const B: usize>(
    k: &BlockArgs<'_>,
    rows: &[usize; R],
    orows: &[usize; R],
    ox0: usize,
    masks: [std::arch::x86_64::__mmask16; B],
) {
    use std::arch::x86_64::*;
    let mut acc = [[_mm512_set1_ps(k.bias); B]; R];
    for (t, &off) in k.offs.iter().enumerate() {
        let wv = _mm512_set1_ps(*k.wt.get_unchecked(t));
        let base = k.p.add(off + ox0);
        for r in 0..R {
            let src = base.add(rows[r]);
            for (b, a) in acc[r].iter_mut().enumerate() {
                *a = _mm512_fmadd_ps(_mm512_loadu_ps(src.add(16 * b)), wv, *a);
            }
        }
    }
    for r in 0..R {
        let dst = k.op.add(orows[r] + ox0);
        for (b, a) in acc[r].iter().enumerate() {
            let v = _mm512_min_ps(_mm512_max_ps(*a, k.lo), k.hi);
            _mm512_mask_storeu_ps(dst.add(16 * b), masks[b], v);
        }
    }
}

/// AVX2 + FMA version of [`rows_avx512`] (8 lanes per step, tail through a stack copy).
///
/// # Safety
/// AVX2 and FMA must be available; see the bounds argument at the call site.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn rows_avx2<const R: usize>(
    buf: &[f32],
    g: &BlockGeo,
    taps: &[(usize, usize)],
    wt: &[f32],
    bias: f32,
    oy0: usize,
    o: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (lo, hi) = g.clamp();
    let (vlo, vhi) = (_mm256_set1_ps(lo), _mm256_set1_ps(hi));
    let p = buf.as_ptr();
    let mut ox0 = 0;
    while ox0 < g.wo {
        let mut acc = [_mm256_set1_ps(bias); R];
        for ky in 0..g.kh {
            for (kx, &(q, c)) in taps.iter().enumerate() {
                let wv = _mm256_set1_ps(*wt.get_unchecked(ky * g.kw + kx));
                for (r, a) in acc.iter_mut().enumerate() {
                    let py = (oy0 + r) * g.st + ky * g.dil;
                    let v = _mm256_loadu_ps(p.add((q * g.ph + py) * g.cols + ox0 + c));
                    *a = _mm256_fmadd_ps(v, wv, *a);
                }
            }
        }
        let n = 8.min(g.wo - ox0);
        for (r, a) in acc.iter().enumerate() {
            let v = _mm256_min_ps(_mm256_max_ps(*a, vlo), vhi);
            let mut tmp = [0.0f32; 8];
            _mm256_storeu_ps(tmp.as_mut_ptr(), v);
            let row = (oy0 + r) * g.wo + ox0;
            o[row..row + n].copy_from_slice(&tmp[..n]);
        }
        ox0 += 8;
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
            let wt = &weight[co * nt..(co + 1) * nt];
            let mut oy = 0;
            while oy < g.ho {
                let r = match g.ho - oy {
                    8.. if g.wo <= 16 => 8,
                    4.. => 4,
                    l => l,
                };
                // SAFETY: AVX-512F is available (`dense_small_supported`); the tap offsets
                // address the `cin` padded planes of `buf` exactly as the depthwise kernel
                // addresses one (rows below `ph` checked above, columns within SLACK), and the
                // stores stay inside this output plane (`o` has `ho · wo` values).
                unsafe {
                    match r {
                        8 => rows_avx512::<8>(buf, &g, &[], wt, bias[co], oy, o),
                        4 => rows_avx512::<4>(buf, &g, &[], wt, bias[co], oy, o),
                        3 => rows_avx512::<3>(buf, &g, &[], wt, bias[co], oy, o),
                        2 => rows_avx512::<2>(buf, &g, &[], wt, bias[co], oy, o),
                        _ => rows_avx512::<1>(buf, &g, &[], wt, bias[co], oy, o),
                    }
                }
                oy += r;
            }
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

/// Input gradient: `grad_in = dwconv^T(grad_out)`; `grad_in` is overwritten.
///
/// At stride 1 this is a forward depthwise conv of `grad_out` with the flipped kernel and the
/// complementary padding, so it runs on the fast forward kernel.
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

/// Stride-1 input gradient through [`forward`]; `false` when the geometry does not allow it.
fn backward_as_forward(s: &DwShape, grad_out: &[f32], weight: &[f32], grad_in: &mut [f32]) -> bool {
    let win = s.win;
    let (ey, ex) = ((win.kh - 1) * win.dilation, (win.kw - 1) * win.dilation);
    let p = win.pad;
    if win.stride != 1 || p.top > ey || p.bottom > ey || p.left > ex || p.right > ex {
        return false;
    }
    let (ho, wo) = win.output_size(s.h, s.w);
    let flipped = Window {
        pad: super::Pad2d {
            top: ey - p.top,
            bottom: ey - p.bottom,
            left: ex - p.left,
            right: ex - p.right,
        },
        ..win
    };
    let kk = win.kh * win.kw;
    if flipped.output_size(ho, wo) != (s.h, s.w)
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
        h: ho,
        w: wo,
        win: flipped,
        ..*s
    };
    forward(&sh, grad_out, &wf, &zero, Activation::None, grad_in);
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
