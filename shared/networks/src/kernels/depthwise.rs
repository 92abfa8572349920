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
    let (h, w) = (s.h, s.w);
    let win = s.win;
    let kk = win.kh * win.kw;
    out.par_chunks_mut(ho * wo)
        .zip(input.par_chunks(h * w))
        .enumerate()
        .for_each(|(p, (o, x))| {
            let c = p % s.channels;
            let wt = &weight[c * kk..(c + 1) * kk];
            o.fill(bias[c]);
            for oy in 0..ho {
                let orow = &mut o[oy * wo..(oy + 1) * wo];
                for ky in 0..win.kh {
                    let iy = (oy * win.stride + ky * win.dilation) as isize - win.pad.top as isize;
                    if iy < 0 || iy >= h as isize {
                        continue;
                    }
                    let xrow = &x[iy as usize * w..(iy as usize + 1) * w];
                    for kx in 0..win.kw {
                        let wv = wt[ky * win.kw + kx];
                        let (lo, hi) = Window::valid_out_range(
                            kx,
                            win.dilation,
                            win.stride,
                            win.pad.left,
                            w,
                            wo,
                        );
                        if lo >= hi {
                            continue;
                        }
                        let ix0 = lo * win.stride + kx * win.dilation - win.pad.left;
                        if win.stride == 1 {
                            let src = &xrow[ix0..ix0 + (hi - lo)];
                            for (d, &v) in orow[lo..hi].iter_mut().zip(src) {
                                *d += wv * v;
                            }
                        } else {
                            for (j, d) in orow[lo..hi].iter_mut().enumerate() {
                                *d += wv * xrow[ix0 + j * win.stride];
                            }
                        }
                    }
                }
            }
            act.apply(o);
        });
}

/// Input gradient: `grad_in = dwconv^T(grad_out)`; `grad_in` is overwritten.
pub fn backward_input(s: &DwShape, grad_out: &[f32], weight: &[f32], grad_in: &mut [f32]) {
    let (ho, wo) = s.win.output_size(s.h, s.w);
    let (h, w) = (s.h, s.w);
    let win = s.win;
    let kk = win.kh * win.kw;
    grad_in
        .par_chunks_mut(h * w)
        .zip(grad_out.par_chunks(ho * wo))
        .enumerate()
        .for_each(|(p, (gi, go))| {
            let c = p % s.channels;
            let wt = &weight[c * kk..(c + 1) * kk];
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
                        let (lo, hi) = Window::valid_out_range(
                            kx,
                            win.dilation,
                            win.stride,
                            win.pad.left,
                            w,
                            wo,
                        );
                        if lo >= hi {
                            continue;
                        }
                        let ix0 = lo * win.stride + kx * win.dilation - win.pad.left;
                        if win.stride == 1 {
                            let dst = &mut irow[ix0..ix0 + (hi - lo)];
                            for (d, &g) in dst.iter_mut().zip(&grow[lo..hi]) {
                                *d += wv * g;
                            }
                        } else {
                            for (j, &g) in grow[lo..hi].iter().enumerate() {
                                irow[ix0 + j * win.stride] += wv * g;
                            }
                        }
                    }
                }
            }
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
