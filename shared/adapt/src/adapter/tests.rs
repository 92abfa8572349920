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
    assert!(last.total < 0.5 * first.total, "{first:?} -> {last:?}");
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
