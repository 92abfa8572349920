//! Runs FastDepth (no adaptation) over a dataset folder and writes one 16-bit depth PNG per
//! frame (metres × 5000, named by the dataset timestamp, at the image resolution) into
//! `OUT/depth/`, the prediction format of `sol eval depth`.
//!
//! `--refiners` loads refiners checkpointed by a run (`<out>/refiners.safetensors`) to measure
//! an adapted network; `--gray` feeds greyscale (as on KITTI odometry); `--pred-scale` sets the
//! PNG value per metre (outdoor depth needs e.g. 256; 5000 ends at 13.1 m).

use anyhow::{Context, Result};
use clap::Parser;
use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions, OutputFormat};
use sol_networks::preprocess::upsample_map;
use sol_networks::{DepthMap, DepthNet, ImageRef, PixelLayout};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Dataset folder (TUM / KITTI / image folder).
    #[arg(long)]
    dataset: PathBuf,
    /// Output folder; PNGs go to `OUT/depth/`.
    #[arg(long)]
    out: PathBuf,
    /// Models folder (default `$SOL_SHARED/models` or `../shared/models`).
    #[arg(long)]
    models_dir: Option<PathBuf>,
    /// Depth model folder name.
    #[arg(long, default_value = "fastdepth-nyu-224")]
    model: String,
    /// Kernel threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Only evaluate existing predictions in `OUT/depth/` (skip inference).
    #[arg(long)]
    eval_only: bool,
    /// Stop after this many frames (0 = all).
    #[arg(long, default_value_t = 0)]
    max_frames: usize,
    /// Refiners checkpointed by a run (`<out>/refiners.safetensors`); default: the frozen
    /// network. The refiner shape (rank, α) is the `[depth.refiner]` default.
    #[arg(long)]
    refiners: Option<PathBuf>,
    /// Feed the network greyscale frames (replicated to RGB), as the KITTI odometry runs do.
    #[arg(long)]
    gray: bool,
    /// Prediction PNG value per metre.
    #[arg(long, default_value_t = sol_datasets::PRED_DEPTH_SCALE)]
    pred_scale: f64,
    /// Skip the built-in evaluation (7-Scenes settings); use `sol eval depth` instead.
    #[arg(long)]
    no_eval: bool,
}

fn main() -> Result<()> {
    let a = Args::parse();
    let models = a
        .models_dir
        .clone()
        .unwrap_or_else(|| sol_config::default_shared_dir().join("models"));
    let dir = a.out.join("depth");
    if !a.eval_only {
        predict(&a, &models, &dir)?;
    }
    if a.no_eval {
        return Ok(());
    }
    // Same evaluation as `sol eval depth` (median scaling, 0.1–10 m).
    let opts = sol_metrics::depth::DepthOptions::default();
    let report = sol_metrics::depth_eval::evaluate_depth_dir(&a.dataset, &dir, &opts)?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

fn predict(a: &Args, models: &std::path::Path, dir: &std::path::Path) -> Result<()> {
    let mut net = match &a.refiners {
        None => DepthNet::load_dir(&models.join(&a.model), None, a.threads)?,
        Some(path) => {
            let r = sol_config::depth::RefinerConfig::default();
            let init = sol_networks::RefinerInit {
                rank: r.rank,
                alpha: r.alpha,
                seed: r.seed,
                scale_shift_gain: r.scale_shift_gain,
            };
            let net = DepthNet::load_dir(&models.join(&a.model), Some(init), a.threads)?;
            net.load_refiners(path)
                .with_context(|| format!("loading {}", path.display()))?;
            net
        }
    };
    let opts = OpenOptions {
        format: if a.gray {
            OutputFormat::Gray8
        } else {
            OutputFormat::Rgb8
        },
        ..Default::default()
    };
    let mut src =
        open_dataset(&a.dataset, &opts).with_context(|| format!("open {}", a.dataset.display()))?;
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let (mut frame, mut depth, mut full, mut scratch) = (
        Frame::default(),
        DepthMap::default(),
        Vec::new(),
        Vec::new(),
    );
    let (mut n, mut skipped, t0) = (0usize, 0usize, Instant::now());
    loop {
        match src.read_next(&mut frame) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) if e.is_frame_error() => {
                skipped += 1;
                eprintln!("skipping frame: {e}");
                continue;
            }
            Err(e) => return Err(e.into()),
        }
        let layout = match frame.format {
            sol_datasets::PixelFormat::Rgb8 => PixelLayout::Rgb8,
            sol_datasets::PixelFormat::Gray8 => PixelLayout::Gray8,
        };
        let img = ImageRef {
            width: frame.width as usize,
            height: frame.height as usize,
            stride: frame.stride(),
            layout,
            data: &frame.pixels,
        };
        net.predict_into(&img, &mut depth)?;
        upsample_map(
            &depth.data,
            (depth.width, depth.height),
            (img.width, img.height),
            &mut full,
        );
        let path = sol_datasets::depth_png_path(dir, frame.timestamp);
        sol_datasets::write_depth_png(
            &path,
            frame.width,
            frame.height,
            &full,
            a.pred_scale,
            &mut scratch,
        )?;
        n += 1;
        if a.max_frames > 0 && n >= a.max_frames {
            break;
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "wrote {n} depth maps to {} ({skipped} frames skipped) in {secs:.1} s ({:.1} ms/frame)",
        dir.display(),
        1e3 * secs / n.max(1) as f64
    );
    Ok(())
}
