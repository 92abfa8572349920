//! FastDepth reproduces the float graph's reference outputs (max abs error ≤ 1e-3 m).

mod common;

use candle_core::Tensor;
use sol_networks::{DepthNet, ImageRef, PixelLayout, RefinerInit};

fn check(net: &mut DepthNet) -> f32 {
    let refs = common::references("fastdepth-nyu-224");
    assert_eq!(refs.len(), 2, "expected two reference pairs");
    let mut worst = 0.0f32;
    for (png, npy) in refs {
        let (w, h, rgb) = common::read_rgb(&png);
        let img = ImageRef::packed(w, h, PixelLayout::Rgb8, &rgb);
        let depth = net.predict(&img).unwrap();
        let want: Vec<f32> = Tensor::read_npy(&npy)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(want.len(), depth.data.len());
        let err = depth
            .data
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        eprintln!("{}: max abs error {err:.2e} m", png.display());
        assert!(err <= 1e-3, "{}: max abs error {err} m", png.display());
        worst = worst.max(err);
    }
    worst
}

#[test]
fn frozen_fastdepth_matches_reference() {
    let mut net = DepthNet::load_dir(&common::models().join("fastdepth-nyu-224"), None, 2).unwrap();
    check(&mut net);
}

#[test]
fn fresh_refiners_match_reference_bit_for_bit() {
    let dir = common::models().join("fastdepth-nyu-224");
    let mut frozen = DepthNet::load_dir(&dir, None, 2).unwrap();
    let init = RefinerInit {
        rank: 8,
        alpha: 8.0,
        seed: 7,
        scale_shift_gain: 1.0,
    };
    let mut refined = DepthNet::load_dir(&dir, Some(init), 2).unwrap();
    assert!(!refined.refiner_vars().is_empty());
    let (png, _) = &common::references("fastdepth-nyu-224")[0];
    let (w, h, rgb) = common::read_rgb(png);
    let img = ImageRef::packed(w, h, PixelLayout::Rgb8, &rgb);
    let a = frozen.predict(&img).unwrap();
    let b = refined.predict(&img).unwrap();
    assert!(a
        .data
        .iter()
        .zip(&b.data)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    check(&mut refined);
}

#[test]
fn missing_tensor_names_file_and_tensor() {
    let tmp = tempfile::tempdir().unwrap();
    let src = common::models().join("fastdepth-nyu-224");
    std::fs::copy(
        src.join("weights.safetensors"),
        tmp.path().join("weights.safetensors"),
    )
    .unwrap();
    let g = std::fs::read_to_string(src.join("graph.json")).unwrap();
    std::fs::write(
        tmp.path().join("graph.json"),
        g.replace("op005_conv_2d.weight", "op005_conv_2d.wrong"),
    )
    .unwrap();
    let err = DepthNet::load_dir(tmp.path(), None, 1)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("weights.safetensors") && err.contains("op005_conv_2d.wrong"),
        "{err}"
    );
}

/// Deterministic pseudo-random values in `[-1, 1)`.
fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

#[test]
fn folded_inference_matches_autograd_forward_and_refolds_on_swap() {
    // Gain 3: the folded path applies the scale-and-shift parameterisation like the op does.
    for gain in [1.0, 3.0] {
        folded_matches_autograd(gain);
    }
}

fn folded_matches_autograd(gain: f64) {
    let dir = common::models().join("fastdepth-nyu-224");
    let init = RefinerInit {
        rank: 8,
        alpha: 8.0,
        seed: 3,
        scale_shift_gain: gain,
    };
    let mut net = DepthNet::load_dir(&dir, Some(init), 2).unwrap();
    let (png, _) = &common::references("fastdepth-nyu-224")[0];
    let (w, h, rgb) = common::read_rgb(png);
    let img = ImageRef::packed(w, h, PixelLayout::Rgb8, &rgb);
    let frozen = net.predict(&img).unwrap();
    let state0 = net.refiner_state().unwrap();
    // Non-trivial refiners everywhere: B ≠ 0, scale ≠ 1, shift ≠ 0.
    for (i, (name, var)) in net.named_refiner_vars().into_iter().enumerate() {
        let n = var.as_tensor().elem_count();
        let r = noise(n, i as u64);
        let v: Vec<f32> = if name.ends_with(".lora_b") {
            r.iter().map(|x| 0.02 * x).collect()
        } else if name.ends_with(".scale") {
            r.iter().map(|x| 1.0 + 0.05 * x).collect()
        } else if name.ends_with(".shift") {
            r.iter().map(|x| 0.02 * x).collect()
        } else {
            continue;
        };
        var.set(&Tensor::from_vec(v, var.dims(), &candle_core::Device::Cpu).unwrap())
            .unwrap();
    }
    let fast = net.predict(&img).unwrap();
    let x = net.input_tensor(&img).unwrap();
    let slow: Vec<f32> = net
        .forward(&x)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let diff = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max)
    };
    let err = diff(&fast.data, &slow);
    let moved = diff(&fast.data, &frozen.data);
    eprintln!(
        "folded vs autograd: max abs diff {err:.2e} m; refiners moved depth by {moved:.2e} m"
    );
    assert!(
        err <= 1e-5,
        "folded inference differs from autograd by {err} m"
    );
    assert!(moved > 1e-3, "the refiners had no effect ({moved} m)");
    // Swapping the identity refiners back in is picked up by the next inference.
    net.set_refiner_state(&state0).unwrap();
    let back = net.predict(&img).unwrap();
    assert!(back
        .data
        .iter()
        .zip(&frozen.data)
        .all(|(p, q)| p.to_bits() == q.to_bits()));
}
