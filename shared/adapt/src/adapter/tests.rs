use super::*;
use crate::sample::{PairInputs, SampleBuilder, SampleOptions};
use crate::sdd::PixelMatch;
use crate::test_util::{render, Slant, H, W};
use nalgebra::{Isometry3, Point3, Translation3};
use sol_geometry::camera::PinholeCamera;

/// `n` keyframe pairs of the plane Z = 2 seen from cameras `0.15 + 0.02·k` apart, prepared
/// by the sample builder (triangulated matches, SDD, DCE).
fn plane_samples(n: u64) -> Vec<Sample> {
    let cam = PinholeCamera::new(30.0, 30.0, 15.5, 11.5, W as u32, H as u32).unwrap();
    let mut builder = SampleBuilder::new(SampleOptions::default()).unwrap();
    let ones = vec![1f32; H * W];
    (0..n)
        .map(|k| {
            let tx = 0.15 + 0.02 * k as f64;
            // Target camera at x = tx, source at 0: X_t = X_s − tx.
            let t_t_from_s =
                Isometry3::from_parts(Translation3::new(-tx, 0.0, 0.0), Default::default());
            let (rgb_t, rgb_s) = (render(&cam, tx), render(&cam, 0.0));
            let mut matches = Vec::new();
            for y in (2..H).step_by(4) {
                for x in (2..W).step_by(4) {
                    let p = cam.unproject(x as f64, y as f64, 2.0);
                    let q = cam.project(&Point3::new(p.x + tx, p.y, p.z)).unwrap();
                    matches.push(PixelMatch {
                        u_kf: x as f32,
                        v_kf: y as f32,
                        u_nb: q.x as f32,
                        v_nb: q.y as f32,
                    });
                }
            }
            let inputs = PairInputs {
                seq_t: k + 1,
                seq_s: 0,
                camera: &cam,
                rgb_t: &rgb_t,
                rgb_s: &rgb_s,
                depth_t: &ones,
                depth_s: &ones,
                classes_t: None,
                instances_t: None,
                instances_s: None,
                matches: &matches,
                t_t_from_s: &t_t_from_s,
            };
            let s = builder.build(&inputs).unwrap();
            assert!(s.triangulation.accepted > 20, "{:?}", s.triangulation);
            assert!(s.dense.iter().all(|d| (d - 2.0).abs() < 1e-3));
            s
        })
        .collect()
}

/// An adapter over `net` holding `samples`.
fn adapter_with(params: AdapterParams, net: &Slant, samples: &[Sample]) -> Adapter {
    let mut ad = Adapter::new(
        params,
        [30.0, 30.0, 15.5, 11.5],
        W,
        H,
        net.trainable_vars(),
        &Device::Cpu,
    )
    .unwrap();
    for s in samples {
        ad.push(s.clone()).unwrap();
    }
    ad
}

/// A network that predicts a wrong slant learns the true fronto-parallel plane from
/// keyframe pairs prepared by the sample builder (triangulated matches, SDD, DCE).
#[test]
fn learning_loop_corrects_a_wrong_slant() {
    let mut params = AdapterParams {
        lr: 2e-2,
        lr_decay_every: 1000,
        ..Default::default()
    };
    params.buffer_size = 6;
    let net = Slant::new(0.4);
    let mut ad = adapter_with(params, &net, &plane_samples(6));
    let first = ad.step(&net).unwrap().unwrap();
    let mut last = first;
    for _ in 0..80 {
        last = ad.step(&net).unwrap().unwrap();
    }
    assert_eq!(last.step, 81);
    assert_eq!(last.batch, 4);
    assert!(
        last.loss.total < 0.5 * first.loss.total,
        "{first:?} -> {last:?}"
    );
    assert!(net.c1().abs() < 0.1, "slant {}", net.c1());
}

/// A learner restarted from a checkpointed optimiser state continues exactly as one that
/// never stopped; with fresh moments (what a checkpoint without them gives) it does not.
#[test]
fn restored_optimizer_continues_like_an_uninterrupted_learner() {
    let params = AdapterParams {
        lr: 2e-2,
        lr_decay_every: 1000,
        ..Default::default()
    };
    // Buffer = batch: every step sees the same four samples in the same order.
    let samples = plane_samples(params.batch_size as u64);
    let through = Slant::new(0.4);
    let mut ad = adapter_with(params, &through, &samples);
    for _ in 0..8 {
        ad.step(&through).unwrap().unwrap();
    }
    let run_restarted = |restore: bool| {
        let net = Slant::new(0.4);
        let mut first = adapter_with(params, &net, &samples);
        for _ in 0..4 {
            first.step(&net).unwrap().unwrap();
        }
        let state = first.optimizer_state().unwrap();
        drop(first);
        let mut second = adapter_with(params, &net, &samples).resumed_at(4);
        if restore {
            second.restore_optimizer(&state).unwrap();
        }
        for _ in 0..4 {
            second.step(&net).unwrap().unwrap();
        }
        assert_eq!(second.steps(), 8);
        net.c1()
    };
    let (restored, fresh) = (run_restarted(true), run_restarted(false));
    assert_eq!(
        restored.to_bits(),
        through.c1().to_bits(),
        "{restored} vs {}",
        through.c1()
    );
    assert!(
        (fresh - through.c1()).abs() > 1e-4,
        "fresh moments {fresh} vs uninterrupted {}",
        through.c1()
    );
    // A state for other variables is refused and leaves the optimiser as it was.
    let other = Slant::new(0.4);
    let mut bad = adapter_with(params, &other, &samples);
    let mut wrong = bad.optimizer_state().unwrap();
    wrong.moments[0].0 = "another".into();
    assert!(bad.restore_optimizer(&wrong).is_err());
}

#[test]
fn lr_schedule_decays_every_100_steps() {
    let ad = Adapter::new(
        AdapterParams::default(),
        [1.0, 1.0, 0.5, 0.5],
        2,
        2,
        vec![],
        &Device::Cpu,
    )
    .unwrap();
    assert_eq!(ad.lr_at(1), 1e-4);
    assert_eq!(ad.lr_at(100), 1e-4);
    assert!((ad.lr_at(101) - 1e-5).abs() < 1e-18);
    assert!((ad.lr_at(201) - 1e-6).abs() < 1e-19);
}

/// Repeats are found by frame number and pixels: the plane samples share one source image.
#[test]
fn repeated_images_of_a_batch_are_found() {
    let samples = plane_samples(4);
    let refs: Vec<&Sample> = samples.iter().collect();
    let r = Repeats::of(&refs);
    // Four distinct targets, then the one source (seq 0, same pixels) four times.
    assert_eq!(r.first, vec![0, 1, 2, 3, 4]);
    assert_eq!(r.index, vec![0, 1, 2, 3, 4, 4, 4, 4]);
    assert_eq!(r.unique_targets, 4);
    assert!(!r.is_identity());
    // Same frame number, other pixels: not a repeat.
    let mut other = samples[1].clone();
    other.image_s[7] += 0.25;
    let refs = vec![&samples[0], &other];
    assert_eq!(Repeats::of(&refs).first, vec![0, 1, 2, 3]);
    assert!(Repeats::identity(8).is_identity());
}

/// R-DepthNet (FastDepth with refiners, as the depth service trains it) behind
/// `TrainableDepth`; with `taped` its own backward pass, as the depth service runs it, else
/// candle's.
struct RealNet(sol_networks::DepthNet, bool);

impl TrainableDepth for RealNet {
    fn forward_train(&self, images: &Tensor) -> candle_core::Result<Tensor> {
        let n = self.0.normalization();
        let x = images.affine(255.0 * n.scale as f64, -(n.offset as f64) * n.scale as f64)?;
        self.0
            .forward(&x)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }
    fn trainable_vars(&self) -> Vec<Var> {
        self.0.refiner_vars()
    }
    fn in_pool(&self, f: &mut (dyn FnMut() + Send)) {
        self.0.install(f)
    }
    fn forward_taped(
        &self,
        images: &Tensor,
    ) -> candle_core::Result<Option<(Tensor, sol_networks::DepthTape)>> {
        if !self.1 {
            return Ok(None);
        }
        let n = self.0.normalization();
        let x = images.affine(255.0 * n.scale as f64, -(n.offset as f64) * n.scale as f64)?;
        let out = self.0.forward_taped(&x);
        out.map(Some)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }
    fn backward_taped(
        &self,
        tape: sol_networks::DepthTape,
        grad: &Tensor,
        grads: &mut GradStore,
    ) -> candle_core::Result<()> {
        self.0
            .backward_taped(tape, grad, grads)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }
}

/// R-DepthNet with refiners at the defaults, one kernel thread.
fn real_net(taped: bool) -> RealNet {
    real_net_threads(taped, 1)
}

/// R-DepthNet with refiners at the defaults, `threads` kernel threads (≥ 2: the taped pass
/// runs the batch in chunks side by side).
fn real_net_threads(taped: bool, threads: usize) -> RealNet {
    let models = std::env::var_os("SOL_SHARED")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
        })
        .join("models/fastdepth-nyu-224");
    let rc = sol_config::depth::RefinerConfig::default();
    let init = sol_networks::RefinerInit {
        rank: rc.rank,
        alpha: rc.alpha,
        seed: rc.seed,
        scale_shift_gain: rc.scale_shift_gain,
    };
    RealNet(
        sol_networks::DepthNet::load_dir(&models, Some(init), threads).unwrap(),
        taped,
    )
}

/// With two kernel threads the taped pass runs the batch as two chunks side by side: the
/// loss and every refiner gradient agree with the one-pass network's to float rounding (the
/// chunks' gradients are summed instead of accumulated in one kernel), and two runs agree
/// bit for bit. Breaks if a chunk is dropped, misplaced or its gradient not summed.
#[test]
fn chunked_taped_pass_gives_the_one_pass_gradients() {
    let samples = chain_samples();
    let refs: Vec<&Sample> = samples.iter().collect();
    let x = Tensor::rand(0f32, 1f32, (4, 3, 224, 224), &Device::Cpu).unwrap();
    let chunked = real_net_threads(true, 2);
    let (_, tape) = chunked.0.forward_taped(&x).unwrap();
    assert_eq!(tape.chunks(), 2);
    let mut runs = Vec::new();
    for threads in [1, 2, 2] {
        let net = real_net_threads(true, threads);
        let params = AdapterParams {
            source_depth_grad: true,
            ..Default::default()
        };
        let ad = chain_adapter(&net, params);
        let (loss, images, grads) = ad.loss_and_gradients(&net, &refs).unwrap();
        runs.push((loss, images, grad_values(&net, &grads)));
    }
    let (one, two, again) = (&runs[0], &runs[1], &runs[2]);
    assert_eq!(one.0.to_bits(), two.0.to_bits(), "same depth, same loss");
    assert_eq!((one.1, two.1), (5, 5));
    assert_eq!(two.0.to_bits(), again.0.to_bits());
    let mut nonzero = 0;
    for (i, (a, b)) in one.2.iter().zip(&two.2).enumerate() {
        assert_eq!(a.len(), b.len());
        let scale = a.iter().fold(0f32, |m, v| m.max(v.abs()));
        nonzero += usize::from(scale > 0.0);
        for (x, y) in a.iter().zip(b) {
            assert!(
                (x - y).abs() <= 1e-4 * scale + 1e-12,
                "tensor {i}: {x} vs {y} (max |g| {scale})"
            );
        }
    }
    assert!(
        nonzero > one.2.len() / 2,
        "{nonzero} of {} tensors have a gradient",
        one.2.len()
    );
    assert_eq!(two.2, again.2, "a chunked pass is deterministic");
}

/// A learner over `net` holding the chain samples, after one update (so that no refiner is
/// at its identity: B = 0 zeroes dA).
fn chain_learner(net: &RealNet, source_depth_grad: bool) -> Adapter {
    let params = AdapterParams {
        source_depth_grad,
        lr: 1e-3,
        ..Default::default()
    };
    let mut ad = chain_adapter(net, params);
    ad.step(net).unwrap().unwrap();
    ad
}

/// A learner over `net` with `params`, holding the chain samples, before any step.
fn chain_adapter(net: &RealNet, params: AdapterParams) -> Adapter {
    let mut ad = Adapter::new(
        params,
        [112.0, 112.0, 111.5, 111.5],
        224,
        224,
        net.trainable_vars(),
        &Device::Cpu,
    )
    .unwrap();
    for s in chain_samples() {
        ad.push(s).unwrap();
    }
    ad
}

/// Every refiner tensor's gradient as a vector, in the network's order.
fn grad_values(net: &RealNet, grads: &GradStore) -> Vec<Vec<f32>> {
    net.trainable_vars()
        .iter()
        .map(|v| {
            let g = grads
                .get(v.as_tensor())
                .expect("a refiner without gradient");
            g.flatten_all().unwrap().to_vec1().unwrap()
        })
        .collect()
}

/// The network's own backward pass (taped forward, reverse walk over the layers) gives the
/// loss and every refiner gradient exactly as candle's backward through the graph does
/// (float equality, so only the sign of a zero may differ), on R-DepthNet with shared repeats,
/// with and without gradients through the sources' depth.
#[test]
fn taped_backward_gives_candles_gradients_on_r_depthnet() {
    let samples = chain_samples();
    let refs: Vec<&Sample> = samples.iter().collect();
    for source_depth_grad in [true, false] {
        let mut runs = Vec::new();
        for taped in [false, true] {
            let net = real_net(taped);
            let ad = chain_learner(&net, source_depth_grad);
            let (loss, images, grads) = ad.loss_and_gradients(&net, &refs).unwrap();
            runs.push((loss, images, grad_values(&net, &grads)));
        }
        let (graph, taped) = (&runs[0], &runs[1]);
        assert_eq!(
            graph.0.to_bits(),
            taped.0.to_bits(),
            "loss {} vs {}",
            graph.0,
            taped.0
        );
        assert_eq!((graph.1, taped.1), (5, 5));
        assert_eq!(graph.2.len(), taped.2.len());
        for (i, (a, b)) in graph.2.iter().zip(&taped.2).enumerate() {
            assert!(a.iter().any(|v| *v != 0.0), "tensor {i}: zero gradient");
            assert!(
                a == b,
                "tensor {i} (source grad {source_depth_grad}) differs"
            );
        }
    }
}

/// Four pairs of a chain of frames, pair k = (frame k + 1, frame k), at 224×224: 8 images,
/// 5 distinct (every inner frame is one pair's target and the next pair's source).
fn chain_samples() -> Vec<Sample> {
    let (w, h) = (224usize, 224usize);
    let frame = |k: u64| -> Vec<f32> {
        (0..3 * w * h)
            .map(|i| {
                let (c, y, x) = (i / (w * h), (i / w) % h, i % w);
                let s = (0.11 * (x as f32 + 3.0 * k as f32) + c as f32).sin()
                    * (0.07 * y as f32 + 0.3 * k as f32).cos();
                0.5 + 0.4 * s
            })
            .collect()
    };
    (0..4u64)
        .map(|k| Sample {
            seq_t: k + 1,
            seq_s: k,
            image_t: frame(k + 1),
            image_s: frame(k),
            pose_s_from_t: [1.0, 0.0, 0.0, 0.03, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.01],
            dense: (0..w * h)
                .map(|i| if i % 7 == 0 { 2.0 } else { 0.0 })
                .collect(),
            mask: vec![1.0; w * h],
            scale_hint: 1.0,
            triangulation: Default::default(),
            sparse: Vec::new(),
        })
        .collect()
}

/// Sharing the repeated images of a batch gives the loss bit for bit and the refiners'
/// gradients to float rounding (max |Δ| ≤ 1e-4 of the largest gradient of each tensor), with
/// and without gradients through the sources' depth; the network runs on 5 images, not 8.
#[test]
fn shared_repeats_give_the_same_loss_and_gradients_on_r_depthnet() {
    let samples = chain_samples();
    let refs: Vec<&Sample> = samples.iter().collect();
    for taped in [false, true] {
        for source_depth_grad in [true, false] {
            let net = real_net(taped);
            let ad = chain_learner(&net, source_depth_grad);
            let (loss, images, grads) = ad.loss_and_gradients(&net, &refs).unwrap();
            let plain = ad.share_repeated_images(false);
            let (loss0, images0, grads0) = plain.loss_and_gradients(&net, &refs).unwrap();
            assert_eq!(loss.to_bits(), loss0.to_bits(), "{loss} vs {loss0}");
            assert_eq!((images, images0), (5, 8));
            let (g, g0) = (grad_values(&net, &grads), grad_values(&net, &grads0));
            assert_eq!(g.len(), net.trainable_vars().len());
            for (i, (g, g0)) in g.iter().zip(&g0).enumerate() {
                let top = g0.iter().fold(0f32, |m, v| m.max(v.abs()));
                let diff = g
                    .iter()
                    .zip(g0)
                    .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(top > 0.0, "tensor {i}: zero gradient");
                assert!(
                    diff <= 1e-4 * top,
                    "tensor {i} (taped {taped}, source grad {source_depth_grad}): \
                     max diff {diff} of {top}"
                );
            }
        }
    }
}
