//! `sol eval depth`: a folder of prediction PNGs against a dataset's own depth.

use crate::depth::{DepthEvaluator, DepthOptions, DepthSummary, ImageDepthResult};
use crate::MetricsError;
use serde::Serialize;
use sol_datasets::{
    depth_png_path, open_dataset, read_depth_png, Decoder, FrameSource, OpenOptions,
};
use std::path::Path;

/// Result of [`evaluate_depth_dir`].
#[derive(Debug, Clone, Serialize)]
pub struct DepthDirReport {
    /// Metrics averaged over the evaluated images.
    #[serde(flatten)]
    pub summary: DepthSummary,
    /// Dataset frames with ground-truth depth.
    pub gt_frames: usize,
    /// Frames for which a prediction file existed.
    pub predictions_found: usize,
    /// Predictions that could not be read or had no valid pixel.
    pub skipped: usize,
    /// Options used.
    pub options: DepthOptions,
    /// Each evaluated image with its dataset timestamp, in dataset order (for plots over
    /// time; not in the JSON output).
    #[serde(skip)]
    pub per_image: Vec<(f64, ImageDepthResult)>,
}

/// Result of [`compare_depth_dirs`]: a run's predictions and a baseline's (e.g. the same run
/// with `--no-adapt`) on the frames *both* evaluated. Two realtime runs save depth for different
/// frames (a learning run's depth service infers fewer), and AbsRel over different frames
/// compares the frames as much as the networks; on the common frames the ratio is fair.
#[derive(Debug, Clone, Serialize)]
pub struct DepthComparison {
    /// The run's metrics on the common frames.
    pub run: DepthSummary,
    /// The baseline's metrics on the same frames.
    pub baseline: DepthSummary,
    /// Frames evaluated in both.
    pub common_frames: usize,
    /// Frames evaluated in the run only (left out of both summaries).
    pub run_only: usize,
    /// Frames evaluated in the baseline only (left out of both summaries).
    pub baseline_only: usize,
    /// `run.mean.abs_rel / baseline.mean.abs_rel` on the common frames.
    pub abs_rel_ratio: f64,
    /// The run over all its own frames (what `sol eval depth` alone reports).
    pub run_all: DepthDirReport,
    /// The baseline over all its own frames.
    pub baseline_all: DepthDirReport,
}

/// Two evaluations of the same dataset summarised on the frames both evaluated (in that
/// order: `a`'s summary, `b`'s); empty summaries when they share none.
pub fn on_common_frames(a: &DepthDirReport, b: &DepthDirReport) -> (DepthSummary, DepthSummary) {
    // Both lists are in dataset order with the dataset's own timestamps, so a merge walk
    // pairs them exactly.
    let (a, b) = (&a.per_image, &b.per_image);
    let (mut i, mut j) = (0, 0);
    let (mut sa, mut sb) = (DepthSummary::default(), DepthSummary::default());
    while i < a.len() && j < b.len() {
        match a[i].0.total_cmp(&b[j].0) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                sa.add(&a[i].1);
                sb.add(&b[j].1);
                i += 1;
                j += 1;
            }
        }
    }
    (sa, sb)
}

/// Evaluates two prediction folders against the same dataset and summarises both on the
/// frames each of them evaluated ([`DepthComparison`]). An error when they share no frame.
pub fn compare_depth_dirs(
    dataset: &Path,
    pred_dir: &Path,
    baseline_dir: &Path,
    opts: &DepthOptions,
) -> Result<DepthComparison, MetricsError> {
    let run_all = evaluate_depth_dir(dataset, pred_dir, opts)?;
    let baseline_all = evaluate_depth_dir(dataset, baseline_dir, opts)?;
    let (run, baseline) = on_common_frames(&run_all, &baseline_all);
    let (a, b) = (&run_all.per_image, &baseline_all.per_image);
    let common_frames = run.images;
    if common_frames == 0 {
        return Err(MetricsError::NoDepth {
            reason: format!(
                "{} and {} evaluated no frame in common ({} and {} frames each)",
                pred_dir.display(),
                baseline_dir.display(),
                a.len(),
                b.len()
            ),
        });
    }
    Ok(DepthComparison {
        abs_rel_ratio: run.mean.abs_rel / baseline.mean.abs_rel,
        run,
        baseline,
        common_frames,
        run_only: a.len() - common_frames,
        baseline_only: b.len() - common_frames,
        run_all,
        baseline_all,
    })
}

/// Resamples `src` (`sw`×`sh`) to `dw`×`dh` into `dst`: bilinear where all four neighbours are
/// valid (> 0), nearest otherwise (so invalid pixels do not bleed into valid ones).
pub fn resample_depth(src: &[f32], sw: usize, sh: usize, dst: &mut Vec<f32>, dw: usize, dh: usize) {
    dst.clear();
    dst.reserve(dw * dh);
    let (sx, sy) = (sw as f64 / dw as f64, sh as f64 / dh as f64);
    for y in 0..dh {
        let fy = ((y as f64 + 0.5) * sy - 0.5).clamp(0.0, (sh - 1) as f64);
        let y0 = fy.floor() as usize;
        let y1 = (y0 + 1).min(sh - 1);
        let wy = fy - y0 as f64;
        for x in 0..dw {
            let fx = ((x as f64 + 0.5) * sx - 0.5).clamp(0.0, (sw - 1) as f64);
            let x0 = fx.floor() as usize;
            let x1 = (x0 + 1).min(sw - 1);
            let wx = fx - x0 as f64;
            let q = [
                src[y0 * sw + x0],
                src[y0 * sw + x1],
                src[y1 * sw + x0],
                src[y1 * sw + x1],
            ];
            let v = if q.iter().all(|&v| v > 0.0) {
                let top = q[0] as f64 * (1.0 - wx) + q[1] as f64 * wx;
                let bot = q[2] as f64 * (1.0 - wx) + q[3] as f64 * wx;
                (top * (1.0 - wy) + bot * wy) as f32
            } else {
                src[fy.round() as usize * sw + fx.round() as usize]
            };
            dst.push(v);
        }
    }
}

/// Evaluates every dataset frame that has ground-truth depth and a prediction
/// `pred_dir/<timestamp:.6>.png` (metres × `opts.pred_scale`, default 5000). Predictions of another size are resampled
/// to the ground truth's.
pub fn evaluate_depth_dir(
    dataset: &Path,
    pred_dir: &Path,
    opts: &DepthOptions,
) -> Result<DepthDirReport, MetricsError> {
    if !pred_dir.is_dir() {
        return Err(sol_datasets::DatasetError::Missing {
            what: "prediction folder",
            path: pred_dir.to_path_buf(),
        }
        .into());
    }
    let mut src = open_dataset(
        dataset,
        &OpenOptions {
            depth: true,
            ..Default::default()
        },
    )?;
    let mut decoder = Decoder::default();
    let mut ev = DepthEvaluator::default();
    let mut summary = DepthSummary::default();
    let (mut pred, mut resized) = (Vec::new(), Vec::new());
    let (mut gt_frames, mut found, mut skipped) = (0, 0, 0);
    let mut per_image = Vec::new();
    let entries: Vec<_> = src.entries().to_vec();
    let mut frame = sol_datasets::Frame::default();
    for (seq, entry) in entries.iter().enumerate() {
        if entry.depth.is_none() {
            continue;
        }
        gt_frames += 1;
        let p = depth_png_path(pred_dir, entry.timestamp);
        if !p.exists() {
            continue;
        }
        found += 1;
        src.seek(seq as u64)?;
        let gt_ok = matches!(src.read_next(&mut frame), Ok(true)) && frame.has_depth();
        let dims = read_depth_png(&mut decoder, &p, opts.pred_scale, &mut pred);
        let (Ok((pw, ph)), true) = (dims, gt_ok) else {
            skipped += 1;
            continue;
        };
        let (w, h) = (frame.width as usize, frame.height as usize);
        let pred_ref: &[f32] = if (pw as usize, ph as usize) == (w, h) {
            &pred
        } else {
            resample_depth(&pred, pw as usize, ph as usize, &mut resized, w, h);
            &resized
        };
        match ev.evaluate(&frame.depth, pred_ref, w, h, opts) {
            Some(r) => {
                summary.add(&r);
                per_image.push((entry.timestamp, r));
            }
            None => skipped += 1,
        }
    }
    if summary.images == 0 {
        return Err(MetricsError::NoDepth {
            reason: format!(
                "{gt_frames} frames with ground-truth depth, {found} matching predictions in {}, {skipped} unusable",
                pred_dir.display()
            ),
        });
    }
    Ok(DepthDirReport {
        summary,
        gt_frames,
        predictions_found: found,
        skipped,
        options: *opts,
        per_image,
    })
}

/// Convenience for callers that already hold both maps: one image's metrics.
pub fn evaluate_pair(
    gt: &[f32],
    pred: &[f32],
    w: usize,
    h: usize,
    opts: &DepthOptions,
) -> Option<ImageDepthResult> {
    DepthEvaluator::default().evaluate(gt, pred, w, h, opts)
}
