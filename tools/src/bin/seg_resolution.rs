//! What a smaller segmenter input costs and saves: DeepLab at several input sizes
//! (`depth.segmenter.input_size`) on frames of a dataset, against the network's own 513 × 513
//! in the same command.
//!
//! Per size it prints the CPU time per `segment` call (resize, network, upsampled arg-max,
//! instances) and, against the 513 labels of the same frame: the share of pixels with the same
//! class (SDD densifies per grid cell and class), the mean IoU over the classes either
//! labelling has, and the mean number of object instances per frame (DCE judges each instance's
//! consistency). The labels at 513 are the reference, not ground truth: this measures how much
//! the learner's inputs change.
//!
//!     seg_resolution --dataset ../shared/data/7scenes-redkitchen --kind pascal --every 20
//!     seg_resolution --dataset ../shared/data/kitti-odometry-07 --kind cityscapes --gray

use anyhow::{bail, Context, Result};
use clap::Parser;
use sol_config::depth::{SegmenterConfig, SegmenterKind};
use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions, OutputFormat, PixelFormat};
use sol_networks::{ImageRef, PixelLayout, Segmentation, Segmenter};
use std::path::PathBuf;

#[derive(Parser)]
struct Args {
    /// Dataset folder (TUM / KITTI / EuRoC / image folder).
    #[arg(long)]
    dataset: PathBuf,
    /// Models folder (default `$SOL_SHARED/models` or `../shared/models`).
    #[arg(long)]
    models_dir: Option<PathBuf>,
    /// `pascal` or `cityscapes`.
    #[arg(long, default_value = "pascal")]
    kind: String,
    /// Input sizes `WxH` (or one side `S` for S × S) to compare with the network's own.
    #[arg(long, value_delimiter = ',', default_value = "513x385,385,321")]
    sizes: Vec<String>,
    /// Use every k-th frame.
    #[arg(long, default_value_t = 20)]
    every: usize,
    /// At most this many frames are segmented.
    #[arg(long, default_value_t = 50)]
    max_frames: usize,
    /// Kernel threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Read the frames as greyscale (as the KITTI runs do).
    #[arg(long)]
    gray: bool,
}

/// CPU time of the whole process (all threads), in milliseconds.
fn process_cpu_ms() -> f64 {
    sol_trace::clock::process_cpu_ns() as f64 * 1e-6
}

/// Sums over frames of one side's comparison with the reference labels.
#[derive(Default, Clone)]
struct Tally {
    cpu_ms: Vec<f64>,
    agree: f64,
    miou: f64,
    instances: usize,
    frames: usize,
}

/// Intersection and union per class of two label images.
fn class_iou(a: &[u8], b: &[u8], classes: usize, inter: &mut Vec<u64>, union: &mut Vec<u64>) {
    inter.clear();
    inter.resize(classes, 0);
    union.clear();
    union.resize(classes, 0);
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (x as usize % classes, y as usize % classes);
        if x == y {
            inter[x] += 1;
            union[x] += 1;
        } else {
            union[x] += 1;
            union[y] += 1;
        }
    }
}

/// `WxH` or a single side `S` (S × S).
fn parse_size(s: &str) -> Result<[u32; 2]> {
    let parse = |v: &str| {
        v.trim()
            .parse::<u32>()
            .with_context(|| format!("--sizes: {s:?} is not WxH or a side"))
    };
    Ok(match s.split_once('x') {
        Some((w, h)) => [parse(w)?, parse(h)?],
        None => {
            let side = parse(s)?;
            [side, side]
        }
    })
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<()> {
    let a = Args::parse();
    let kind = match a.kind.as_str() {
        "pascal" => SegmenterKind::Pascal,
        "cityscapes" => SegmenterKind::Cityscapes,
        other => bail!("--kind must be pascal or cityscapes, got {other}"),
    };
    let models = a
        .models_dir
        .clone()
        .unwrap_or_else(|| sol_config::default_shared_dir().join("models"));
    let mut sizes = vec![[513, 513]];
    for s in &a.sizes {
        sizes.push(parse_size(s)?);
    }
    let mut segs = Vec::with_capacity(sizes.len());
    for &input_size in &sizes {
        let cfg = SegmenterConfig {
            kind,
            input_size,
            ..Default::default()
        };
        segs.push(
            Segmenter::load(&models, &cfg, a.threads)
                .with_context(|| format!("loading the {} segmenter at {input_size:?}", a.kind))?,
        );
    }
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
    let mut frame = Frame::default();
    let mut outs: Vec<Segmentation> = vec![Segmentation::default(); sizes.len()];
    let mut tallies = vec![Tally::default(); sizes.len()];
    let (mut inter, mut union) = (Vec::new(), Vec::new());
    let (mut k, mut used) = (0usize, 0usize);
    while used < a.max_frames && src.read_next(&mut frame)? {
        k += 1;
        if (k - 1) % a.every.max(1) != 0 {
            continue;
        }
        used += 1;
        let layout = match frame.format {
            PixelFormat::Rgb8 => PixelLayout::Rgb8,
            PixelFormat::Gray8 => PixelLayout::Gray8,
        };
        let img = ImageRef {
            width: frame.width as usize,
            height: frame.height as usize,
            stride: frame.stride(),
            layout,
            data: &frame.pixels,
        };
        for (i, seg) in segs.iter_mut().enumerate() {
            let t0 = process_cpu_ms();
            seg.segment_into(&img, &mut outs[i])?;
            tallies[i].cpu_ms.push(process_cpu_ms() - t0);
        }
        let classes = segs[0].num_classes();
        let (reference, others) = outs.split_at(1);
        for (i, out) in std::iter::once(&reference[0]).chain(others).enumerate() {
            let t = &mut tallies[i];
            let r = &reference[0].classes;
            let same = r.iter().zip(&out.classes).filter(|(x, y)| x == y).count();
            t.agree += same as f64 / r.len().max(1) as f64;
            class_iou(r, &out.classes, classes, &mut inter, &mut union);
            let present: Vec<usize> = (0..classes).filter(|&c| union[c] > 0).collect();
            t.miou += present
                .iter()
                .map(|&c| inter[c] as f64 / union[c] as f64)
                .sum::<f64>()
                / present.len().max(1) as f64;
            t.instances += out.instances.len();
            t.frames += 1;
        }
    }
    if used == 0 {
        bail!("no frame read from {}", a.dataset.display());
    }
    println!(
        "{} frames of {} (every {}), {} segmenter, {} thread(s); reference = {}x{}",
        used,
        a.dataset.display(),
        a.every,
        a.kind,
        a.threads,
        segs[0].input_size().1,
        segs[0].input_size().0
    );
    println!("   size  cpu_ms_median  cpu_ratio  pixel_agree  mean_iou  instances/frame");
    let base = median(&mut tallies[0].cpu_ms.clone());
    for (i, t) in tallies.iter_mut().enumerate() {
        let n = t.frames.max(1) as f64;
        let cpu = median(&mut t.cpu_ms);
        println!(
            "{:>7}  {:>13.1}  {:>9.3}  {:>11.4}  {:>8.4}  {:>15.2}",
            format!("{}x{}", segs[i].input_size().1, segs[i].input_size().0),
            cpu,
            cpu / base,
            t.agree / n,
            t.miou / n,
            t.instances as f64 / n
        );
    }
    Ok(())
}
