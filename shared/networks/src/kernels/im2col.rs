//! Dense k×k convolution through im2col + GEMM, with asymmetric zero padding.

use super::{
    activation::Activation,
    pointwise::{sgemm, MatRef},
    Window,
};

/// Shape of one dense convolution problem.
#[derive(Debug, Clone, Copy)]
pub struct DenseShape {
    /// Batch size.
    pub n: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Window geometry.
    pub win: Window,
}

impl DenseShape {
    /// Rows of the column matrix (`Cin·kh·kw`).
    pub fn col_rows(&self) -> usize {
        self.cin * self.win.kh * self.win.kw
    }
}

/// Fills `cols` (`[Cin·kh·kw, Ho·Wo]`) from one image `x` (`[Cin, H, W]`).
pub fn im2col(s: &DenseShape, x: &[f32], cols: &mut [f32]) {
    let win = s.win;
    let (ho, wo) = win.output_size(s.h, s.w);
    let mut r = 0;
    for c in 0..s.cin {
        let plane = &x[c * s.h * s.w..(c + 1) * s.h * s.w];
        for ky in 0..win.kh {
            for kx in 0..win.kw {
                let dst = &mut cols[r * ho * wo..(r + 1) * ho * wo];
                r += 1;
                let (lo, hi) =
                    Window::valid_out_range(kx, win.dilation, win.stride, win.pad.left, s.w, wo);
                for oy in 0..ho {
                    let drow = &mut dst[oy * wo..(oy + 1) * wo];
                    let iy = (oy * win.stride + ky * win.dilation) as isize - win.pad.top as isize;
                    if iy < 0 || iy >= s.h as isize || lo >= hi {
                        drow.fill(0.0);
                        continue;
                    }
                    let xrow = &plane[iy as usize * s.w..(iy as usize + 1) * s.w];
                    drow[..lo].fill(0.0);
                    drow[hi..].fill(0.0);
                    let ix0 = lo * win.stride + kx * win.dilation - win.pad.left;
                    for (j, d) in drow[lo..hi].iter_mut().enumerate() {
                        *d = xrow[ix0 + j * win.stride];
                    }
                }
            }
        }
    }
}

/// Scatters-adds `cols` back into one image gradient `gx` (`[Cin, H, W]`, accumulated).
pub fn col2im(s: &DenseShape, cols: &[f32], gx: &mut [f32]) {
    let win = s.win;
    let (ho, wo) = win.output_size(s.h, s.w);
    let mut r = 0;
    for c in 0..s.cin {
        let plane = &mut gx[c * s.h * s.w..(c + 1) * s.h * s.w];
        for ky in 0..win.kh {
            for kx in 0..win.kw {
                let src = &cols[r * ho * wo..(r + 1) * ho * wo];
                r += 1;
                let (lo, hi) =
                    Window::valid_out_range(kx, win.dilation, win.stride, win.pad.left, s.w, wo);
                for oy in 0..ho {
                    let iy = (oy * win.stride + ky * win.dilation) as isize - win.pad.top as isize;
                    if iy < 0 || iy >= s.h as isize || lo >= hi {
                        continue;
                    }
                    let xrow = &mut plane[iy as usize * s.w..(iy as usize + 1) * s.w];
                    let ix0 = lo * win.stride + kx * win.dilation - win.pad.left;
                    for (j, &v) in src[oy * wo + lo..oy * wo + hi].iter().enumerate() {
                        xrow[ix0 + j * win.stride] += v;
                    }
                }
            }
        }
    }
}

/// `out = act(conv(x, W) + b)`; `weight` is `[Cout, Cin·kh·kw]`; `cols` is scratch of
/// `col_rows × Ho·Wo` elements.
pub fn forward(
    s: &DenseShape,
    input: &[f32],
    weight: &[f32],
    bias: &[f32],
    act: Activation,
    cols: &mut [f32],
    out: &mut [f32],
) -> bool {
    let (ho, wo) = s.win.output_size(s.h, s.w);
    let hw = ho * wo;
    let k = s.col_rows();
    let direct = super::depthwise::dense_small_supported(s.cin, &s.win);
    for b in 0..s.n {
        let x = &input[b * s.cin * s.h * s.w..(b + 1) * s.cin * s.h * s.w];
        if direct {
            let Some(o) = out.get_mut(b * s.cout * hw..(b + 1) * s.cout * hw) else {
                return false;
            };
            let (hh, ww) = (s.h, s.w);
            let (wt, bs) = (weight, bias);
            if !super::depthwise::dense_small_forward(
                s.cin,
                s.cout,
                (hh, ww),
                s.win,
                x,
                wt,
                bs,
                act,
                o,
            ) {
                return false;
            }
            continue;
        }
        im2col(
            s,
            &input[b * s.cin * s.h * s.w..(b + 1) * s.cin * s.h * s.w],
            cols,
        );
        let Some(o) = out.get_mut(b * s.cout * hw..(b + 1) * s.cout * hw) else {
            return false;
        };
        if !super::pointwise::conv_gemm(s.cout, k, hw, weight, cols, bias, act, None, o) {
            return false;
        }
    }
    true
}

/// Input gradient of the dense convolution (overwrites `grad_in`); `cols` is scratch.
pub fn backward_input(
    s: &DenseShape,
    grad_out: &[f32],
    weight: &[f32],
    cols: &mut [f32],
    grad_in: &mut [f32],
) -> bool {
    let (ho, wo) = s.win.output_size(s.h, s.w);
    let hw = ho * wo;
    let k = s.col_rows();
    grad_in.fill(0.0);
    for b in 0..s.n {
        let go = &grad_out[b * s.cout * hw..(b + 1) * s.cout * hw];
        let ok = sgemm(
            k,
            hw,
            s.cout,
            cols,
            MatRef {
                data: weight,
                rs: 1,
                cs: k,
            },
            MatRef {
                data: go,
                rs: hw,
                cs: 1,
            },
            false,
        );
        if !ok {
            return false;
        }
        col2im(
            s,
            cols,
            &mut grad_in[b * s.cin * s.h * s.w..(b + 1) * s.cin * s.h * s.w],
        );
    }
    true
}
