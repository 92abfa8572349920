//! The closed loop: infer → evaluate → (keyframe) match, build sample, learn → stop rule.

use crate::diag::GuardDiag;
use crate::matching::{epipolar_matches, Gray, MatchParams};
use crate::net::{infer, to_rgb8, to_unit};
use crate::Args;
use anyhow::{Context, Result};
use candle_core::{Device, Var};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use serde::Serialize;
use sol_adapt::gate::{GateMatch, PairEvidence};
use sol_adapt::guard::GuardCounts;
use sol_adapt::sdd::PixelMatch;
use sol_adapt::{Adapter, AdapterParams, PairInputs, SampleBuilder, SampleOptions};
use sol_adapt::{GateParams, GateReason, PoseQuality, SupervisionGate};
use sol_adapt::{GuardParams, RegressionGuard};
use sol_adapt::{LearningMonitor, LossRow, StopParams};
use sol_config::SolConfig;
use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions, OutputFormat, Trajectory};
use sol_geometry::camera::PinholeCamera;
use sol_metrics::depth::{DepthEvaluator, DepthOptions, DepthSummary};
use sol_metrics::depth_eval::resample_depth;
use sol_networks::graph::Normalization;
use sol_networks::{DepthNet, ImageRef, PixelLayout, RefinerInit};
use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};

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
    pub step_ms_median: Option<f64>,
    /// Learning-step wall time, 90th percentile (ms).
    pub step_ms_p90: Option<f64>,
    /// Mean epipolar matches per keyframe pair.
    pub matches_mean: f64,
    /// Mean triangulated points per keyframe pair.
    pub triangulated_mean: f64,
    /// Regression guard decisions (`None` without the guard).
    pub guard: Option<GuardCounts>,
    /// Supervision gate: pairs used and refused per reason (`None` without the gate).
    pub gate: Option<GateSummary>,
    /// Poisoned-supervision window (`None` without `--poison-from`).
    pub poison: Option<PoisonSummary>,
}

/// The supervision gate's verdicts over the run.
#[derive(Debug, Serialize)]
pub struct GateSummary {
    /// Pairs that passed.
    pub used: u64,
    /// Refused pairs, all reasons.
    pub gated: u64,
    /// Refused pairs per reason (`GateReason::name`).
    pub gated_by_reason: std::collections::BTreeMap<&'static str, u64>,
    /// Refused pairs that were corrupted (inside the poisoned window).
    pub gated_poisoned: u64,
}

/// Depth over the frames of the poisoned window and after it.
#[derive(Debug, Default, Serialize)]
pub struct PoisonSummary {
    /// Keyframe events corrupted.
    pub corrupted_events: usize,
    /// Frame of the first corrupted keyframe.
    pub first_frame: Option<u64>,
    /// Frame of the last corrupted keyframe.
    pub last_frame: Option<u64>,
    /// Online depth from the first corrupted keyframe to the last (inclusive).
    pub during_online: DepthSummary,
    /// The frozen network over the same frames (with `--baseline`).
    pub during_baseline: DepthSummary,
    /// Online depth from the first corrupted keyframe to the end of the run.
    pub from_start_online: DepthSummary,
    /// The frozen network over the same frames.
    pub from_start_baseline: DepthSummary,
    /// `during_online.abs_rel / during_baseline.abs_rel − 1` (with `--baseline`).
    pub during_abs_rel_change: Option<f64>,
    /// `from_start_online.abs_rel / from_start_baseline.abs_rel − 1`.
    pub from_start_abs_rel_change: Option<f64>,
}

struct Kept {
    seq: u64,
    unit: Vec<f32>,
    gray: Vec<f32>,
    depth: Vec<f32>,
    pose: Isometry3<f64>,
}

/// The processed frame handed from inference to the learning part.
struct Current {
    seq: u64,
    unit: Vec<f32>,
    gray: Vec<f32>,
    depth: Vec<f32>,
    pose: Isometry3<f64>,
    size: (usize, usize),
}

struct Loop<'a> {
    args: &'a Args,
    cam: PinholeCamera,
    ncam: PinholeCamera,
    hw: (usize, usize),
    gt: Trajectory,
    net: DepthNet,
    frozen: Option<DepthNet>,
    vars: Vec<Var>,
    norm: Normalization,
    adapter: Adapter,
    builder: SampleBuilder,
    monitor: LearningMonitor<BufWriter<File>>,
    adapt: bool,
    online: DepthSummary,
    baseline: DepthSummary,
    eval: DepthEvaluator,
    ring: VecDeque<Kept>,
    up: Vec<f32>,
    frames_csv: BufWriter<File>,
    counts: (usize, usize, usize),
    guard: Option<RegressionGuard>,
    gate: Option<SupervisionGate>,
    gated_poisoned: u64,
    poison: Option<PoisonSummary>,
    diag: Option<GuardDiag>,
    /// The dataset depth of the newest frame (for `--guard-diag`).
    last_gt: Vec<f32>,
    full_size: (usize, usize),
}

/// Keyframe event number `k` inside the poisoned window (`--poison-from`, `--poison-count`):
/// the relative pose gets `--poison-deg` of extra rotation about the y axis, and the window's
/// frames are recorded in `summary`.
fn poison(
    args: &Args,
    summary: &mut Option<PoisonSummary>,
    k: usize,
    seq: u64,
    t_t_from_s: Isometry3<f64>,
) -> Isometry3<f64> {
    let (Some(from), Some(p)) = (args.poison_from, summary.as_mut()) else {
        return t_t_from_s;
    };
    if k < from || k >= from + args.poison_count {
        return t_t_from_s;
    }
    p.corrupted_events += 1;
    p.first_frame.get_or_insert(seq);
    p.last_frame = Some(seq);
    let err = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), args.poison_deg.to_radians());
    Isometry3::from_parts(Default::default(), err) * t_t_from_s
}

fn nearest_pose(gt: &Trajectory, t: f64) -> Option<Isometry3<f64>> {
    let i = gt.timestamps.partition_point(|&x| x < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter(|&j| j < gt.timestamps.len())
        .min_by(|&a, &b| {
            let (da, db) = (gt.timestamps[a] - t, gt.timestamps[b] - t);
            da.abs().total_cmp(&db.abs())
        })
        .filter(|&j| (gt.timestamps[j] - t).abs() < 0.02)
        .map(|j| gt.poses[j])
}

/// Runs the loop and writes `loss.csv` and `frames.csv` into `args.out`.
pub fn run(args: &Args) -> Result<Report> {
    let opts = OpenOptions {
        format: OutputFormat::Rgb8,
        depth: true,
        ..Default::default()
    };
    let mut src = open_dataset(&args.dataset, &opts)?;
    let mut lp = Loop::new(args, src.info())?;
    let mut frame = Frame::default();
    let mut frames = 0;
    while frames < args.frames && src.read_next(&mut frame)? {
        frames += 1;
        let cur = lp.infer_and_evaluate(&frame)?;
        lp.maybe_learn(&cur)?;
        lp.keep(cur);
    }
    Ok(lp.report(frames))
}

impl<'a> Loop<'a> {
    fn new(args: &'a Args, info: &sol_datasets::SourceInfo) -> Result<Self> {
        let cfg = match &args.config {
            Some(p) => SolConfig::load(p)?,
            None => SolConfig::default(),
        };
        std::fs::create_dir_all(&args.out)?;
        let cam = info.camera.context("dataset has no calibration")?;
        let gt = info
            .load_ground_truth()?
            .context("dataset has no ground truth")?;
        let r = &cfg.depth.refiner;
        let init = RefinerInit {
            rank: r.rank,
            alpha: r.alpha,
            seed: r.seed,
            scale_shift_gain: r.scale_shift_gain,
        };
        let net = DepthNet::load_dir(&args.model, Some(init), args.threads)?;
        let frozen = match args.baseline {
            true => Some(DepthNet::load_dir(&args.model, None, args.threads)?),
            false => None,
        };
        let (h, w) = net.input_size();
        let ncam = cam.resized(w as u32, h as u32);
        let vars = net.refiner_vars();
        anyhow::ensure!(!vars.is_empty(), "network has no refiner tensors");
        let intr = [ncam.fx, ncam.fy, ncam.cx, ncam.cy];
        let params = AdapterParams::from(&cfg.adapt);
        let adapter = Adapter::new(params, intr, w, h, vars.clone(), &Device::Cpu)?;
        let guard = match cfg.adapt.guard.enabled && !args.no_guard {
            true => Some(
                RegressionGuard::new(GuardParams::from(&cfg.adapt.guard), &vars, None)?
                    .starting_at(adapter.steps()),
            ),
            false => None,
        };
        // No map points here (no `depth_kf`), so no parallax to judge; the tool's neighbour
        // choice (`--min-baseline`) stands in for it. The tracking-quality checks see
        // ground-truth poses (tracked, no inlier count); the pose-consistency check is real.
        let gate = (cfg.adapt.gate.enabled && !args.no_gate).then(|| {
            SupervisionGate::new(GateParams {
                min_median_parallax_deg: 0.0,
                min_inliers: 0,
                ..GateParams::from(&cfg.adapt.gate)
            })
        });
        let mut frames_csv = BufWriter::new(File::create(args.out.join("frames.csv"))?);
        writeln!(
            frames_csv,
            "seq,online_abs_rel,online_delta1,baseline_abs_rel,baseline_delta1,steps"
        )?;
        Ok(Self {
            args,
            cam,
            ncam,
            hw: (h, w),
            gt,
            norm: net.normalization(),
            net,
            frozen,
            vars,
            adapter,
            builder: SampleBuilder::new(SampleOptions::from(&cfg.adapt))?,
            monitor: LearningMonitor::create(
                &args.out.join("loss.csv"),
                StopParams::from(&cfg.adapt.stop),
            )?,
            adapt: !args.no_adapt && cfg.adapt.enabled,
            online: DepthSummary::default(),
            baseline: DepthSummary::default(),
            eval: DepthEvaluator::default(),
            ring: VecDeque::new(),
            up: Vec::new(),
            frames_csv,
            counts: (0, 0, 0),
            guard,
            gate,
            gated_poisoned: 0,
            poison: args.poison_from.map(|_| PoisonSummary::default()),
            diag: match args.guard_diag && args.baseline {
                true => Some(GuardDiag::create(&args.out)?),
                false => None,
            },
            last_gt: Vec::new(),
            full_size: (0, 0),
        })
    }

    /// Depth for the frame with the current network (online protocol), evaluated against
    /// the dataset depth; the frozen network too with `--baseline`.
    fn infer_and_evaluate(&mut self, frame: &Frame) -> Result<Current> {
        let (h, w) = self.hw;
        let (fw, fh) = (frame.width as usize, frame.height as usize);
        let img = ImageRef::packed(fw, fh, PixelLayout::Rgb8, &frame.pixels);
        let x: Vec<f32> = self.net.input_tensor(&img)?.flatten_all()?.to_vec1()?;
        let mut unit = Vec::new();
        to_unit(&x, self.norm, &mut unit);
        let trainable = &self.net;
        // Inference uses the accepted refiners (with the guard: never an unjudged candidate).
        let depth = match self.guard.as_mut() {
            Some(g) => g.with_accepted(&self.vars, || infer(trainable, &unit, h, w))??,
            None => infer(trainable, &unit, h, w)?,
        };
        let opts = DepthOptions::default();
        let (mut on, mut base) = (None, None);
        if frame.has_depth() {
            resample_depth(&depth, w, h, &mut self.up, fw, fh);
            on = self.eval.evaluate(&frame.depth, &self.up, fw, fh, &opts);
            if let Some(fnet) = self.frozen.as_mut() {
                let d = fnet.predict(&img)?;
                resample_depth(&d.data, w, h, &mut self.up, fw, fh);
                base = self.eval.evaluate(&frame.depth, &self.up, fw, fh, &opts);
            }
        }
        if self.diag.is_some() {
            self.last_gt.clear();
            self.last_gt.extend_from_slice(&frame.depth);
            self.full_size = (fw, fh);
        }
        on.iter().for_each(|r| self.online.add(r));
        base.iter().for_each(|r| self.baseline.add(r));
        if let Some(p) = self.poison.as_mut().filter(|p| p.first_frame.is_some()) {
            let during = p.corrupted_events < self.args.poison_count
                || p.last_frame.is_some_and(|l| frame.seq <= l);
            if during {
                on.iter().for_each(|r| p.during_online.add(r));
                base.iter().for_each(|r| p.during_baseline.add(r));
            }
            on.iter().for_each(|r| p.from_start_online.add(r));
            base.iter().for_each(|r| p.from_start_baseline.add(r));
        }
        let f = |r: Option<sol_metrics::depth::ImageDepthResult>| {
            r.map_or((String::new(), String::new()), |r| {
                (
                    format!("{:.5}", r.metrics.abs_rel),
                    format!("{:.5}", r.metrics.delta1),
                )
            })
        };
        let ((oa, od), (ba, bd)) = (f(on), f(base));
        let steps = self.adapter.steps();
        writeln!(self.frames_csv, "{},{oa},{od},{ba},{bd},{steps}", frame.seq)?;
        self.frames_csv.flush()?;
        let pose = nearest_pose(&self.gt, frame.timestamp)
            .with_context(|| format!("no ground-truth pose for frame {}", frame.seq))?;
        let gray = frame
            .pixels
            .chunks_exact(3)
            .map(|p| 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32)
            .collect();
        Ok(Current {
            seq: frame.seq,
            unit,
            gray,
            depth,
            pose,
            size: (fw, fh),
        })
    }

    /// On keyframes: pick a neighbour, match, build a sample, learn.
    fn maybe_learn(&mut self, cur: &Current) -> Result<()> {
        let a = self.args;
        let is_kf = cur.seq > 0 && (cur.seq as usize).is_multiple_of(a.every.max(1));
        let busy = self.monitor.stopped_at().is_some() || self.adapter.steps() >= a.max_steps;
        if !self.adapt || busy || !is_kf {
            return Ok(());
        }
        // Every keyframe event ages the held-out pairs, also when its pair is gated.
        if let Some(g) = self.guard.as_mut() {
            g.observe(cur.seq);
        }
        // Neighbour: the newest kept frame at least `min_baseline` away (else the oldest).
        let here = cur.pose.translation.vector;
        let far = |k: &&Kept| (k.pose.translation.vector - here).norm() >= a.min_baseline;
        let Some(s) = self.ring.iter().rev().find(far).or(self.ring.front()) else {
            return Ok(());
        };
        let t_s_from_t = s.pose.inverse() * cur.pose;
        let (full, matches) = self.matches(cur, s, &t_s_from_t);
        let (h, w) = self.hw;
        let (mut rgb_t, mut rgb_s) = (Vec::new(), Vec::new());
        to_rgb8(&cur.unit, w * h, &mut rgb_t);
        to_rgb8(&s.unit, w * h, &mut rgb_s);
        let k = self.counts.0;
        let corrupted = self.poison.as_ref().map_or(0, |p| p.corrupted_events);
        let t_t_from_s = poison(a, &mut self.poison, k, cur.seq, t_s_from_t.inverse());
        let poisoned = self.poison.as_ref().map_or(0, |p| p.corrupted_events) > corrupted;
        let seq_s = s.seq;
        let gate_matches: Vec<GateMatch> = full
            .iter()
            .map(|m| GateMatch {
                u_kf: m.u_kf,
                v_kf: m.v_kf,
                depth_kf: 0.0,
                u_nb: m.u_nb,
                v_nb: m.v_nb,
            })
            .collect();
        let verdict = self.gate.as_mut().map(|g| {
            let v = g.judge(&PairEvidence {
                seq_t: cur.seq,
                seq_s,
                keyframe: PoseQuality::default(),
                neighbour: None,
                camera: &self.cam,
                t_t_from_s: &t_t_from_s,
                matches: &gate_matches,
            });
            (v, g.last_epipolar_px())
        });
        let sample = self.builder.build(&PairInputs {
            seq_t: cur.seq,
            seq_s: s.seq,
            camera: &self.ncam,
            rgb_t: &rgb_t,
            rgb_s: &rgb_s,
            depth_t: &cur.depth,
            depth_s: &s.depth,
            classes_t: None,
            instances_t: None,
            instances_s: None,
            matches: &matches,
            t_t_from_s: &t_t_from_s,
        })?;
        if std::env::var_os("ADAPT_DEBUG").is_some() {
            eprintln!(
                "kf {}: {} matches, {:?}, poisoned {poisoned}, gate {:?}",
                cur.seq,
                matches.len(),
                sample.triangulation,
                verdict
            );
        }
        self.counts.0 += 1;
        self.counts.1 += matches.len();
        self.counts.2 += sample.triangulation.accepted;
        let gated = matches!(verdict, Some((Err(_), _)));
        if gated && poisoned {
            self.gated_poisoned += 1;
        }
        if !gated && sample.triangulation.accepted >= 20 {
            // Prequential evidence scores the pair before it is trained on.
            let train = match self.guard.as_mut() {
                Some(g) => g.offer(sample, &self.adapter, &self.net)?,
                None => Some(sample),
            };
            match train {
                Some(s) => self.adapter.push(s)?,
                None => {
                    if let Some(d) = self.diag.as_mut() {
                        d.held_out(cur.seq, &self.last_gt);
                    }
                }
            }
        }
        self.learn(cur.seq)
    }

    /// Epipolar matches at full resolution, returned as they are and in network pixels.
    fn matches(
        &self,
        cur: &Current,
        s: &Kept,
        t_s_from_t: &Isometry3<f64>,
    ) -> (Vec<PixelMatch>, Vec<PixelMatch>) {
        let ((fw, fh), (h, w)) = (cur.size, self.hw);
        let tg = Gray {
            data: &cur.gray,
            w: fw,
            h: fh,
        };
        let sg = Gray {
            data: &s.gray,
            w: fw,
            h: fh,
        };
        let full = epipolar_matches(&self.cam, &tg, &sg, t_s_from_t, &MatchParams::default());
        let (sx, sy) = (w as f32 / fw as f32, h as f32 / fh as f32);
        let m = |u: f32, s: f32| (u + 0.5) * s - 0.5;
        let net = full
            .iter()
            .map(|p| PixelMatch {
                u_kf: m(p.u_kf, sx),
                v_kf: m(p.v_kf, sy),
                u_nb: m(p.u_nb, sx),
                v_nb: m(p.v_nb, sy),
            })
            .collect();
        (full, net)
    }

    fn learn(&mut self, seq: u64) -> Result<()> {
        let trainable = &self.net;
        for _ in 0..self.args.steps_per_keyframe {
            let adapter = &mut self.adapter;
            let Some(rep) = self.net.install(|| adapter.step(trainable))? else {
                break;
            };
            let due = self.guard.as_ref().is_some_and(|g| g.due(rep.step));
            if let (true, Some(d), Some(g), Some(f)) = (
                due,
                self.diag.as_mut(),
                self.guard.as_mut(),
                self.frozen.as_ref(),
            ) {
                d.prepare(g, &self.vars, trainable, f, self.hw)?;
            }
            let guard = match self.guard.as_mut().filter(|_| due) {
                Some(g) => Some(g.check(&mut self.adapter, trainable, rep.step)?),
                None => None,
            };
            if let (Some(r), Some(d), Some(g)) = (&guard, self.diag.as_mut(), self.guard.as_ref()) {
                d.check(r, g, self.hw, self.full_size)?;
            }
            if let Some(g) = &guard {
                eprintln!(
                    "guard step {}: {:?} candidate {:.5} accepted {:.5} frozen {:.5} ({} pairs)",
                    g.step, g.decision, g.candidate, g.accepted, g.frozen, g.holdout
                );
            }
            let row = LossRow {
                keyframe_seq: seq,
                guard,
                ..LossRow::from(&rep)
            };
            let d = self.monitor.on_loss(&row)?;
            if rep.step % 10 == 0 || rep.step <= 3 {
                eprintln!(
                    "step {} frame {seq} loss {:.4} (p {:.4} s {:.4} g {:.4} d {:.4}) {:.0} ms (fwd {:.0} loss {:.0} bwd {:.0}) online AbsRel {:.4} baseline {:.4}",
                    rep.step, rep.loss.total, rep.loss.photometric, rep.loss.smoothness,
                    rep.loss.geometric, rep.loss.depth, rep.step_ms, rep.forward_ms, rep.loss_ms, rep.backward_ms, self.online.mean.abs_rel, self.baseline.mean.abs_rel
                );
            }
            if d.stop {
                break;
            }
        }
        Ok(())
    }

    fn keep(&mut self, cur: Current) {
        self.ring.push_back(Kept {
            seq: cur.seq,
            unit: cur.unit,
            gray: cur.gray,
            depth: cur.depth,
            pose: cur.pose,
        });
        while self.ring.len() > self.args.gap + 1 {
            self.ring.pop_front();
        }
    }

    fn report(mut self, frames: usize) -> Report {
        let _ = self.frames_csv.flush();
        let (kf, nm, nt) = self.counts;
        let times = self.monitor.step_time_ms();
        let poison = self.poison.take().map(|mut p| {
            let change = |on: &DepthSummary, base: &DepthSummary| {
                (base.images > 0 && base.mean.abs_rel > 0.0)
                    .then(|| on.mean.abs_rel / base.mean.abs_rel - 1.0)
            };
            p.during_abs_rel_change = change(&p.during_online, &p.during_baseline);
            p.from_start_abs_rel_change = change(&p.from_start_online, &p.from_start_baseline);
            p
        });
        Report {
            supervision: "dataset ground-truth poses + epipolar NCC matches (no SLAM, no segmenter, no dataset depth in training)",
            frames,
            keyframes: kf,
            steps: self.adapter.steps(),
            stopped_at: self.monitor.stopped_at(),
            online: self.online,
            baseline: self.args.baseline.then_some(self.baseline),
            step_ms_median: times.map(|t| t.0),
            step_ms_p90: times.map(|t| t.1),
            matches_mean: nm as f64 / kf.max(1) as f64,
            triangulated_mean: nt as f64 / kf.max(1) as f64,
            guard: self.guard.as_ref().map(|g| g.counts()),
            gate: self.gate.as_ref().map(|g| {
                let c = g.counts();
                GateSummary {
                    used: c.used,
                    gated: c.gated_total(),
                    gated_by_reason: GateReason::ALL
                        .iter()
                        .map(|&r| (r.name(), c.gated(r)))
                        .collect(),
                    gated_poisoned: self.gated_poisoned,
                }
            }),
            poison,
        }
    }
}
