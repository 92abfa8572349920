//! Refiner checkpoints round-trip exactly and are refused for another model, rank or gain.

mod common;

use candle_core::{Device, Tensor};
use sol_networks::{Adam, AdamParams, DepthNet, RefinerInit};

fn net(rank: usize, seed: u64) -> DepthNet {
    net_with_gain(rank, seed, 1.0)
}

fn net_with_gain(rank: usize, seed: u64, scale_shift_gain: f64) -> DepthNet {
    let init = RefinerInit {
        rank,
        alpha: 8.0,
        seed,
        scale_shift_gain,
    };
    DepthNet::load_dir(&common::models().join("fastdepth-nyu-224"), Some(init), 2).unwrap()
}

/// A rank-8 network after one real training step on `batch` random images (so that its
/// refiners and Adam moments are non-trivial), the optimiser and the images.
fn trained(batch: usize) -> (DepthNet, Adam, Tensor) {
    let a = net(8, 1);
    let x = Tensor::rand(0f32, 1f32, (batch, 3, 224, 224), &Device::Cpu).unwrap();
    let mut adam = Adam::new(
        a.named_refiner_vars(),
        AdamParams {
            lr: 1e-2,
            ..Default::default()
        },
    )
    .unwrap();
    let loss = a.forward(&x).unwrap().mean_all().unwrap();
    let grads = a.install(|| loss.backward()).unwrap();
    adam.step(&grads).unwrap();
    (a, adam, x)
}

#[test]
fn checkpoint_round_trips_refiners_and_adam_exactly() {
    let (a, adam, x) = trained(2);
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("refiners.safetensors");
    a.save_refiners(&path, Some(&adam.state().unwrap()))
        .unwrap();

    let b = net(8, 2);
    let mut adam_b = Adam::new(b.named_refiner_vars(), AdamParams::default()).unwrap();
    let saved = b.load_refiners(&path).unwrap().expect("moments saved");
    adam_b.restore(&saved).unwrap();
    for ((na, va), (nb, vb)) in a
        .named_refiner_vars()
        .iter()
        .zip(b.named_refiner_vars().iter())
    {
        assert_eq!(na, nb);
        let x: Vec<f32> = va.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let y: Vec<f32> = vb.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        assert!(
            x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()),
            "{na}"
        );
    }
    assert_eq!(adam_b.step_count(), 1);
    assert_eq!(adam_b.lr(), 1e-2);
    for ((_, ma, va), (_, mb, vb)) in adam.moments().zip(adam_b.moments()) {
        let eq = |s: &Tensor, t: &Tensor| {
            let s: Vec<f32> = s.flatten_all().unwrap().to_vec1().unwrap();
            let t: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
            s.iter().zip(&t).all(|(p, q)| p.to_bits() == q.to_bits())
        };
        assert!(eq(ma, mb) && eq(va, vb));
    }
    // Identical outputs after the round trip.
    assert_eq!(common::forward_bits(&a, &x), common::forward_bits(&b, &x));
    // Moments of another refiner layout are refused and leave the optimiser as it was.
    let c = net(4, 3);
    let mut adam_c = Adam::new(c.named_refiner_vars(), AdamParams::default()).unwrap();
    let err = adam_c.restore(&saved).err().unwrap().to_string();
    assert!(err.contains("does not match"), "{err}");
    assert_eq!(adam_c.step_count(), 0);
    // A checkpoint written without an optimiser holds none.
    a.save_refiners(&path, None).unwrap();
    assert!(net(8, 4).load_refiners(&path).unwrap().is_none());

    let err = net(4, 1).load_refiners(&path).err().unwrap().to_string();
    assert!(err.contains("rank"), "{err}");
    // Stored scale-and-shift values mean something else under another gain.
    let err = net_with_gain(8, 1, 4.0)
        .load_refiners(&path)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("gain"), "{err}");
    let mut state = a.refiner_state().unwrap();
    state.fingerprint ^= 1;
    let err = b.set_refiner_state(&state).err().unwrap().to_string();
    assert!(err.contains("base model"), "{err}");
}

/// A learner's refiner update reaches another process's network exactly: the receiving
/// network then predicts bit for bit what the sender's does, and a network of another rank
/// refuses it. The byte count is the one `sol_networks::update` documents.
#[test]
fn fastdepth_update_round_trips_exactly() {
    let (a, _, x) = trained(1);
    let update = sol_networks::RefinerUpdate {
        step: 1,
        state: a.refiner_state().unwrap(),
    };
    let bytes = sol_networks::encode_update(&update).unwrap();
    let values: usize = update
        .state
        .tensors
        .iter()
        .map(|(_, t)| 4 * t.elem_count())
        .sum();
    assert_eq!(
        (update.state.tensors.len(), values, bytes.len()),
        (76, 309_504, 318_336)
    );
    let back = sol_networks::decode_update(&bytes).unwrap();
    assert_eq!(back.step, 1);
    let b = net(8, 2);
    b.set_refiner_state(&back.state).unwrap();
    assert_eq!(common::forward_bits(&a, &x), common::forward_bits(&b, &x));
    let err = net(4, 1)
        .set_refiner_state(&back.state)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("rank") || err.contains("tensor"), "{err}");
}
