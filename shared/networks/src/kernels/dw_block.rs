//! Building blocks of the depthwise kernels: the zero-padded, stride-phase-split plane
//! scratch, its fill (plain, or FastDepth's `nearest×2(low) + skip`), and the register-blocked
//! AVX-512 / AVX2 row kernels that sum every tap of a block of output rows in registers.

use super::depthwise::DwShape;
use super::{activation::Activation, Window};

/// Column slack after each padded row, so that a full block of SIMD lanes (two 16-lane
/// vectors) never reads past the end of a row.
pub(super) const SLACK: usize = 32;

/// Scratch of the forward pass: one zero-padded input plane (split into column phases for
/// strides > 1) so that the inner loop has no bounds logic. Every plane of a layer writes the
/// same interior positions, so the zero borders survive from one plane (and one call) to the
/// next: the buffer is re-zeroed only when the geometry changes.
#[derive(Default)]
pub(super) struct PadScratch {
    pub(super) key: Option<(usize, usize, Window)>,
    pub(super) buf: Vec<f32>,
}

thread_local! {
    /// Per-thread forward scratch, reused across calls (no allocation per frame).
    pub(super) static SCRATCH: std::cell::RefCell<PadScratch> = std::cell::RefCell::new(PadScratch::default());
}

/// Geometry of the padded plane used by the block kernels.
#[derive(Clone, Copy)]
pub(super) struct BlockGeo {
    pub(super) cols: usize,
    pub(super) ph: usize,
    pub(super) st: usize,
    pub(super) dil: usize,
    pub(super) kh: usize,
    pub(super) kw: usize,
    pub(super) wo: usize,
    pub(super) ho: usize,
    pub(super) act: Activation,
    /// Offset of each tap `ky·kw + kx` in the padded plane, relative to the output position
    /// (valid for the first `min(kh·kw, MAX_TAPS)` taps).
    pub(super) offs: [usize; MAX_TAPS],
    /// Per kernel column: (phase, column offset within the phase row).
    pub(super) taps: [(usize, usize); 32],
    /// Taps summed per output (kh·kw; cin·kh·kw for the small dense conv).
    pub(super) nt: usize,
}

impl BlockGeo {
    pub(super) fn new(s: &DwShape, act: Activation) -> Self {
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

    pub(super) fn plane_len(&self) -> usize {
        self.st * self.ph * self.cols
    }

    pub(super) fn clamp(&self) -> (f32, f32) {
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
pub(super) enum Src<'a> {
    Plain(&'a [f32]),
    UpAdd(&'a [f32], &'a [f32]),
}

/// Copies one plane into the padded (phase-split) scratch.
#[inline(always)]
pub(super) fn fill_padded(
    s: &DwShape,
    g: &BlockGeo,
    x: Src<'_>,
    scratch: &mut PadScratch,
    avx512: bool,
) {
    prepare(s, g.plane_len(), scratch);
    fill_plane(s, g, x, &mut scratch.buf, avx512);
}

/// Sizes `scratch` to `len` values for the geometry of `s`, zeroing it when that changed.
#[inline(always)]
pub(super) fn prepare(s: &DwShape, len: usize, scratch: &mut PadScratch) {
    let key = (s.h, s.w, s.win);
    if scratch.key != Some(key) || scratch.buf.len() != len {
        scratch.buf.clear();
        scratch.buf.resize(len, 0.0);
        scratch.key = Some(key);
    }
}

/// Writes the interior of one padded plane `buf` (`plane_len` values) from `x`.
#[inline(always)]
pub(super) fn fill_plane(s: &DwShape, g: &BlockGeo, x: Src<'_>, buf: &mut [f32], avx512: bool) {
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
pub(super) unsafe fn copy_avx512(src: &[f32], dst: &mut [f32]) {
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
pub(super) unsafe fn deinterleave2_avx512(src: &[f32], dst: *mut f32, e0: usize, o0: usize) {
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
pub(super) fn tap_offsets(win: &Window) -> [(usize, usize); 32] {
    let mut taps = [(0usize, 0usize); 32];
    for (kx, t) in taps.iter_mut().enumerate().take(win.kw.min(32)) {
        let off = kx * win.dilation;
        *t = (off % win.stride, off / win.stride);
    }
    taps
}

/// Which SIMD build of the forward kernel runs on this CPU.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Simd {
    /// AVX-512F.
    Avx512,
    /// AVX2 + FMA.
    Avx2,
    /// Neither.
    Scalar,
}

pub(super) fn simd_level() -> Simd {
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
pub(super) fn plane_forward(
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
pub(super) const MAX_TAPS: usize = 64;

/// [`plane_forward`] compiled for AVX-512, so that its row copies and block kernels inline.
///
/// # Safety
/// AVX-512F must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn plane_forward_avx512(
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
pub(super) unsafe fn rows_avx512<const R: usize>(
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
pub(super) struct BlockArgs<'a> {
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
pub(super) unsafe fn block_avx512<const R: usize, const B: usize>(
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
pub(super) unsafe fn rows_avx2<const R: usize>(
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

/// Whether the AVX2 + FMA builds may run on this CPU.
pub(super) fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
