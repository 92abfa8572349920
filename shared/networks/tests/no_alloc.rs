//! The per-frame inference paths allocate nothing once warm (a counting global allocator).

mod common;

use sol_networks::{DepthMap, DepthNet, ImageRef, PixelLayout, RefinerInit, Segmentation};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;
static COUNT: AtomicUsize = AtomicUsize::new(0);
static ON: AtomicBool = AtomicBool::new(false);

// SAFETY: forwards to the system allocator; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Allocations made by `f` (the only test in this binary, so no other thread allocates).
fn allocations(mut f: impl FnMut()) -> usize {
    COUNT.store(0, Ordering::SeqCst);
    ON.store(true, Ordering::SeqCst);
    f();
    ON.store(false, Ordering::SeqCst);
    COUNT.load(Ordering::SeqCst)
}

/// Allocations of one warm call of each raw kernel (depthwise, direct dense conv, GEMM with
/// epilogue, fused resize + add, resize + arg-max).
fn kernel_allocations() -> [usize; 5] {
    use sol_networks::kernels::{
        activation::Activation, depthwise, pointwise, resize, Pad2d, Window,
    };
    let win = Window {
        kh: 3,
        kw: 3,
        stride: 2,
        dilation: 1,
        pad: Pad2d {
            top: 0,
            bottom: 1,
            left: 0,
            right: 1,
        },
    };
    let s = depthwise::DwShape {
        planes: 8,
        channels: 8,
        h: 40,
        w: 40,
        win,
    };
    let x = vec![0.5f32; 8 * 40 * 40];
    let wt = vec![0.1f32; 8 * 9 * 8];
    let b = vec![0.0f32; 64];
    let mut o = vec![0.0f32; 64 * 40 * 40];
    let mut dw = || depthwise::forward(&s, &x, &wt, &b, Activation::Relu6, &mut o);
    dw();
    let n_dw = allocations(dw);
    let mut o = vec![0.0f32; 64 * 40 * 40];
    let mut dense = || {
        depthwise::dense_small_forward(3, 8, (40, 40), win, &x, &wt, &b, Activation::Relu, &mut o);
    };
    dense();
    let n_dense = allocations(dense);
    let mut o = vec![0.0f32; 64 * 40 * 40];
    let mut gemm = || {
        pointwise::conv_gemm(8, 8, 1600, &wt, &x, &b, Activation::None, None, &mut o);
    };
    gemm();
    let n_gemm = allocations(gemm);
    let mut o = vec![0.0f32; 8 * 80 * 80];
    let skip = vec![1.0f32; 8 * 80 * 80];
    let n_up = allocations(|| resize::nearest_add(8, (40, 40), (80, 80), &x, Some(&skip), &mut o));
    let ys = resize::bilinear_taps(40, 90, true);
    let xs = resize::bilinear_taps(40, 70, true);
    let (mut cl, mut cf) = (vec![0u8; 90 * 70], vec![0.0f32; 90 * 70]);
    let mut scratch = resize::ArgmaxScratch::default();
    let mut am =
        || resize::upsample_argmax_with(&x, 8, (40, 40), &ys, &xs, &mut cl, &mut cf, &mut scratch);
    am();
    let n_am = allocations(am);
    [n_dw, n_dense, n_gemm, n_up, n_am]
}

#[test]
fn warm_inference_does_not_allocate() {
    // Our kernels allocate nothing once warm; the `gemm` crate allocates its packing buffers
    // on every call (a small, bounded number per GEMM), which the per-frame bounds allow for.
    // In a one-thread pool like the networks' default (rayon's work queues of a wider pool
    // may grow while stealing).
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let [dw, dense, gemm, up, am] = pool.install(kernel_allocations);
    assert_eq!([dw, dense, up, am], [0; 4], "kernels allocated");
    assert!(gemm <= 2, "one GEMM allocated {gemm} times");
    let models = common::models();
    let (png, _) = &common::references("fastdepth-nyu-224")[0];
    let (w, h, rgb) = common::read_rgb(png);
    let img = ImageRef::packed(w, h, PixelLayout::Rgb8, &rgb);
    let init = RefinerInit {
        rank: 8,
        alpha: 8.0,
        seed: 1,
        scale_shift_gain: 1.0,
    };
    for refiners in [None, Some(init)] {
        let mut net = DepthNet::load_dir(&models.join("fastdepth-nyu-224"), refiners, 1).unwrap();
        let mut out = DepthMap::default();
        for _ in 0..2 {
            net.predict_into(&img, &mut out).unwrap();
        }
        let gemms = net
            .refined_layers()
            .iter()
            .filter(|l| l.conv.kind == sol_networks::layers::ConvKind::Pointwise)
            .count();
        let n = allocations(|| {
            for _ in 0..3 {
                net.predict_into(&img, &mut out).unwrap();
            }
        });
        eprintln!("FastDepth: {n} allocations in 3 frames, {gemms} GEMMs per frame");
        // A layer's GEMM runs in one or a few L2-sized column blocks, each one gemm call.
        assert!(
            n <= 3 * 2 * 2 * gemms,
            "FastDepth predict_into allocated {n} times in 3 frames (refiners {refiners:?})"
        );
    }
    let cfg = sol_config::depth::SegmenterConfig::default();
    let mut seg = sol_networks::Segmenter::load(&models, &cfg, 1).unwrap();
    let mut out = Segmentation::default();
    seg.segment_into(&img, &mut out).unwrap();
    let x = seg.last_input().to_vec();
    for _ in 0..2 {
        seg.classify_normalized_into(&x, (w, h), &mut out).unwrap();
    }
    // Only the gemm crate's per-call packing buffers remain: the same count every frame.
    let n1 = allocations(|| seg.classify_normalized_into(&x, (w, h), &mut out).unwrap());
    let n2 = allocations(|| seg.classify_normalized_into(&x, (w, h), &mut out).unwrap());
    eprintln!("segmenter: {n1} / {n2} allocations in two warm frames");
    assert_eq!(n1, n2, "segmenter allocations vary between frames");
}
