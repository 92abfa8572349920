//! The closed loop: infer → evaluate → (keyframe) match, build sample, learn → stop rule.

use crate::matching::{epipolar_matches, Gray, MatchParams};
use crate::net::{infer, to_rgb8, to_unit, Trainable};
use crate::Args;
use anyhow::{Context, Result};
use candle_core::Device;
use nalgebra::Isometry3;
use serde::Serialize;
use sol_adapt::sdd::PixelMatch;
use sol_adapt::{Adapter, AdapterParams, PairInputs, SampleBuilder, SampleOptions};
use sol_adapt::{StopParams, StopRule};
use sol_config::SolConfig;
use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions, OutputFormat, Trajectory};
use sol_metrics::depth::{DepthEvaluator, DepthOptions, DepthSummary};
use sol_metrics::depth_eval::resample_depth;
use sol_networks::{DepthNet, ImageRef, PixelLayout, RefinerInit};
use std::collections::VecDeque;
use std::io::Write;

/// What the run measured.
#[derive(Debug, Serialize)]
pub struct Report {
    /// How the supervision was produced.
    pub supervision: &'static str,
    /// Frames processed.
    pub frames: usize,
    /// Keyframe pairs turned into samples.
    pub keyframes: usize,
    /// Learning steps run.
    pub steps: u64,
    /// Step at which the stop rule fired.
    pub stopped_at: Option<u64>,
    /// Depth of each frame when it was processed (adapting network), median scaling.
    pub online: DepthSummary,
    /// The frozen network on the same frames (with `--baseline`).
    pub baseline: Option<DepthSummary>,
    /// Learning-step wall time, median (ms).
    pub step_ms_median: f64,
    /// Learning-step wall time, 90th percentile (ms).
    pub step_ms_p90: f64,
    /// Mean epipolar matches per keyframe pair.
    pub matches_mean: f64,
    /// Mean triangulated points per keyframe pair.
    pub triangulated_mean: f64,
}

struct Kept {
    seq: u64,
    unit: Vec<f32>,
    gray: Vec<f32>,
    depth: Vec<f32>,
    pose: Isometry3<f64>,
}

fn nearest_pose(gt: &Trajectory, t: f64) -> Option<Isometry3<f64>> {
    let i = gt.timestamps.partition_point(|&x| x < t);
    let cands = [i.checked_sub(1), Some(i)];
    cands
        .iter()
        .flatten()
        .filter(|&&j| j < gt.timestamps.len())
        .min_by(|&&a, &&b| {
            (gt.timestamps[a] - t)
                .abs()
                .total_cmp(&(gt.timestamps[b] - t).abs())
        })
        .filter(|&&j| (gt.timestamps[j] - t).abs() < 0.02)
        .map(|&j| gt.poses[j])
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Runs the loop and writes `loss.csv` into `args.out`.
pub fn run(args: &Args) -> Result<Report> {
    let cfg = match &args.config {
        Some(p) => SolConfig::load(p)?,
        None => SolConfig::default(),
    };
    std::fs::create_dir_all(&args.out)?;
    let mut csv = std::fs::File::create(args.out.join("loss.csv"))?;
    writeln!(csv, "step,total,photometric,smoothness,geometric,depth,lr,ema,variance,stopped,step_ms,keyframe_seq")?;
    let opts = OpenOptions {
        format: OutputFormat::Rgb8,
        depth: true,
        ..Default::default()
    };
    let mut src = open_dataset(&args.dataset, &opts)?;
    let info = src.info().clone();
    let cam = info.camera.context("dataset has no calibration")?;
    let gt = info
        .load_ground_truth()?
        .context("dataset has no ground truth")?;
    let r = &cfg.depth.refiner;
    let init = RefinerInit {
        rank: r.rank,
        alpha: r.alpha,
        seed: r.seed,
    };
    let mut net = DepthNet::load_dir(&args.model, Some(init), args.threads)?;
    let mut frozen = if args.baseline {
        Some(DepthNet::load_dir(&args.model, None, args.threads)?)
    } else {
        None
    };
    let (h, w) = net.input_size();
    let ncam = cam.resized(w as u32, h as u32);
    let vars = net.refiner_vars();
    anyhow::ensure!(!vars.is_empty(), "network has no refiner tensors");
    let intr = [ncam.fx, ncam.fy, ncam.cx, ncam.cy];
    let mut adapter = Adapter::new(
        AdapterParams::from(&cfg.adapt),
        intr,
        w,
        h,
        vars.clone(),
        &Device::Cpu,
    )?;
    let mut builder = SampleBuilder::new(SampleOptions::from(&cfg.adapt))?;
    let mut stop = StopRule::new(StopParams::from(&cfg.adapt.stop));
    let adapt = !args.no_adapt && cfg.adapt.enabled;
    let norm = net.normalization();

    let (mut online, mut baseline) = (DepthSummary::default(), DepthSummary::default());
    let mut eval = DepthEvaluator::default();
    let mut ring: VecDeque<Kept> = VecDeque::new();
    let (mut frame, mut up, mut rgb_t, mut rgb_s) =
        (Frame::default(), Vec::new(), Vec::new(), Vec::new());
    let (mut step_ms, mut n_match, mut n_tri) = (Vec::new(), 0usize, 0usize);
    let (mut keyframes, mut frames, mut stopped_at) = (0usize, 0usize, None);
    let mp = MatchParams::default();
    while frames < args.frames && src.read_next(&mut frame)? {
        frames += 1;
        let (fw, fh) = (frame.width as usize, frame.height as usize);
        let img = ImageRef::packed(fw, fh, PixelLayout::Rgb8, &frame.pixels);
        let x: Vec<f32> = net.input_tensor(&img)?.flatten_all()?.to_vec1()?;
        let mut unit = Vec::new();
        to_unit(&x, norm, &mut unit);
        let trainable = Trainable {
            net: &net,
            vars: vars.clone(),
        };
        let depth = infer(&trainable, &unit, h, w)?;
        if frame.has_depth() {
            resample_depth(&depth, w, h, &mut up, fw, fh);
            if let Some(r) = eval.evaluate(&frame.depth, &up, fw, fh, &DepthOptions::default()) {
                online.add(&r);
            }
            if let Some(fnet) = frozen.as_mut() {
                let d = fnet.predict(&img)?;
                resample_depth(&d.data, w, h, &mut up, fw, fh);
                if let Some(r) = eval.evaluate(&frame.depth, &up, fw, fh, &DepthOptions::default())
                {
                    baseline.add(&r);
                }
            }
        }
        let pose = nearest_pose(&gt, frame.timestamp)
            .with_context(|| format!("no ground-truth pose for frame {}", frame.seq))?;
        let gray: Vec<f32> = frame
            .pixels
            .chunks_exact(3)
            .map(|p| 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32)
            .collect();
        let seq = frame.seq;
        let is_kf = seq > 0 && (seq as usize).is_multiple_of(args.every.max(1));
        if adapt && stopped_at.is_none() && adapter.steps() < args.max_steps && is_kf {
            // Neighbour: the newest kept frame at least `min_baseline` away (else the oldest).
            let far = |k: &&Kept| {
                (k.pose.translation.vector - pose.translation.vector).norm() >= args.min_baseline
            };
            let pick = ring.iter().rev().find(far).or(ring.front());
            if let Some(s) = pick {
                let t_s_from_t = s.pose.inverse() * pose;
                let tg = Gray {
                    data: &gray,
                    w: fw,
                    h: fh,
                };
                let sg = Gray {
                    data: &s.gray,
                    w: fw,
                    h: fh,
                };
                let full = epipolar_matches(&cam, &tg, &sg, &t_s_from_t, &mp);
                let (sx, sy) = (w as f32 / fw as f32, h as f32 / fh as f32);
                let m = |u: f32, s: f32| (u + 0.5) * s - 0.5;
                let matches: Vec<PixelMatch> = full
                    .iter()
                    .map(|p| PixelMatch {
                        u_kf: m(p.u_kf, sx),
                        v_kf: m(p.v_kf, sy),
                        u_nb: m(p.u_nb, sx),
                        v_nb: m(p.v_nb, sy),
                    })
                    .collect();
                to_rgb8(&unit, w * h, &mut rgb_t);
                to_rgb8(&s.unit, w * h, &mut rgb_s);
                let t_t_from_s = t_s_from_t.inverse();
                let sample = builder.build(&PairInputs {
                    seq_t: seq,
                    seq_s: s.seq,
                    camera: &ncam,
                    rgb_t: &rgb_t,
                    rgb_s: &rgb_s,
                    depth_t: &depth,
                    depth_s: &s.depth,
                    classes_t: None,
                    instances_t: None,
                    instances_s: None,
                    matches: &matches,
                    t_t_from_s: &t_t_from_s,
                })?;
                tracing_stats(seq, matches.len(), &sample.triangulation);
                n_match += matches.len();
                n_tri += sample.triangulation.accepted;
                keyframes += 1;
                if sample.triangulation.accepted >= 20 {
                    adapter.push(sample)?;
                }
                for _ in 0..args.steps_per_keyframe {
                    let Some(rep) = net.install(|| adapter.step(&trainable))? else {
                        break;
                    };
                    let d = stop.push(rep.total);
                    step_ms.push(rep.step_ms);
                    writeln!(
                        csv,
                        "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:e},{:.6},{},{},{:.1},{}",
                        rep.step,
                        rep.total,
                        rep.photometric,
                        rep.smoothness,
                        rep.geometric,
                        rep.depth,
                        rep.lr,
                        d.ema,
                        d.variance.map_or(String::new(), |v| format!("{v:.3e}")),
                        d.stop as u8,
                        rep.step_ms,
                        seq
                    )?;
                    if rep.step % 10 == 0 {
                        eprintln!(
                            "step {} frame {} loss {:.4} (p {:.4} s {:.4} g {:.4} d {:.4}) {:.0} ms online AbsRel {:.4}",
                            rep.step, seq, rep.total, rep.photometric, rep.smoothness,
                            rep.geometric, rep.depth, rep.step_ms, online.mean.abs_rel
                        );
                    }
                    if d.stop {
                        stopped_at = d.stopped_at;
                        break;
                    }
                }
            }
        }
        ring.push_back(Kept {
            seq,
            unit,
            gray,
            depth,
            pose,
        });
        while ring.len() > args.gap + 1 {
            ring.pop_front();
        }
    }
    Ok(Report {
        supervision: "dataset ground-truth poses + epipolar NCC matches (no SLAM, no segmenter, no dataset depth in training)",
        frames,
        keyframes,
        steps: adapter.steps(),
        stopped_at,
        online,
        baseline: args.baseline.then_some(baseline),
        step_ms_median: percentile(&mut step_ms.clone(), 0.5),
        step_ms_p90: percentile(&mut step_ms, 0.9),
        matches_mean: n_match as f64 / keyframes.max(1) as f64,
        triangulated_mean: n_tri as f64 / keyframes.max(1) as f64,
    })
}

fn tracing_stats(seq: u64, matches: usize, t: &sol_adapt::sdd::TriangulationStats) {
    if std::env::var_os("ADAPT_DEBUG").is_some() {
        eprintln!("kf {seq}: {matches} matches, {t:?}");
    }
}
