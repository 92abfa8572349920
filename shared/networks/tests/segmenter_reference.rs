//! The DeepLab segmenters reproduce the float graph's class ids on ≥ 99.5 % of pixels.

mod common;

use candle_core::Tensor;
use sol_config::depth::{SegmenterConfig, SegmenterKind};
use sol_networks::{ImageRef, PixelLayout, Segmenter};

fn agreement(kind: SegmenterKind) -> f64 {
    agreement_at(kind, NETWORK_SIZE)
}

/// The input size the DeepLab graphs (and so their reference outputs) were made for.
const NETWORK_SIZE: [u32; 2] = [513, 513];

/// The worst share of pixels whose class agrees with the float graph's, over the reference
/// images, with the network input at `input_size`.
fn agreement_at(kind: SegmenterKind, input_size: [u32; 2]) -> f64 {
    let cfg = SegmenterConfig {
        kind,
        input_size,
        ..Default::default()
    };
    let mut seg = Segmenter::load(&common::models(), &cfg, 2).unwrap();
    let refs = common::references(kind.model_dir());
    assert!(!refs.is_empty());
    let mut worst = 1.0f64;
    for (png, npy) in refs {
        let (w, h, rgb) = common::read_rgb(&png);
        let out = seg
            .segment(&ImageRef::packed(w, h, PixelLayout::Rgb8, &rgb))
            .unwrap();
        let want: Vec<u8> = Tensor::read_npy(&npy)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(want.len(), out.classes.len());
        let same = out
            .classes
            .iter()
            .zip(&want)
            .filter(|(a, b)| a == b)
            .count();
        let frac = same as f64 / want.len() as f64;
        eprintln!(
            "{kind:?} {}: {:.4} % pixels agree, {} instances",
            png.display(),
            100.0 * frac,
            out.instances.len()
        );
        assert!(out.confidence.iter().all(|&c| c > 0.0 && c <= 1.0));
        worst = worst.min(frac);
    }
    worst
}

#[test]
fn pascal_deeplab_matches_reference() {
    let a = agreement(SegmenterKind::Pascal);
    assert!(a >= 0.995, "agreement {a}");
}

#[test]
fn cityscapes_deeplab_matches_reference() {
    let a = agreement(SegmenterKind::Cityscapes);
    assert!(a >= 0.995, "agreement {a}");
}

/// A smaller input (`depth.segmenter.input_size`) runs the same layers at another size: labels
/// still come out at the image resolution and mostly agree with the graph at 513 (the bound is
/// loose; `seg_resolution` measures the agreement on datasets). A plan that kept 513-sized
/// assumptions would fail the input check or produce garbage labels here.
#[test]
fn a_smaller_input_size_keeps_most_labels() {
    let a = agreement_at(SegmenterKind::Pascal, [385, 321]);
    assert!((0.8..1.0).contains(&a), "agreement at 385 x 321: {a}");
}
