//! Dataset read throughput: decode time per frame through `sol_datasets::FrameSource`
//! (the camera service's per-frame cost before publishing).
//!
//! ```text
//! cargo run --release -p sol-tools --bin eval_read_bench -- --dataset ../shared/data/7scenes-redkitchen --frames 200 --depth
//! ```

use clap::{Parser, ValueEnum};
use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions, OutputFormat};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Clone, Copy, ValueEnum)]
enum Fmt {
    Native,
    Gray8,
    Rgb8,
}

/// Measure frames/s of a dataset reader.
#[derive(Parser)]
struct Args {
    /// Dataset folder.
    #[arg(long)]
    dataset: PathBuf,
    /// Frames to read (0 = all).
    #[arg(long, default_value_t = 200)]
    frames: u64,
    /// Pixel format.
    #[arg(long, value_enum, default_value = "native")]
    format: Fmt,
    /// Also load the dataset depth.
    #[arg(long)]
    depth: bool,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let opts = OpenOptions {
        format: match a.format {
            Fmt::Native => OutputFormat::Native,
            Fmt::Gray8 => OutputFormat::Gray8,
            Fmt::Rgb8 => OutputFormat::Rgb8,
        },
        depth: a.depth,
        ..Default::default()
    };
    let mut src = open_dataset(&a.dataset, &opts)?;
    let n = if a.frames == 0 {
        src.info().frames
    } else {
        a.frames.min(src.info().frames)
    };
    let mut frame = Frame::default();
    let mut times = Vec::with_capacity(n as usize);
    let mut skipped = 0;
    for _ in 0..n {
        let t = Instant::now();
        match src.read_next(&mut frame) {
            Ok(true) => times.push(t.elapsed().as_secs_f64() * 1e3),
            Ok(false) => break,
            Err(e) if e.is_frame_error() => skipped += 1,
            Err(e) => return Err(e.into()),
        }
    }
    times.sort_by(f64::total_cmp);
    let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
    let pct = |p: f64| times[((times.len() as f64 - 1.0) * p).round() as usize];
    println!(
        "{}",
        serde_json::json!({
            "dataset": a.dataset.display().to_string(),
            "frames": times.len(), "skipped": skipped,
            "width": frame.width, "height": frame.height, "format": format!("{:?}", frame.format),
            "depth": a.depth,
            "ms_mean": mean, "ms_p50": pct(0.5), "ms_p99": pct(0.99),
            "fps": 1e3 / mean,
        })
    );
    Ok(())
}
