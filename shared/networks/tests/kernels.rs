//! Custom kernels against naive references and their gradients against finite differences.

use candle_core::{Device, Tensor, Var};
use sol_networks::kernels::activation::Activation;
use sol_networks::kernels::depthwise::{self, DwShape};
use sol_networks::kernels::im2col::{self, DenseShape};
use sol_networks::kernels::{Pad2d, Window};
use sol_networks::layers::{Conv, ConvKind};
use sol_networks::ops::NearestOp;
use sol_networks::refiner::{RefinedConv, Refiner, RefinerInit};

fn rand_vec(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 33) as f32 / (1u64 << 31) as f32) - 0.5
        })
        .collect()
}

fn win(k: usize, stride: usize, dilation: usize, pad: [usize; 4]) -> Window {
    Window {
        kh: k,
        kw: k,
        stride,
        dilation,
        pad: Pad2d {
            top: pad[0],
            bottom: pad[1],
            left: pad[2],
            right: pad[3],
        },
    }
}

#[test]
fn depthwise_matches_naive_reference() {
    let cases = [
        win(3, 1, 1, [1, 1, 1, 1]),
        win(3, 2, 1, [0, 1, 0, 1]),
        win(3, 2, 1, [1, 1, 1, 1]),
        win(5, 1, 2, [4, 4, 4, 4]),
        win(5, 1, 1, [2, 2, 2, 2]),
        win(3, 1, 2, [2, 2, 2, 2]),
    ];
    // Small planes, then planes wider than one and two SIMD blocks (full blocks + tails).
    let sizes = [(11, 9), (13, 37), (9, 70), (12, 64), (6, 33)];
    for (i, (w, &(h, wd))) in cases
        .iter()
        .flat_map(|w| sizes.iter().map(move |s| (w, s)))
        .enumerate()
    {
        let c = 5;
        let s = DwShape {
            planes: 2 * c,
            channels: c,
            h,
            w: wd,
            win: *w,
        };
        let x = rand_vec(2 * c * h * wd, i as u64);
        let k = rand_vec(c * w.kh * w.kw, 100 + i as u64);
        let b = rand_vec(c, 200 + i as u64);
        let (ho, wo) = w.output_size(h, wd);
        let mut out = vec![0.0; 2 * c * ho * wo];
        depthwise::forward(&s, &x, &k, &b, Activation::None, &mut out);
        let want = depthwise::reference(&s, &x, &k, &b);
        let err = out
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 1e-5, "case {i}: {err}");
        depthwise::forward(&s, &x, &k, &b, Activation::Relu6, &mut out);
        let err = out
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b.clamp(0.0, 6.0)).abs())
            .fold(0.0, f32::max);
        assert!(err < 1e-5, "case {i} relu6: {err}");
    }
}

/// Checks d(sum(f(x)·r))/dx from autograd against central differences at a few entries.
fn check_input_grad(
    f: &dyn Fn(&Tensor) -> Tensor,
    dims: (usize, usize, usize, usize),
    seed: u64,
    eps: f32,
) {
    let n = dims.0 * dims.1 * dims.2 * dims.3;
    let x0 = rand_vec(n, seed);
    let xv = Var::from_tensor(&Tensor::from_vec(x0.clone(), dims, &Device::Cpu).unwrap()).unwrap();
    let y = f(xv.as_tensor());
    let r = Tensor::from_vec(rand_vec(y.elem_count(), seed + 1), y.dims(), &Device::Cpu).unwrap();
    let loss = (y * &r).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    let g: Vec<f32> = grads
        .get(xv.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let eval = |x: &[f32]| -> f64 {
        let t = Tensor::from_vec(x.to_vec(), dims, &Device::Cpu).unwrap();
        let y = f(&t).to_dtype(candle_core::DType::F64).unwrap();
        let r64 = r.to_dtype(candle_core::DType::F64).unwrap();
        (y * r64)
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
    };
    for idx in (0..n).step_by((n / 13).max(1)) {
        let mut xp = x0.clone();
        xp[idx] += eps;
        let mut xm = x0.clone();
        xm[idx] -= eps;
        let fd = (eval(&xp) - eval(&xm)) / (2.0 * eps as f64);
        let tol = 2e-3 * (1.0 + fd.abs());
        assert!(
            (fd - g[idx] as f64).abs() < tol,
            "entry {idx}: fd {fd} autograd {}",
            g[idx]
        );
    }
}

fn conv(kind: ConvKind, cin: usize, cout: usize, w: Window, act: Activation, seed: u64) -> Conv {
    let per = if kind == ConvKind::Depthwise { 1 } else { cin } * w.kh * w.kw;
    Conv::from_parts(
        "t",
        kind,
        cin,
        cout,
        w,
        act,
        rand_vec(cout * per, seed),
        rand_vec(cout, seed + 9),
    )
    .unwrap()
}

#[test]
fn frozen_conv_input_gradients_match_finite_differences() {
    let dw = conv(
        ConvKind::Depthwise,
        4,
        4,
        win(3, 2, 1, [0, 1, 0, 1]),
        Activation::None,
        1,
    );
    check_input_grad(&|x| dw.forward(x).unwrap(), (2, 4, 9, 8), 10, 1e-2);
    let dwd = conv(
        ConvKind::Depthwise,
        3,
        3,
        win(5, 1, 2, [4, 4, 4, 4]),
        Activation::None,
        2,
    );
    check_input_grad(&|x| dwd.forward(x).unwrap(), (1, 3, 10, 10), 11, 1e-2);
    let pw = conv(
        ConvKind::Pointwise,
        6,
        5,
        win(1, 1, 1, [0; 4]),
        Activation::None,
        3,
    );
    check_input_grad(&|x| pw.forward(x).unwrap(), (2, 6, 5, 4), 12, 1e-2);
    let dense = conv(
        ConvKind::Dense,
        3,
        4,
        win(3, 2, 1, [1, 1, 1, 1]),
        Activation::None,
        4,
    );
    check_input_grad(&|x| dense.forward(x).unwrap(), (2, 3, 8, 7), 13, 1e-2);
    let relu = conv(
        ConvKind::Pointwise,
        4,
        4,
        win(1, 1, 1, [0; 4]),
        Activation::Relu6,
        5,
    );
    check_input_grad(
        &|x| relu.forward(&(x * 4.0).unwrap()).unwrap(),
        (1, 4, 6, 6),
        14,
        1e-3,
    );
    check_input_grad(
        &|x| x.apply_op1(NearestOp { ho: 8, wo: 6 }).unwrap(),
        (2, 3, 4, 3),
        15,
        1e-2,
    );
}

#[test]
fn refiner_gradients_match_finite_differences() {
    // Gain 2.5 checks the scale-and-shift parameterisation `1 + g·(s̃ − 1)`, `g·t̃` too.
    for (gain, kind, w, cin) in [
        (1.0, ConvKind::Pointwise, win(1, 1, 1, [0; 4]), 5),
        (1.0, ConvKind::Depthwise, win(3, 1, 1, [1, 1, 1, 1]), 4),
        (2.5, ConvKind::Depthwise, win(3, 1, 1, [1, 1, 1, 1]), 4),
        (1.0, ConvKind::Dense, win(3, 2, 1, [0, 1, 0, 1]), 3),
    ] {
        let init = RefinerInit {
            rank: 3,
            alpha: 6.0,
            seed: 1,
            scale_shift_gain: gain,
        };
        let layer =
            RefinedConv::new(conv(kind, cin, 4, w, Activation::Relu, 7), Some(&init), 1).unwrap();
        // Make B non-zero so that gradients of A are non-trivial.
        let vars = {
            let mut v = Vec::new();
            layer.collect_vars(&mut v);
            v
        };
        if let Some(Refiner::LowRank(lr)) = &layer.refiner {
            lr.b.set(&Tensor::from_vec(rand_vec(4 * 3, 3), (4, 3), &Device::Cpu).unwrap())
                .unwrap();
        }
        // A trained-looking scale and shift (away from the identity) for the depthwise cases.
        if let Some(Refiner::ScaleShift(ss)) = &layer.refiner {
            let s: Vec<f32> = rand_vec(4, 8).iter().map(|v| 1.0 + 0.1 * v).collect();
            ss.scale
                .set(&Tensor::from_vec(s, 4, &Device::Cpu).unwrap())
                .unwrap();
            ss.shift
                .set(&Tensor::from_vec(rand_vec(4, 9), 4, &Device::Cpu).unwrap())
                .unwrap();
        }
        let x = Tensor::from_vec(rand_vec(2 * cin * 36, 5), (2, cin, 6, 6), &Device::Cpu).unwrap();
        let y0 = layer.forward(&x).unwrap();
        let r = Tensor::from_vec(rand_vec(y0.elem_count(), 6), y0.dims(), &Device::Cpu).unwrap();
        // The input gradient through the fused refined op, too.
        check_input_grad(&|xx| layer.forward(xx).unwrap(), (2, cin, 6, 6), 21, 1e-3);
        let loss = |layer: &RefinedConv| -> Tensor {
            (layer.forward(&x).unwrap() * &r)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        let grads = loss(&layer).backward().unwrap();
        for (name, var) in &vars {
            let g: Vec<f32> = grads
                .get(var.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let v0: Vec<f32> = var.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            for idx in 0..v0.len().min(6) {
                let eps = 1e-3f32;
                let eval = |d: f32| {
                    let mut v = v0.clone();
                    v[idx] += d;
                    var.set(&Tensor::from_vec(v, var.dims(), &Device::Cpu).unwrap())
                        .unwrap();
                    loss(&layer).to_scalar::<f32>().unwrap() as f64
                };
                let fd = (eval(eps) - eval(-eps)) / (2.0 * eps as f64);
                var.set(&Tensor::from_vec(v0.clone(), var.dims(), &Device::Cpu).unwrap())
                    .unwrap();
                assert!(
                    (fd - g[idx] as f64).abs() < 2e-2 * (1.0 + fd.abs()),
                    "{name}[{idx}]: fd {fd} vs {}",
                    g[idx]
                );
            }
        }
    }
}

/// Naive dense convolution (bounds-checked per tap).
fn dense_reference(s: &DenseShape, x: &[f32], wt: &[f32], b: &[f32]) -> Vec<f32> {
    let win = s.win;
    let (ho, wo) = win.output_size(s.h, s.w);
    let mut out = vec![0.0; s.cout * ho * wo];
    for co in 0..s.cout {
        for oy in 0..ho {
            for ox in 0..wo {
                let mut acc = b[co];
                for ci in 0..s.cin {
                    for ky in 0..win.kh {
                        for kx in 0..win.kw {
                            let iy = (oy * win.stride + ky * win.dilation) as isize
                                - win.pad.top as isize;
                            let ix = (ox * win.stride + kx * win.dilation) as isize
                                - win.pad.left as isize;
                            if iy >= 0 && ix >= 0 && (iy as usize) < s.h && (ix as usize) < s.w {
                                let wi = ((co * s.cin + ci) * win.kh + ky) * win.kw + kx;
                                acc += wt[wi] * x[(ci * s.h + iy as usize) * s.w + ix as usize];
                            }
                        }
                    }
                }
                out[(co * ho + oy) * wo + ox] = acc;
            }
        }
    }
    out
}

#[test]
fn dense_conv_matches_naive_reference() {
    // RGB-stem shapes (direct kernel where the CPU has AVX-512) and a wider one (im2col + GEMM).
    for (i, (cin, w, h, wd)) in [
        (3, win(3, 2, 1, [0, 1, 0, 1]), 17, 40),
        (3, win(3, 2, 1, [1, 1, 1, 1]), 12, 9),
        (3, win(3, 1, 1, [1, 1, 1, 1]), 10, 37),
        (8, win(3, 1, 1, [1, 1, 1, 1]), 9, 20),
    ]
    .into_iter()
    .enumerate()
    {
        let cout = 5;
        let s = DenseShape {
            n: 2,
            cin,
            cout,
            h,
            w: wd,
            win: w,
        };
        let x = rand_vec(2 * cin * h * wd, 300 + i as u64);
        let k = rand_vec(cout * cin * 9, 400 + i as u64);
        let b = rand_vec(cout, 500 + i as u64);
        let (ho, wo) = w.output_size(h, wd);
        let mut out = vec![0.0; 2 * cout * ho * wo];
        let mut cols = vec![0.0; s.col_rows() * ho * wo];
        assert!(im2col::forward(
            &s,
            &x,
            &k,
            &b,
            Activation::Relu6,
            &mut cols,
            &mut out
        ));
        for img in 0..2 {
            let one = DenseShape { n: 1, ..s };
            let xi = &x[img * cin * h * wd..(img + 1) * cin * h * wd];
            let want = dense_reference(&one, xi, &k, &b);
            let got = &out[img * cout * ho * wo..(img + 1) * cout * ho * wo];
            let err = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b.clamp(0.0, 6.0)).abs())
                .fold(0.0, f32::max);
            assert!(err < 1e-5, "case {i} image {img}: {err}");
        }
    }
}

#[test]
fn depthwise_input_gradient_matches_naive_transpose() {
    for (i, w) in [
        win(3, 1, 1, [1, 1, 1, 1]),
        win(5, 1, 1, [2, 2, 2, 2]),
        win(3, 1, 2, [2, 2, 2, 2]),
        win(3, 2, 1, [0, 1, 0, 1]),
        win(3, 2, 1, [1, 1, 1, 1]),
        win(5, 2, 1, [2, 2, 2, 2]),
        win(3, 1, 1, [0, 2, 1, 1]),
    ]
    .into_iter()
    .enumerate()
    {
        for (h, wd) in [(9, 7), (13, 40)] {
            let c = 3;
            let s = DwShape {
                planes: 2 * c,
                channels: c,
                h,
                w: wd,
                win: w,
            };
            let (ho, wo) = w.output_size(h, wd);
            let g = rand_vec(2 * c * ho * wo, 600 + i as u64);
            let k = rand_vec(c * w.kh * w.kw, 700 + i as u64);
            let mut got = vec![0.0; 2 * c * h * wd];
            depthwise::backward_input(&s, &g, &k, &mut got);
            let mut want = vec![0.0f32; 2 * c * h * wd];
            for p in 0..2 * c {
                for oy in 0..ho {
                    for ox in 0..wo {
                        for ky in 0..w.kh {
                            for kx in 0..w.kw {
                                let iy =
                                    (oy * w.stride + ky * w.dilation) as isize - w.pad.top as isize;
                                let ix = (ox * w.stride + kx * w.dilation) as isize
                                    - w.pad.left as isize;
                                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < wd {
                                    want[(p * h + iy as usize) * wd + ix as usize] += k
                                        [(p % c) * w.kh * w.kw + ky * w.kw + kx]
                                        * g[(p * ho + oy) * wo + ox];
                                }
                            }
                        }
                    }
                }
            }
            let err = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(err < 1e-5, "case {i} {h}x{wd}: {err}");
        }
    }
}

#[test]
fn depthwise_on_upsampled_sum_equals_resize_add_then_depthwise() {
    use sol_networks::kernels::resize::nearest_add;
    for (i, (w, lh, lw)) in [
        (win(5, 1, 1, [2, 2, 2, 2]), 7, 7),
        (win(3, 1, 1, [1, 1, 1, 1]), 5, 20),
    ]
    .into_iter()
    .enumerate()
    {
        let c = 4;
        let (h, wd) = (2 * lh, 2 * lw);
        let low = rand_vec(c * lh * lw, 800 + i as u64);
        let skip = rand_vec(c * h * wd, 900 + i as u64);
        let k = rand_vec(c * w.kh * w.kw, 1000 + i as u64);
        let b = rand_vec(c, 1100 + i as u64);
        let s = DwShape {
            planes: c,
            channels: c,
            h,
            w: wd,
            win: w,
        };
        let mut sum = vec![0.0; c * h * wd];
        nearest_add(c, (lh, lw), (h, wd), &low, Some(&skip), &mut sum);
        let (ho, wo) = w.output_size(h, wd);
        let mut want = vec![0.0; c * ho * wo];
        depthwise::forward(&s, &sum, &k, &b, Activation::Relu, &mut want);
        let mut got = vec![0.0; c * ho * wo];
        assert!(depthwise::forward_upsampled_add(
            &s,
            &low,
            &skip,
            &k,
            &b,
            Activation::Relu,
            &mut got
        ));
        assert!(
            got.iter()
                .zip(&want)
                .all(|(p, q)| p.to_bits() == q.to_bits()),
            "case {i}"
        );
    }
}

#[test]
fn refiner_gradients_skip_an_input_that_needs_none() {
    // The network's input image needs no gradient: the fused ops then skip the transposed
    // convolution for it, and the refiners' gradients are bit for bit those computed with a
    // tracked input.
    for (kind, w, cin) in [
        (ConvKind::Pointwise, win(1, 1, 1, [0; 4]), 5),
        (ConvKind::Depthwise, win(3, 1, 1, [1, 1, 1, 1]), 4),
        (ConvKind::Dense, win(3, 2, 1, [0, 1, 0, 1]), 3),
    ] {
        let init = RefinerInit {
            rank: 3,
            alpha: 6.0,
            seed: 1,
            scale_shift_gain: 2.0,
        };
        let layer =
            RefinedConv::new(conv(kind, cin, 4, w, Activation::Relu, 7), Some(&init), 1).unwrap();
        let mut vars = Vec::new();
        layer.collect_vars(&mut vars);
        for (i, (_, v)) in vars.iter().enumerate() {
            let n = v.elem_count();
            let vals: Vec<f32> = rand_vec(n, 40 + i as u64).iter().map(|x| 1.0 + x).collect();
            v.set(&Tensor::from_vec(vals, v.dims(), &Device::Cpu).unwrap())
                .unwrap();
        }
        let data = rand_vec(2 * cin * 36, 5);
        let plain = Tensor::from_vec(data.clone(), (2, cin, 6, 6), &Device::Cpu).unwrap();
        let tracked = Var::from_vec(data, (2, cin, 6, 6), &Device::Cpu).unwrap();
        let loss = |x: &Tensor| {
            let y = layer.forward(x).unwrap();
            let r = Tensor::from_vec(rand_vec(y.elem_count(), 6), y.dims(), &Device::Cpu).unwrap();
            (y * r).unwrap().sum_all().unwrap()
        };
        let g_plain = loss(&plain).backward().unwrap();
        let g_tracked = loss(tracked.as_tensor()).backward().unwrap();
        assert!(
            g_plain.get(&plain).is_none(),
            "{kind:?}: a gradient was computed for an input that needs none"
        );
        assert!(g_tracked.get(tracked.as_tensor()).is_some(), "{kind:?}");
        for (name, v) in &vars {
            let a: Vec<f32> = g_plain
                .get(v.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let b: Vec<f32> = g_tracked
                .get(v.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            assert_eq!(a, b, "{kind:?} {name}");
        }
    }
}
