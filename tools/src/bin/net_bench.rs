//! Network speed benchmark: FastDepth / DeepLab inference and one refiner training step.
//!
//! Prints `SOL <name> threads=<n> median_ms=<m> min_ms=<m> cpu_median_ms=<m> runs=<r>` per
//! model; see `tools/net_bench.sh` for the side-by-side comparison with the TFLite peer.
//! `<name>` times the network on an already normalised input, as the peer times `invoke()` on
//! an input tensor set beforehand; `<name>_with_preprocess` adds the per-frame u8 image resize
//! and normalisation (the full `predict` / `segment` call).

use anyhow::{Context, Result};
use candle_core::{Device, Tensor, Var};
use clap::Parser;
use sol_config::depth::{SegmenterConfig, SegmenterKind};
use sol_networks::{
    Adam, AdamParams, DepthMap, DepthNet, ImageRef, PixelLayout, RefinerInit, Segmentation,
    Segmenter,
};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Models folder (default `$SOL_SHARED/models` or `../shared/models`).
    #[arg(long)]
    models_dir: Option<PathBuf>,
    /// Kernel threads for inference.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Timed runs per model (after 3 warm-up runs).
    #[arg(long, default_value_t = 20)]
    runs: usize,
    /// Comma-separated: fastdepth, pascal, cityscapes, train.
    #[arg(long, default_value = "fastdepth,pascal,cityscapes,train")]
    models: String,
    /// Threads of the training step.
    #[arg(long, default_value_t = 2)]
    train_threads: usize,
    /// Batch size of the training step.
    #[arg(long, default_value_t = 4)]
    batch: usize,
    /// Refiner rank of the training step.
    #[arg(long, default_value_t = 8)]
    rank: usize,
}

/// CPU time of the whole process (all threads), in milliseconds.
fn process_cpu_ms() -> f64 {
    sol_trace::clock::process_cpu_ns() as f64 * 1e-6
}

/// Wall and process-CPU time per run: (median wall, min wall, median CPU).
fn time_runs(runs: usize, mut f: impl FnMut() -> Result<()>) -> Result<(f64, f64, f64)> {
    for _ in 0..3 {
        f()?;
    }
    let mut t = Vec::with_capacity(runs);
    let mut c = Vec::with_capacity(runs);
    for _ in 0..runs {
        let (t0, c0) = (Instant::now(), process_cpu_ms());
        f()?;
        c.push(process_cpu_ms() - c0);
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(|a, b| a.total_cmp(b));
    c.sort_by(|a, b| a.total_cmp(b));
    Ok((t[t.len() / 2], t[0], c[c.len() / 2]))
}

fn report(name: &str, threads: usize, runs: usize, (med, min, cpu): (f64, f64, f64)) {
    println!("SOL {name} threads={threads} median_ms={med:.2} min_ms={min:.2} cpu_median_ms={cpu:.2} runs={runs}");
}

fn main() -> Result<()> {
    // The allocator settings of the depth service, whose learner this times.
    sol_runtime::alloc::retain_freed_memory();
    let a = Args::parse();
    let models = a
        .models_dir
        .clone()
        .unwrap_or_else(|| sol_config::default_shared_dir().join("models"));
    let noise = |n: usize| -> Vec<u8> {
        (0..n)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect()
    };
    for name in a.models.split(',') {
        match name {
            "fastdepth" => {
                let mut net =
                    DepthNet::load_dir(&models.join("fastdepth-nyu-224"), None, a.threads)?;
                let px = noise(224 * 224 * 3);
                let img = ImageRef::packed(224, 224, PixelLayout::Rgb8, &px);
                let mut out = DepthMap::default();
                net.predict_into(&img, &mut out)?;
                // The network alone on a prepared input: what the peer times (its invoke() on
                // an input tensor set beforehand).
                let x = net.last_input().to_vec();
                let r = time_runs(a.runs, || Ok(net.predict_normalized_into(&x, &mut out)?))?;
                report(name, a.threads, a.runs, r);
                // The whole per-frame call, including the u8 image resize + normalisation.
                let r = time_runs(a.runs, || Ok(net.predict_into(&img, &mut out)?))?;
                report(&format!("{name}_with_preprocess"), a.threads, a.runs, r);
            }
            "pascal" | "cityscapes" => {
                let kind = if name == "pascal" {
                    SegmenterKind::Pascal
                } else {
                    SegmenterKind::Cityscapes
                };
                // The graph's own size, as the TFLite peer runs it.
                let cfg = SegmenterConfig {
                    kind,
                    input_size: [513, 513],
                    ..Default::default()
                };
                let mut seg = Segmenter::load(&models, &cfg, a.threads)?;
                let px = noise(513 * 513 * 3);
                let img = ImageRef::packed(513, 513, PixelLayout::Rgb8, &px);
                let mut out = Segmentation::default();
                seg.segment_into(&img, &mut out)?;
                // What the peer's graph computes on a prepared input: network, bilinear
                // resize to 513×513 and arg-max (plus the confidence).
                let x = seg.last_input().to_vec();
                let r = time_runs(a.runs, || {
                    Ok(seg.classify_normalized_into(&x, (513, 513), &mut out)?)
                })?;
                report(name, a.threads, a.runs, r);
                // The whole per-frame call: image resize + normalisation, network, instances.
                let r = time_runs(a.runs, || Ok(seg.segment_into(&img, &mut out)?))?;
                report(&format!("{name}_with_preprocess"), a.threads, a.runs, r);
            }
            "train" => {
                let init = RefinerInit {
                    rank: a.rank,
                    alpha: a.rank as f64,
                    seed: 0,
                    scale_shift_gain: 1.0,
                };
                let net = DepthNet::load_dir(
                    &models.join("fastdepth-nyu-224"),
                    Some(init),
                    a.train_threads,
                )?;
                let mut adam = Adam::new(net.named_refiner_vars(), AdamParams::default())?;
                let x = Tensor::rand(0f32, 1f32, (a.batch, 3, 224, 224), &Device::Cpu)?;
                let target = Tensor::rand(0.5f32, 4f32, (a.batch, 1, 224, 224), &Device::Cpu)?;
                // As the learner runs it: the network's taped forward and own backward pass
                // (candle's backward for the loss only).
                let r = time_runs(a.runs, || {
                    let (y, tape) = net.forward_taped(&x)?;
                    let y = Var::from_tensor(&y)?;
                    let loss = (y.as_tensor() - &target)?.abs()?.mean_all()?;
                    let mut grads = net.install(|| loss.backward()).context("backward")?;
                    let g = grads.remove(y.as_tensor()).context("no depth gradient")?;
                    net.backward_taped(tape, &g, &mut grads)?;
                    adam.step(&grads)?;
                    Ok(())
                })?;
                report(
                    &format!("train_step_b{}_r{}", a.batch, a.rank),
                    a.train_threads,
                    a.runs,
                    r,
                );
            }
            other => anyhow::bail!("unknown model {other}"),
        }
    }
    Ok(())
}
