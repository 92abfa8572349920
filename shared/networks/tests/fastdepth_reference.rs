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
