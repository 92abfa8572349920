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
    for b in 0..s.n {
        let o = &mut out[b * s.cout * s.hw..(b + 1) * s.cout * s.hw];
        let x = &input[b * s.cin * s.hw..(b + 1) * s.cin * s.hw];
        let ok = sgemm(
            s.cout,
            s.hw,
            s.cin,
            o,
            MatRef {
                data: weight,
                rs: s.cin,
                cs: 1,
            },
            MatRef {
                data: x,
                rs: s.hw,
                cs: 1,
            },
            false,
        );
        if !ok {
            return false;
        }
        bias_act(o, s.hw, bias, act);
    }
    true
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
