//! 1×1 convolutions as matrix products (`W[Cout×Cin] · X[Cin×HW]` per image), via `gemm`.

use super::activation::Activation;

/// Row-major strided view of a matrix operand.
#[derive(Clone, Copy)]
pub struct MatRef<'a> {
    /// Backing data.
    pub data: &'a [f32],
    /// Row stride in elements.
    pub rs: usize,
    /// Column stride in elements.
    pub cs: usize,
}

/// `dst[m×n] (row-major, contiguous) = (accumulate ? dst : 0) + lhs[m×k] · rhs[k×n]`.
///
/// Panics never: operand extents are checked and a mismatch is reported as `false`.
pub fn sgemm(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    accumulate: bool,
) -> bool {
    let last = |r: &MatRef<'_>, rows: usize, cols: usize| {
        if rows == 0 || cols == 0 {
            0
        } else {
            (rows - 1) * r.rs + (cols - 1) * r.cs + 1
        }
    };
    if dst.len() < m * n || lhs.data.len() < last(&lhs, m, k) || rhs.data.len() < last(&rhs, k, n) {
        return false;
    }
    if m == 0 || n == 0 {
        return true;
    }
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(0.0);
        }
        return true;
    }
    let threads = super::threads();
    let par = if threads > 1 && m * n * k >= 1 << 15 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the extent checks above guarantee every element addressed by the given sizes and
    // strides lies inside the slices; `dst` is exclusively borrowed and does not alias the inputs.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
    true
}

/// Shape of one pointwise problem.
#[derive(Debug, Clone, Copy)]
pub struct PwShape {
    /// Batch size.
    pub n: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Pixels per plane (H × W).
    pub hw: usize,
}

/// `out = act(W · x + b)` for every image; `weight` is `[Cout, Cin]`.
pub fn forward(
    s: &PwShape,
    input: &[f32],
    weight: &[f32],
    bias: &[f32],
    act: Activation,
    out: &mut [f32],
) -> bool {
    if out.len() < s.n * s.cout * s.hw || input.len() < s.n * s.cin * s.hw {
        return false;
    }
    for b in 0..s.n {
        let o = &mut out[b * s.cout * s.hw..(b + 1) * s.cout * s.hw];
        let x = &input[b * s.cin * s.hw..(b + 1) * s.cin * s.hw];
        if !conv_gemm(s.cout, s.cin, s.hw, weight, x, bias, act, None, o) {
            return false;
        }
    }
    true
}

/// Bytes of one column block's operands (input and output columns) that should stay in L2
/// while the epilogue runs on it.
const BLOCK_BYTES: usize = 1 << 20;

/// A raw output pointer shared by the column-block workers.
#[derive(Clone, Copy)]
struct OutPtr(*mut f32);
// SAFETY: workers write disjoint column ranges of the output (see `conv_gemm`).
unsafe impl Send for OutPtr {}
// SAFETY: as above; the pointer itself is only copied.
unsafe impl Sync for OutPtr {}

/// `out[cout × hw] = act(W[cout × k] · X[k × hw] + b) (+ residual)`, all row-major.
///
/// The product runs in column blocks sized to stay in L2, and the epilogue (bias, activation,
/// optional residual add) runs on each block while it is still hot, instead of in a separate
/// pass over the whole output. Blocks are spread over the current rayon pool. Returns `false`
/// (and writes nothing) when an operand is too short.
#[allow(clippy::too_many_arguments)]
pub fn conv_gemm(
    cout: usize,
    k: usize,
    hw: usize,
    weight: &[f32],
    x: &[f32],
    bias: &[f32],
    act: Activation,
    residual: Option<&[f32]>,
    out: &mut [f32],
) -> bool {
    if weight.len() < cout * k
        || x.len() < k * hw
        || bias.len() < cout
        || out.len() < cout * hw
        || residual.is_some_and(|r| r.len() < cout * hw)
    {
        return false;
    }
    if cout == 0 || hw == 0 {
        return true;
    }
    let threads = super::threads();
    let fit = (BLOCK_BYTES / (4 * (k + cout).max(1))).max(64);
    let mut nb = fit.min(hw);
    if threads > 1 {
        nb = nb.min(hw.div_ceil(threads)).max(16.min(hw));
    }
    let blocks = hw.div_ceil(nb);
    let dst = OutPtr(out.as_mut_ptr());
    let block = |j: usize| {
        let j0 = j * nb;
        let n = nb.min(hw - j0);
        let d = dst;
        if k == 0 {
            // SAFETY: as below (disjoint, in-bounds columns).
            unsafe {
                for r in 0..cout {
                    std::ptr::write_bytes(d.0.add(r * hw + j0), 0, n);
                }
            }
        } else {
            // SAFETY: the extent checks above cover every addressed element: rows < cout with
            // stride hw and columns j0..j0+n <= hw of `out`; `x` rows < k, same columns; `weight`
            // cout × k. Each block writes only its own columns, so concurrent blocks never
            // alias; `out` does not alias the inputs (it is exclusively borrowed).
            unsafe {
                gemm::gemm(
                    cout,
                    n,
                    k,
                    d.0.add(j0),
                    1,
                    hw as isize,
                    false,
                    weight.as_ptr(),
                    1,
                    k as isize,
                    x.as_ptr().add(j0),
                    1,
                    hw as isize,
                    1.0,
                    1.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                );
            }
        }
        for r in 0..cout {
            // SAFETY: row r, columns j0..j0+n of `out`: in bounds and owned by this block.
            let row = unsafe { std::slice::from_raw_parts_mut(d.0.add(r * hw + j0), n) };
            let res = residual.map(|s| &s[r * hw + j0..r * hw + j0 + n]);
            epilogue(row, bias[r], act, res);
        }
    };
    if blocks == 1 || threads <= 1 {
        (0..blocks).for_each(block);
    } else {
        use rayon::prelude::*;
        (0..blocks).into_par_iter().for_each(block);
    }
    true
}

/// `row = act(row + b) (+ res)`.
fn epilogue(row: &mut [f32], b: f32, act: Activation, res: Option<&[f32]>) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512F is available (checked at runtime just above).
        unsafe { epilogue_avx512(row, b, act, res) };
        return;
    }
    epilogue_generic(row, b, act, res);
}

#[inline(always)]
fn epilogue_generic(row: &mut [f32], b: f32, act: Activation, res: Option<&[f32]>) {
    let (lo, hi) = match act {
        Activation::None => (f32::NEG_INFINITY, f32::INFINITY),
        Activation::Relu => (0.0, f32::INFINITY),
        Activation::Relu6 => (0.0, 6.0),
    };
    match res {
        None => row.iter_mut().for_each(|v| *v = (*v + b).max(lo).min(hi)),
        Some(res) => row
            .iter_mut()
            .zip(res)
            .for_each(|(v, &r)| *v = (*v + b).max(lo).min(hi) + r),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
/// AVX-512 build of [`epilogue_generic`].
unsafe fn epilogue_avx512(row: &mut [f32], b: f32, act: Activation, res: Option<&[f32]>) {
    epilogue_generic(row, b, act, res)
}

/// `v = act(v + bias[row])` over `rows × hw` values, in one pass.
pub fn bias_act(o: &mut [f32], hw: usize, bias: &[f32], act: Activation) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is available (checked at runtime just above).
        unsafe { bias_act_avx2(o, hw, bias, act) };
        return;
    }
    bias_act_generic(o, hw, bias, act);
}

#[inline(always)]
fn bias_act_generic(o: &mut [f32], hw: usize, bias: &[f32], act: Activation) {
    let (lo, hi) = match act {
        Activation::None => (f32::NEG_INFINITY, f32::INFINITY),
        Activation::Relu => (0.0, f32::INFINITY),
        Activation::Relu6 => (0.0, 6.0),
    };
    for (row, &b) in o.chunks_mut(hw).zip(bias) {
        for v in row {
            *v = (*v + b).max(lo).min(hi);
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
/// AVX2 build of [`bias_act_generic`].
unsafe fn bias_act_avx2(o: &mut [f32], hw: usize, bias: &[f32], act: Activation) {
    bias_act_generic(o, hw, bias, act)
}

/// Input gradient `grad_in = Wᵀ · grad_out` for every image (overwrites `grad_in`).
pub fn backward_input(s: &PwShape, grad_out: &[f32], weight: &[f32], grad_in: &mut [f32]) -> bool {
    for b in 0..s.n {
        let gi = &mut grad_in[b * s.cin * s.hw..(b + 1) * s.cin * s.hw];
        let go = &grad_out[b * s.cout * s.hw..(b + 1) * s.cout * s.hw];
        let ok = sgemm(
            s.cin,
            s.hw,
            s.cout,
            gi,
            MatRef {
                data: weight,
                rs: 1,
                cs: s.cin,
            },
            MatRef {
                data: go,
                rs: s.hw,
                cs: 1,
            },
            false,
        );
        if !ok {
            return false;
        }
    }
    true
}
