//! Feeds a dataset into a raw pipe source (`camera.source = "pipe:WxH@FPS:rgb24|gray8:PATH"`):
//! decodes its frames and writes them, packed, to a FIFO (or stdout) at a fixed rate, as a
//! camera SDK or `ffmpeg -f rawvideo` would. Writes `index dataset_time arrival_offset_s`
//! lines to `--log` so a run's arrival-stamped trajectory can be mapped back to the dataset's
//! timestamps for evaluation.
//!
//! ```text
//! mkfifo /tmp/cam
//! target/release/pipe_feed --dataset ../shared/data/7scenes-redkitchen --out /tmp/cam --fps 30 &
//! target/release/sol run CONFIG_WITH_PIPE_SOURCE --mode realtime
//! ```

use anyhow::Context;
use clap::Parser;
use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions, OutputFormat};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Write a dataset's frames into a pipe at a fixed rate.
#[derive(Parser)]
struct Args {
    /// Dataset folder.
    #[arg(long)]
    dataset: PathBuf,
    /// FIFO or file to write; `-` = stdout.
    #[arg(long, default_value = "-")]
    out: PathBuf,
    /// Frames per second.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Frames to write (0 = all).
    #[arg(long, default_value_t = 0)]
    max_frames: u64,
    /// Write grey frames (gray8) instead of rgb24.
    #[arg(long)]
    gray: bool,
    /// Where to write `index dataset_time offset_s` per frame.
    #[arg(long)]
    log: Option<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let opts = OpenOptions {
        format: if a.gray {
            OutputFormat::Gray8
        } else {
            OutputFormat::Rgb8
        },
        ..Default::default()
    };
    let mut src = open_dataset(&a.dataset, &opts)?;
    let mut out: Box<dyn Write> = if a.out.as_os_str() == "-" {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(
            std::fs::OpenOptions::new()
                .write(true)
                .open(&a.out)
                .with_context(|| format!("opening {}", a.out.display()))?,
        )
    };
    let mut log = a
        .log
        .as_ref()
        .map(std::fs::File::create)
        .transpose()
        .context("creating the log")?;
    let mut frame = Frame::default();
    let mut t0: Option<Instant> = None;
    let mut i = 0u64;
    while a.max_frames == 0 || i < a.max_frames {
        match src.read_next(&mut frame) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) if e.is_frame_error() => {
                eprintln!("skipping: {e}");
                continue;
            }
            Err(e) => return Err(e.into()),
        }
        if let Some(start) = t0 {
            let due = start + Duration::from_secs_f64(i as f64 / a.fps);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
        out.write_all(&frame.pixels).context("writing a frame")?;
        out.flush()?;
        // The schedule starts once the reader took the first frame (the write blocks until
        // then), so a late reader gets no burst of overdue frames.
        let start = *t0.get_or_insert_with(Instant::now);
        if let Some(l) = log.as_mut() {
            writeln!(
                l,
                "{} {:.6} {:.6}",
                frame.seq,
                frame.timestamp,
                start.elapsed().as_secs_f64()
            )?;
        }
        i += 1;
    }
    eprintln!("{i} frames written");
    Ok(())
}
