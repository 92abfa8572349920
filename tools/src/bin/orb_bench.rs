//! ORB extraction speed on one core: decodes N frames of a TUM-layout folder to grey (OpenCV's
//! BT.601 weights), warms the extractor up, then times `OrbExtractor::extract` over several
//! passes and prints one JSON line (`median_ms`, `p90_ms` wall; `cpu_median_ms`, `cpu_p90_ms`
//! the thread's CPU time, load-independent; feature counts).
//!
//! `--dump-gray FILE` also writes the grey frames (`u32 n, w, h` little-endian, then pixels) so
//! the OpenCV peer (`tools/peers/opencv_orb.py`) times exactly the same input; `tools/orb_bench.sh`
//! runs both.

use anyhow::{bail, Context, Result};
use clap::Parser;
use sol_datasets::{Decoder, OutputFormat};
use sol_slam::features::{rgb_to_gray, Features, GrayImageView, OrbExtractor, OrbParams};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(about = "Time ORB extraction on dataset frames (one thread)")]
struct Args {
    /// TUM-layout dataset folder (default: $SOL_SHARED or ../shared, data/7scenes-redkitchen).
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Number of frames (the first N of rgb/, sorted).
    #[arg(long, default_value_t = 100)]
    frames: usize,
    /// Timed passes over all frames (after one warm-up pass).
    #[arg(long, default_value_t = 3)]
    passes: usize,
    /// Write the grey frames here for the OpenCV peer.
    #[arg(long)]
    dump_gray: Option<PathBuf>,
    /// Run config whose `[slam.orb]` section sets the extractor (default: built-in defaults).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Extraction threads (`[slam.orb] threads`), overriding the config's.
    #[arg(long)]
    threads: Option<usize>,
}

fn load_gray(dir: &Path, n: usize) -> Result<(Vec<Vec<u8>>, usize, usize)> {
    let rgb_dir = dir.join("rgb");
    let mut names: Vec<PathBuf> = std::fs::read_dir(&rgb_dir)
        .with_context(|| format!("reading {}", rgb_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    names.sort();
    if names.len() < n {
        bail!(
            "{} has {} images, {n} requested",
            rgb_dir.display(),
            names.len()
        );
    }
    let (mut dec, mut rgb) = (Decoder::default(), Vec::new());
    let (mut frames, mut size) = (Vec::with_capacity(n), (0, 0));
    for p in &names[..n] {
        let d = dec
            .decode_image(p, OutputFormat::Rgb8, &mut rgb)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        let (w, h) = (d.width as usize, d.height as usize);
        size = (w, h);
        let mut g = vec![0u8; w * h];
        rgb_to_gray(&rgb, w, h, &mut g)?;
        frames.push(g);
    }
    Ok((frames, size.0, size.1))
}

fn dump(path: &PathBuf, frames: &[Vec<u8>], w: usize, h: usize) -> Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    for v in [frames.len(), w, h] {
        f.write_all(&(v as u32).to_le_bytes())?;
    }
    for g in frames {
        f.write_all(g)?;
    }
    Ok(())
}

fn main() -> Result<()> {
    let args = Args::parse();
    let dir = args.dataset.unwrap_or_else(|| {
        std::env::var_os("SOL_SHARED")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from("../shared"))
            .join("data/7scenes-redkitchen")
    });
    let (frames, w, h) = load_gray(&dir, args.frames)?;
    if let Some(p) = &args.dump_gray {
        dump(p, &frames, w, h)?;
    }
    let params = match &args.config {
        Some(p) => sol_config::SolConfig::load(p)?.slam.orb,
        None => OrbParams::default(),
    };
    anyhow::ensure!(
        args.config.is_some() || params == OrbParams::default(),
        "OrbConfig and OrbParams defaults disagree"
    );
    let params = OrbParams {
        threads: args.threads.unwrap_or(params.threads),
        ..params
    };
    let mut orb = OrbExtractor::new(params)?;
    let mut feats = Features::default();
    let views: Vec<GrayImageView> = frames
        .iter()
        .map(|g| GrayImageView::new(g, w, h))
        .collect::<Result<_, _>>()?;
    for v in &views {
        orb.extract(v, None, &mut feats)?;
    }
    let mut times = Vec::with_capacity(views.len() * args.passes);
    let mut cpu = Vec::with_capacity(views.len() * args.passes);
    let mut counts = Vec::with_capacity(views.len());
    for _ in 0..args.passes {
        for v in &views {
            let (t, c) = (Instant::now(), sol_trace::clock::thread_cpu_ns());
            orb.extract(v, None, &mut feats)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            cpu.push((sol_trace::clock::thread_cpu_ns() - c) as f64 * 1e-6);
            counts.push(feats.len());
        }
    }
    times.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    counts.sort_unstable();
    let quantile = |v: &[f64], p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    let q = |p: f64| quantile(&times, p);
    println!(
        "{}",
        serde_json::json!({
            "impl": "sol",
            "frames": views.len(),
            "passes": args.passes,
            "width": w,
            "height": h,
            "median_ms": q(0.5),
            "p90_ms": q(0.9),
            // This thread's CPU time per extraction (one thread only: workers not counted),
            // which other processes on the machine do not inflate.
            "cpu_median_ms": quantile(&cpu, 0.5),
            "cpu_p90_ms": quantile(&cpu, 0.9),
            "median_features": counts[counts.len() / 2],
        })
    );
    Ok(())
}
