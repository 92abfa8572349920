use super::*;
use candle_core::{DType, Device, Var};

const W: usize = 12;
const H: usize = 9;
const F: f64 = 10.0;

fn grid() -> PixelGrid {
    PixelGrid::new([F, F, 5.5, 4.0], W, H, DType::F64, &Device::Cpu).unwrap()
}

/// Texture on the plane Z = depth, seen from a camera at x-offset `cx_world`: B×3×H×W.
fn render(cx_world: f64, depth: f64) -> Tensor {
    let mut v = vec![0f64; 3 * H * W];
    for c in 0..3 {
        for y in 0..H {
            for x in 0..W {
                let xw = cx_world + (x as f64 - 5.5) / F * depth;
                let yw = (y as f64 - 4.0) / F * depth;
                v[(c * H + y) * W + x] =
                    0.5 + 0.3 * (2.5 * xw + c as f64).sin() * (1.7 * yw + 0.3).cos();
            }
        }
    }
    Tensor::from_vec(v, (1, 3, H, W), &Device::Cpu).unwrap()
}

fn pose(tx: f64) -> Tensor {
    let p = vec![1.0, 0.0, 0.0, tx, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    Tensor::from_vec(p, (1, 3, 4), &Device::Cpu).unwrap()
}

fn full(v: f64) -> Tensor {
    Tensor::full(v, (1, 1, H, W), &Device::Cpu).unwrap()
}

/// Bilinear sampling of a linear ramp is exact, and identity coordinates return the source.
#[test]
fn bilinear_sampling_is_exact_on_a_ramp() {
    let ramp: Vec<f64> = (0..H * W)
        .map(|i| 0.1 * (i % W) as f64 + 0.3 * (i / W) as f64)
        .collect();
    let src = Tensor::from_vec(ramp, (1, 1, H, W), &Device::Cpu).unwrap();
    let u = full(3.25);
    let v = full(2.5);
    let s: Vec<f64> = bilinear_sample(&src, &u, &v)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert!(s.iter().all(|x| (x - (0.325 + 0.75)).abs() < 1e-12));
    let proj = project(&grid(), &full(2.0), &pose(0.0)).unwrap();
    let back = bilinear_sample(&src, &proj.u, &proj.v).unwrap();
    let err = back
        .sub(&src)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f64>()
        .unwrap();
    assert!(err < 1e-5, "{err}"); // the last column is clamped 1e-6 inside
}

fn batch_loss(depth_t: &Tensor, depth_s: &Tensor, img_t: &Tensor, img_s: &Tensor) -> LossOutput {
    batch_loss_with(depth_t, depth_s, img_t, img_s, &LossParams::default())
}

fn batch_loss_with(
    depth_t: &Tensor,
    depth_s: &Tensor,
    img_t: &Tensor,
    img_s: &Tensor,
    params: &LossParams,
) -> LossOutput {
    let pose = pose(0.2);
    let dense = full(2.0);
    let mask = full(1.0);
    let scale = Tensor::ones((1, 1, 1, 1), DType::F64, &Device::Cpu).unwrap();
    let b = PairBatch {
        image_t: img_t,
        image_s: img_s,
        depth_t,
        depth_s,
        pose_s_from_t: &pose,
        dense: &dense,
        mask: &mask,
        scale: &scale,
    };
    self_supervised_loss(&grid(), &b, params).unwrap()
}

/// The true depth gives a lower loss (all terms) than a wrong one.
#[test]
fn true_depth_minimises_the_loss() {
    let (img_s, img_t) = (render(0.0, 2.0), render(0.2, 2.0));
    let good = batch_loss(&full(2.0), &full(2.0), &img_t, &img_s);
    let bad = batch_loss(&full(2.6), &full(2.0), &img_t, &img_s);
    let g = good.total.to_scalar::<f64>().unwrap();
    let b = bad.total.to_scalar::<f64>().unwrap();
    assert!(good.photometric < bad.photometric, "{good:?} {bad:?}");
    assert!(good.depth < 1e-9 && bad.depth > 0.1, "{good:?} {bad:?}");
    assert!(g < b, "{g} {b}");
}

/// Gradients of the total loss w.r.t. the target depth match central finite differences.
/// W_s is detached by design, so the check runs with the weighting off (W_s = 1): every other
/// path (warp, bilinear weights, SSIM, L_g, L_s, L_d) is exercised.
#[test]
fn gradient_matches_finite_differences() {
    let (img_s, img_t) = (render(0.0, 2.0), render(0.2, 2.0));
    let mut d0 = Vec::with_capacity(H * W);
    for i in 0..H * W {
        d0.push(2.0 + 0.3 * ((i as f64 * 0.77).sin()));
    }
    let var = Var::from_vec(d0.clone(), (1, 1, H, W), &Device::Cpu).unwrap();
    let depth_s = full(2.1);
    let params = LossParams {
        use_weight: false,
        ..Default::default()
    };
    let out = batch_loss_with(var.as_tensor(), &depth_s, &img_t, &img_s, &params);
    let grads = out.total.backward().unwrap();
    let g: Vec<f64> = grads
        .get(var.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let eval = |d: &[f64]| {
        let t = Tensor::from_vec(d.to_vec(), (1, 1, H, W), &Device::Cpu).unwrap();
        batch_loss_with(&t, &depth_s, &img_t, &img_s, &params)
            .total
            .to_scalar::<f64>()
            .unwrap()
    };
    let h = 1e-6;
    let mut checked = 0;
    for i in [13usize, 26, 40, 53, 61, 75, 88, 94] {
        let (mut p, mut m) = (d0.clone(), d0.clone());
        p[i] += h;
        m[i] -= h;
        let fd = (eval(&p) - eval(&m)) / (2.0 * h);
        let tol = 1e-4 * fd.abs().max(g[i].abs()).max(1e-3);
        assert!(
            (fd - g[i]).abs() < tol,
            "pixel {i}: fd {fd} vs autograd {}",
            g[i]
        );
        checked += (g[i].abs() > 1e-6) as usize;
    }
    assert!(
        checked >= 6,
        "gradients should be non-zero at most checked pixels"
    );
}

#[test]
fn median_scale_aligns_and_falls_back() {
    let depth = Tensor::from_vec(
        vec![1.0f64, 2.0, 3.0, 4.0, 1.0, 1.0, 1.0, 1.0],
        (2, 1, 2, 2),
        &Device::Cpu,
    )
    .unwrap();
    let dense = Tensor::from_vec(
        vec![0.0f64, 4.0, 6.0, 8.0, 0.0, 0.0, 0.0, 0.0],
        (2, 1, 2, 2),
        &Device::Cpu,
    )
    .unwrap();
    let s: Vec<f64> = median_scale(&depth, &dense, &[1.0, 0.5])
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(s, vec![2.0, 0.5]);
}

/// Timing of the loss alone (forward + backward) at the service's size: B = 4, 224×224.
/// `cargo test --release -p sol-adapt loss_timing -- --ignored --nocapture`
#[test]
#[ignore]
fn loss_timing() {
    let (b, h, w) = (4usize, 224usize, 224usize);
    let dev = Device::Cpu;
    let g = PixelGrid::new([200.0, 200.0, 112.0, 112.0], w, h, DType::F32, &dev).unwrap();
    let img_t = Tensor::rand(0f32, 1f32, (b, 3, h, w), &dev).unwrap();
    let img_s = Tensor::rand(0f32, 1f32, (b, 3, h, w), &dev).unwrap();
    let dt = Var::from_tensor(&Tensor::rand(1.5f32, 2.5f32, (b, 1, h, w), &dev).unwrap()).unwrap();
    let ds = Var::from_tensor(&Tensor::rand(1.5f32, 2.5f32, (b, 1, h, w), &dev).unwrap()).unwrap();
    let p: Vec<f32> = (0..b)
        .flat_map(|_| [1.0, 0.0, 0.0, 0.05, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.01])
        .collect();
    let pose = Tensor::from_vec(p, (b, 3, 4), &dev).unwrap();
    let dense = Tensor::rand(0f32, 3f32, (b, 1, h, w), &dev).unwrap();
    let mask = Tensor::ones((b, 1, h, w), DType::F32, &dev).unwrap();
    let scale = Tensor::ones((b, 1, 1, 1), DType::F32, &dev).unwrap();
    for _ in 0..3 {
        let t0 = std::time::Instant::now();
        let batch = PairBatch {
            image_t: &img_t,
            image_s: &img_s,
            depth_t: dt.as_tensor(),
            depth_s: ds.as_tensor(),
            pose_s_from_t: &pose,
            dense: &dense,
            mask: &mask,
            scale: &scale,
        };
        let out = self_supervised_loss(&g, &batch, &LossParams::default()).unwrap();
        let t1 = std::time::Instant::now();
        let grads = out.total.backward().unwrap();
        let t2 = std::time::Instant::now();
        assert!(grads.get(dt.as_tensor()).is_some());
        eprintln!(
            "loss forward {:.0} ms, backward {:.0} ms",
            (t1 - t0).as_secs_f64() * 1e3,
            (t2 - t1).as_secs_f64() * 1e3
        );
    }
}

/// The fused kernels give the composed reference's loss terms and gradients (w.r.t. both
/// depths) on a textured scene with out-of-view pixels, with and without the W_s weight.
#[test]
fn fused_loss_matches_the_reference() {
    let (img_s, img_t) = (render(0.0, 2.0), render(0.35, 2.0));
    let dt: Vec<f64> = (0..H * W)
        .map(|i| 2.0 + 0.4 * (i as f64 * 0.77).sin())
        .collect();
    let ds: Vec<f64> = (0..H * W)
        .map(|i| 2.1 + 0.3 * (i as f64 * 0.31).cos())
        .collect();
    let dense: Vec<f64> = (0..H * W)
        .map(|i| {
            if i % 3 == 0 {
                1.9 + 0.01 * i as f64
            } else {
                0.0
            }
        })
        .collect();
    let mask: Vec<f64> = (0..H * W).map(|i| (i % 7 != 0) as u8 as f64).collect();
    let t = |v: &[f64]| Tensor::from_vec(v.to_vec(), (1, 1, H, W), &Device::Cpu).unwrap();
    let (dense, mask) = (t(&dense), t(&mask));
    let scale = Tensor::full(1.1f64, (1, 1, 1, 1), &Device::Cpu).unwrap();
    let pose = Tensor::from_vec(
        vec![
            0.999, -0.02, 0.03, 0.35, 0.02, 0.999, 0.01, -0.05, -0.03, -0.01, 0.999, 0.1,
        ],
        (1, 3, 4),
        &Device::Cpu,
    )
    .unwrap();
    for use_weight in [true, false] {
        let params = LossParams {
            use_weight,
            ..Default::default()
        };
        let run = |fused: bool| {
            let vt = Var::from_vec(dt.clone(), (1, 1, H, W), &Device::Cpu).unwrap();
            let vs = Var::from_vec(ds.clone(), (1, 1, H, W), &Device::Cpu).unwrap();
            let b = PairBatch {
                image_t: &img_t,
                image_s: &img_s,
                depth_t: vt.as_tensor(),
                depth_s: vs.as_tensor(),
                pose_s_from_t: &pose,
                dense: &dense,
                mask: &mask,
                scale: &scale,
            };
            let out = if fused {
                self_supervised_loss(&grid(), &b, &params).unwrap()
            } else {
                self_supervised_loss_reference(&grid(), &b, &params).unwrap()
            };
            let grads = out.total.backward().unwrap();
            let g = |v: &Var| -> Vec<f64> {
                grads
                    .get(v.as_tensor())
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1()
                    .unwrap()
            };
            (
                out.total.to_scalar::<f64>().unwrap(),
                out.photometric,
                g(&vt),
                g(&vs),
            )
        };
        let (fused, reference) = (run(true), run(false));
        assert!(
            (fused.0 - reference.0).abs() < 1e-9,
            "{} {}",
            fused.0,
            reference.0
        );
        assert!((fused.1 - reference.1).abs() < 1e-9);
        for (a, b) in fused
            .2
            .iter()
            .zip(&reference.2)
            .chain(fused.3.iter().zip(&reference.3))
        {
            assert!((a - b).abs() < 1e-7 * b.abs().max(1e-2), "grad {a} vs {b}");
        }
        assert!(fused.2.iter().filter(|g| g.abs() > 1e-6).count() > H * W / 2);
        assert!(fused.3.iter().filter(|g| g.abs() > 1e-6).count() > H * W / 4);
    }
}

/// The f32 photometric kernels (separable window sums, every learning step) against the op's
/// f64 path (per-pixel windows, checked against the composed reference above): per-pixel error
/// and the gradient to the warped image, on textured 224×224-like content with a shifted,
/// noisy copy, clamped pixels (|x − y| ≥ 1 impossible here, flat windows present) included.
#[test]
fn photometric_f32_kernels_match_the_f64_path() {
    let (b, c, h, w) = (2usize, 3usize, 37usize, 53usize);
    let n = b * c * h * w;
    let tex = |i: usize, shift: f64| {
        let x = (i % w) as f64 + shift;
        let y = ((i / w) % h) as f64;
        let ch = (i / (w * h)) as f64;
        let flat = if (i % w) < 6 { 0.0 } else { 1.0 };
        0.5 + flat * 0.35 * (0.31 * x + ch).sin() * (0.23 * y - 0.4 * ch).cos()
    };
    let xv: Vec<f64> = (0..n).map(|i| tex(i, 0.0)).collect();
    let yv: Vec<f64> = (0..n)
        .map(|i| (tex(i, 0.6) + 0.02 * ((i * 7919 % 101) as f64 / 101.0 - 0.5)).clamp(0.0, 1.0))
        .collect();
    let gv: Vec<f64> = (0..b * h * w)
        .map(|i| {
            if i % 11 == 0 {
                0.0
            } else {
                1.0 + 0.5 * (i as f64 * 0.1).sin()
            }
        })
        .collect();
    let run = |dtype: DType| -> (Vec<f64>, Vec<f64>) {
        let t = |v: &[f64], ch: usize| {
            Tensor::from_vec(v.to_vec(), (b, ch, h, w), &Device::Cpu)
                .unwrap()
                .to_dtype(dtype)
                .unwrap()
        };
        let (x, y) = (t(&xv, c), Var::from_tensor(&t(&yv, c)).unwrap());
        let out = fused::photometric_fused(&x, y.as_tensor(), 0.85).unwrap();
        let total = out.mul(&t(&gv, 1)).unwrap().sum_all().unwrap();
        let grads = total.backward().unwrap();
        let f64s = |t: &Tensor| -> Vec<f64> {
            t.to_dtype(DType::F64)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap()
        };
        (f64s(&out), f64s(grads.get(y.as_tensor()).unwrap()))
    };
    let ((o32, g32), (o64, g64)) = (run(DType::F32), run(DType::F64));
    let max_abs = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(u, v)| (u - v).abs())
            .fold(0.0, f64::max)
    };
    let out_err = max_abs(&o32, &o64);
    let g_scale = g64.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let g_err = max_abs(&g32, &g64);
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let diff: Vec<f64> = g32.iter().zip(&g64).map(|(u, v)| u - v).collect();
    eprintln!(
        "photometric f32 vs f64: output max abs {out_err:.2e}, gradient max abs {g_err:.2e} \
         of max {g_scale:.2e}, relative L2 {:.2e}",
        norm(&diff) / norm(&g64)
    );
    assert!(out_err < 1e-5, "output {out_err}");
    assert!(g_err < 1e-4 * g_scale, "gradient {g_err} of {g_scale}");
    assert!(norm(&diff) < 1e-5 * norm(&g64));
    assert!(g64.iter().filter(|v| v.abs() > 1e-3 * g_scale).count() > n / 2);
}
