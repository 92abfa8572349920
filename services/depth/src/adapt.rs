//! The adaptation half of the depth service.
//!
//! The inference loop calls, per frame: [`AdaptHalf::keep_frame`] after inferring (the
//! learner needs the network-resolution image and the depth the frame got), then
//! [`AdaptHalf::between_frames`] before the next inference, which swaps in the newest refiner
//! weights and returns the loss reports to publish. A keyframe event from the SLAM first goes
//! to [`AdaptHalf::admit`], which applies the supervision gate ([`sol_adapt::gate`]: the
//! pair's tracking quality, judged from the keyframe event's quality fields and the
//! neighbour's as remembered from its own keyframe event) and checks that the learner would
//! take it; only then are the pair's frames segmented and the event handed over with
//! [`AdaptHalf::on_keyframe`]. The supervisor's stop command goes to [`AdaptHalf::stop`].
//! Learning runs on its own thread ([`sol_adapt::AdaptWorker`]) with its own copy of
//! R-DepthNet, so inference never waits for a learning step; after a stop the refiners are
//! checkpointed.
#![allow(dead_code)]

use crate::refined::RefinedLatency;
use crate::resume::{CheckpointFiles, LearnState, CHECKPOINT_EVERY_STEPS};
use anyhow::{Context, Result};
use candle_core::{Tensor, Var};
use sol_adapt::gate::{GateMatch, PairEvidence};
use sol_adapt::labels::{FrameLabeller, FrameLabels, FullFrame};
use sol_adapt::phases::{Phase, PhaseTimes};
use sol_adapt::sdd::PixelMatch;
use sol_adapt::{
    AdaptEvent, AdaptJob, AdaptWorker, AdapterParams, GateParams, GateReason, GuardParams,
    GuardReport, PoseQuality, PoseTrust, SampleOptions, SnapshotDepth, SupervisionGate,
    TrainableDepth, WorkerParams,
};
use sol_config::adapt::LEARNER_PACED_WAIT_MS;
use sol_config::SolConfig;
use sol_geometry::camera::PinholeCamera;
use sol_messages::{FeatureMatch, KeyframeHeader, LossReport, TrackingState};
use sol_networks::{AdamState, DepthNet, ImageRef, RefinerState, Segmentation, Segmenter};
use std::collections::VecDeque;
use std::path::Path;

/// The training copy of R-DepthNet as the learner sees it (`[0, 1]` images in, metres out).
pub struct NetLearner {
    /// The network.
    pub net: DepthNet,
    /// Its fresh refiner values (the frozen network) when checkpointed refiners were loaded
    /// over them; `None` = the current values are the fresh ones.
    pub frozen: Option<Vec<Tensor>>,
    /// The optimiser state checkpointed with the reloaded refiners, until the learner's
    /// optimiser takes it.
    pub resumed_optimizer: Option<AdamState>,
    /// The learner's segmenter, until the learner takes it ([`SegmenterLabeller`]).
    pub labeller: Option<SegmenterLabeller>,
}

/// The segmentation network as the learner's [`FrameLabeller`]: labels at the depth
/// network's input resolution (nearest neighbour), as SDD and DCE use them.
pub struct SegmenterLabeller {
    seg: Segmenter,
    segmentation: Segmentation,
    /// The depth network's input size, (width, height).
    net_size: (usize, usize),
}

impl SegmenterLabeller {
    /// Loads the configured segmenter with a kernel pool of `threads` (built on the calling
    /// thread, whose scheduling class its threads inherit).
    pub fn load(
        models_dir: &Path,
        cfg: &sol_config::depth::DepthConfig,
        threads: usize,
        net_size: (usize, usize),
    ) -> Result<Self, String> {
        let seg = Segmenter::load(models_dir, &cfg.segmenter, threads)
            .map_err(|e| format!("loading the segmenter: {e}"))?;
        Ok(Self {
            seg,
            segmentation: Segmentation::default(),
            net_size,
        })
    }
}

impl FrameLabeller for SegmenterLabeller {
    fn label(&mut self, frame: &FullFrame, out: &mut FrameLabels) -> Result<(), String> {
        let img = ImageRef::packed(frame.width, frame.height, frame.layout, &frame.pixels);
        self.seg
            .segment_into(&img, &mut self.segmentation)
            .map_err(|e| e.to_string())?;
        crate::infer::downsample_labels(
            &self.segmentation,
            self.net_size,
            &mut out.classes,
            &mut out.instances,
        );
        Ok(())
    }
}

impl NetLearner {
    /// Loads the network; with `reload`, the checkpointed refiners replace the fresh ones
    /// (whose values are kept as the frozen state for the regression guard).
    /// The segmenter too: the learner labels the frames its jobs carry unlabelled.
    fn load(
        dir: &Path,
        cfg: &sol_config::depth::DepthConfig,
        reload: Option<&Path>,
    ) -> Result<Self, String> {
        let net = DepthNet::load(dir, cfg).map_err(|e| e.to_string())?;
        let (h, w) = net.input_size();
        let labeller = Some(SegmenterLabeller::load(dir, cfg, cfg.threads, (w, h))?);
        let Some(path) = reload else {
            return Ok(Self {
                net,
                frozen: None,
                resumed_optimizer: None,
                labeller,
            });
        };
        let frozen = net
            .refiner_vars()
            .iter()
            .map(|v| v.as_tensor().copy())
            .collect::<candle_core::Result<Vec<_>>>()
            .map_err(|e| format!("copying the fresh refiners: {e}"))?;
        let resumed_optimizer = net
            .load_refiners(path)
            .map_err(|e| format!("reloading {}: {e}", path.display()))?;
        Ok(Self {
            net,
            frozen: Some(frozen),
            resumed_optimizer,
            labeller,
        })
    }
}

/// The network's own implementation (`sol_adapt::refined_net`), plus the frozen refiner
/// values a reloaded learner keeps for the guard.
impl TrainableDepth for NetLearner {
    fn forward_train(&self, images: &Tensor) -> candle_core::Result<Tensor> {
        self.net.forward_train(images)
    }

    fn in_pool(&self, f: &mut (dyn FnMut() + Send)) {
        TrainableDepth::in_pool(&self.net, f)
    }

    fn forward_taped(
        &self,
        images: &Tensor,
    ) -> candle_core::Result<Option<(Tensor, sol_networks::DepthTape)>> {
        TrainableDepth::forward_taped(&self.net, images)
    }

    fn backward_taped(
        &self,
        tape: sol_networks::DepthTape,
        grad: &Tensor,
        grads: &mut candle_core::backprop::GradStore,
    ) -> candle_core::Result<()> {
        TrainableDepth::backward_taped(&self.net, tape, grad, grads)
    }

    fn trainable_vars(&self) -> Vec<Var> {
        self.net.trainable_vars()
    }

    fn frozen_values(&self) -> Option<Vec<Tensor>> {
        self.frozen.clone()
    }
}

impl SnapshotDepth for NetLearner {
    type Snapshot = RefinerState;
    fn snapshot(&self) -> candle_core::Result<RefinerState> {
        self.net
            .refiner_state()
            .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }
    fn take_labeller(&mut self) -> Option<Box<dyn FrameLabeller>> {
        self.labeller
            .take()
            .map(|l| Box::new(l) as Box<dyn FrameLabeller>)
    }

    fn take_resumed_optimizer(&mut self) -> Option<AdamState> {
        self.resumed_optimizer.take()
    }
}

struct Kept {
    seq: u64,
    rgb: Vec<u8>,
    depth: Vec<f32>,
    classes: Vec<u8>,
    instances: Vec<u8>,
}

/// Learner handle, frame buffer and weight swapping of the depth service.
pub struct AdaptHalf {
    worker: AdaptWorker<RefinerState>,
    /// Events received while waiting for a job (handled by the next `between_frames`).
    pending: Vec<AdaptEvent<RefinerState>>,
    /// `adapt.lockstep_wait_for_learning` in lockstep mode.
    wait_for_learning: bool,
    frames: VecDeque<Kept>,
    capacity: usize,
    cam_full: PinholeCamera,
    cam_net: PinholeCamera,
    checkpoint: CheckpointFiles,
    stopped: bool,
    applied_step: u64,
    /// Step of the newest checkpoint written (or resumed from).
    saved_step: u64,
    /// The learner's optimiser state belonging to the applied refiners (checkpointed with
    /// them); `None` before the first snapshot or when the snapshot came without one.
    optimizer: Option<AdamState>,
    gate: SupervisionGate,
    /// Pose quality of recent keyframes (from their own events), to judge neighbours by.
    qualities: VecDeque<(u64, PoseQuality)>,
    gate_matches: Vec<GateMatch>,
    /// Keyframe → first inference with refiners learned from it.
    refined: RefinedLatency,
    /// The learner's newest cumulative time per phase, and the part already counted.
    phases: (PhaseTimes, PhaseTimes),
    /// Frames the learner segmented and frames its jobs left unlabelled, not yet counted.
    labels: (u64, u64),
}

/// Keyframe qualities remembered for judging later pairs' neighbours.
const QUALITY_MEMORY: usize = 256;

/// What became of one keyframe event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyframeOutcome {
    /// Handed to the learner.
    Submitted,
    /// Refused by the supervision gate.
    Gated(GateReason),
    /// The keyframe or its neighbour is no longer buffered.
    NotBuffered,
    /// The learner's queue was full.
    Busy,
    /// Learning has stopped.
    Stopped,
}

/// The gate's view of a keyframe event's pose quality.
fn pose_quality(state: TrackingState, inliers: u32, rmse_px: f32) -> PoseQuality {
    let trust = match state {
        TrackingState::Ok => PoseTrust::Tracked,
        TrackingState::Recovering => PoseTrust::Recovering,
        TrackingState::NotInitialised | TrackingState::RecentlyLost | TrackingState::Lost => {
            PoseTrust::NoPose
        }
    };
    PoseQuality {
        trust,
        inliers,
        reproj_rmse_px: rmse_px as f64,
    }
}

impl AdaptHalf {
    /// Starts the learner: loads a second R-DepthNet (same refiner seed, so both copies start
    /// equal) on the learning thread. `camera` is the full-resolution camera of the frames;
    /// `lockstep` says whether the run is paced by acks (then
    /// `adapt.lockstep_wait_for_learning` applies). With `resume` (a restarted service), the
    /// learner starts from the checkpointed refiners and continues the step count; if that
    /// learning had been stopped, it stays stopped.
    pub fn new(
        cfg: &SolConfig,
        models_dir: &Path,
        camera: PinholeCamera,
        input_hw: (usize, usize),
        checkpoint: CheckpointFiles,
        lockstep: bool,
        resume: Option<&LearnState>,
    ) -> Result<Self> {
        let start_step = resume.map_or(0, |r| r.step);
        let cam_net = camera.resized(input_hw.1 as u32, input_hw.0 as u32);
        let wait_for_learning = lockstep && cfg.adapt.lockstep_wait_for_learning;
        let replay = cfg.adapt.replay_when_idle && !wait_for_learning;
        let params = WorkerParams {
            camera: cam_net,
            adapter: AdapterParams {
                lr: cfg.adapt.initial_lr(wait_for_learning),
                ..AdapterParams::from(&cfg.adapt)
            },
            sample: SampleOptions::from(&cfg.adapt),
            // Free-running with replay: one step per new keyframe, then replay steps that end
            // as soon as the next keyframe is queued, so new keyframes are never starved.
            steps_per_job: if replay {
                1
            } else {
                cfg.adapt.steps_per_keyframe as usize
            },
            queue: 2,
            min_points: 20,
            replay_when_idle: replay,
            start_step,
            guard: GuardParams::from(&cfg.adapt.guard),
        };
        tracing::info!(
            steps_per_keyframe = params.steps_per_job,
            replay = params.replay_when_idle,
            lr = params.adapter.lr,
            wait_for_learning,
            "adaptation learner"
        );
        let (dir, mut depth_cfg) = (models_dir.to_path_buf(), cfg.depth.clone());
        // The learner's kernel pool has its own size in the CPU budget.
        depth_cfg.threads = cfg
            .budget
            .learner_pool(sol_config::budget::available_cores());
        // A learner-paced run waits for the learner: it is on the critical path, not spare.
        let class = if wait_for_learning {
            sol_config::budget::LearnerClass::Normal
        } else {
            cfg.budget.learner_class
        };
        let reload = resume.map(|_| checkpoint.refiners.clone());
        // The learner segments its pairs' frames itself, in its own class; frames the
        // inference side labelled anyway (`depth.labels_every`, `labels_on_keyframes`) come
        // with their labels and are not segmented again.
        let worker = AdaptWorker::spawn(params, move || {
            // On the learner thread, before its kernel pool exists: the pool's threads inherit
            // the class (SCHED_IDLE / nice are per thread on Linux).
            let applied = sol_runtime::sched::apply_learner_class(class);
            match &applied.warning {
                Some(w) => tracing::warn!(class = applied.applied, "learner class: {w}"),
                None => tracing::info!(class = applied.applied, "learner class"),
            }
            NetLearner::load(&dir, &depth_cfg, reload.as_deref())
        })
        .context("spawning the learning thread")?;
        let mut half = Self {
            worker,
            pending: Vec::new(),
            wait_for_learning,
            frames: VecDeque::new(),
            capacity: 64,
            cam_full: camera,
            cam_net,
            checkpoint,
            stopped: false,
            applied_step: start_step,
            saved_step: start_step,
            optimizer: None,
            gate: SupervisionGate::new(GateParams::from(&cfg.adapt.gate)),
            qualities: VecDeque::with_capacity(QUALITY_MEMORY),
            gate_matches: Vec::new(),
            refined: RefinedLatency::new(),
            phases: Default::default(),
            labels: (0, 0),
        };
        if resume.is_some_and(|r| r.stopped) {
            half.stop();
        }
        Ok(half)
    }

    /// Keeps a processed frame for later keyframe pairs: `input` is the network's normalised
    /// planar input (3×H×W), `depth` the depth it got; labels may be empty.
    pub fn keep_frame(
        &mut self,
        net: &DepthNet,
        seq: u64,
        input: &[f32],
        depth: &[f32],
        classes: &[u8],
        instances: &[u8],
    ) {
        if self.stopped {
            return;
        }
        let n = depth.len();
        let norm = net.normalization();
        let mut rgb = vec![0u8; 3 * n];
        for i in 0..n.min(input.len() / 3) {
            for c in 0..3 {
                let v = input[c * n + i] / norm.scale + norm.offset;
                rgb[3 * i + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
        if self.frames.len() == self.capacity {
            self.frames.pop_front();
        }
        self.frames.push_back(Kept {
            seq,
            rgb,
            depth: depth.to_vec(),
            classes: classes.to_vec(),
            instances: instances.to_vec(),
        });
    }

    /// True when frame `seq` is buffered with segmentation labels.
    pub fn has_labels(&self, seq: u64) -> bool {
        self.frames
            .iter()
            .any(|k| k.seq == seq && !k.classes.is_empty())
    }

    /// True when frame `seq` is buffered (labels can still be attached).
    pub fn has_frame(&self, seq: u64) -> bool {
        self.frames.iter().any(|k| k.seq == seq)
    }

    /// Attaches segmentation labels (network resolution) to buffered frame `seq` — for
    /// keyframes segmented after they were kept; false when the frame is no longer buffered.
    pub fn set_labels(&mut self, seq: u64, classes: &[u8], instances: &[u8]) -> bool {
        let Some(k) = self.frames.iter_mut().find(|k| k.seq == seq) else {
            return false;
        };
        k.classes.clear();
        k.classes.extend_from_slice(classes);
        k.instances.clear();
        k.instances.extend_from_slice(instances);
        true
    }

    /// Whether the learner would take keyframe event `h` now: the supervision gate passes,
    /// both frames are buffered and the learner's queue has room. `None` = admitted (label
    /// both frames, then [`AdaptHalf::on_keyframe`]); otherwise what became of the event.
    /// Called once per keyframe event (the gate remembers each keyframe's quality), so that
    /// the segmentation of a pair is only paid for when the learner will use it.
    pub fn admit(
        &mut self,
        h: &KeyframeHeader,
        matches: &[FeatureMatch],
    ) -> Option<KeyframeOutcome> {
        if self.stopped {
            return Some(KeyframeOutcome::Stopped);
        }
        if let Err(reason) = self.judge(h, matches) {
            return Some(KeyframeOutcome::Gated(reason));
        }
        if !(self.has_frame(h.keyframe_seq) && self.has_frame(h.neighbour_seq)) {
            return Some(KeyframeOutcome::NotBuffered);
        }
        if !self.worker.has_room() {
            self.worker.count_dropped();
            return Some(KeyframeOutcome::Busy);
        }
        None
    }

    /// Hands an admitted keyframe event ([`AdaptHalf::admit`]) to the learner; `Busy` when
    /// its queue filled meanwhile, `NotBuffered` when a frame left the buffer. `full` gives
    /// a frame at full resolution by sequence number (the learner segments the frames that
    /// are buffered without labels; see [`sol_adapt::labels`]). With `wait_for_learning`,
    /// an accepted job is waited for (its steps done) before returning; meanwhile
    /// `keep_alive` gets the loss reports of finished steps (to publish them at once, so the
    /// stop rule sees them) and says whether to go on waiting ([`Waiting`]).
    pub fn on_keyframe(
        &mut self,
        h: &KeyframeHeader,
        matches: &[FeatureMatch],
        full: &dyn Fn(u64) -> Option<FullFrame>,
        keep_alive: &mut dyn FnMut(&[LossReport]) -> Waiting,
    ) -> KeyframeOutcome {
        self.refined.on_keyframe(h.keyframe_seq, h.publish_ns);
        let outcome = self.submit_keyframe(h, matches, full);
        if outcome == KeyframeOutcome::Submitted && self.wait_for_learning && !self.stopped {
            self.wait_job(h.keyframe_seq, keep_alive);
        }
        outcome
    }

    /// The supervision gate on one keyframe event (remembering the keyframe's quality for
    /// later pairs that take it as their neighbour).
    fn judge(&mut self, h: &KeyframeHeader, matches: &[FeatureMatch]) -> Result<(), GateReason> {
        let keyframe = pose_quality(h.state, h.inliers, h.reproj_rmse_px);
        let neighbour = self
            .qualities
            .iter()
            .rev()
            .find(|(s, _)| *s == h.neighbour_seq)
            .map(|(_, q)| *q);
        if self.qualities.len() == QUALITY_MEMORY {
            self.qualities.pop_front();
        }
        self.qualities.push_back((h.keyframe_seq, keyframe));
        self.gate_matches.clear();
        self.gate_matches.extend(matches.iter().map(|f| GateMatch {
            u_kf: f.u_kf,
            v_kf: f.v_kf,
            depth_kf: f.depth_kf,
            u_nb: f.u_nb,
            v_nb: f.v_nb,
        }));
        // A relative pose that is not a rigid transform is no valid pose.
        let t_t_from_s = sol_geometry::isometry_from_3x4(&h.t_kf_from_neighbour)
            .map_err(|_| GateReason::NoPose)?;
        let verdict = self.gate.judge(&PairEvidence {
            seq_t: h.keyframe_seq,
            seq_s: h.neighbour_seq,
            keyframe,
            neighbour,
            camera: &self.cam_full,
            t_t_from_s: &t_t_from_s,
            matches: &self.gate_matches,
        });
        let epipolar_px = self.gate.last_epipolar_px().unwrap_or(f64::NAN);
        match verdict {
            Err(reason) => tracing::debug!(
                keyframe = h.keyframe_seq,
                neighbour = h.neighbour_seq,
                reason = reason.name(),
                epipolar_px,
                "keyframe pair gated"
            ),
            Ok(()) => tracing::debug!(
                keyframe = h.keyframe_seq,
                neighbour = h.neighbour_seq,
                epipolar_px,
                "keyframe pair passed the gate"
            ),
        }
        verdict
    }

    /// Used and gated keyframe pairs so far.
    pub fn gate_counts(&self) -> sol_adapt::GateCounts {
        self.gate.counts()
    }

    /// Collects learner events until the job of `keyframe_seq` is done (or learning stops,
    /// or [`LEARNER_PACED_WAIT_MS`] pass, so a stalled learner can never hang the run).
    fn wait_job(
        &mut self,
        keyframe_seq: u64,
        keep_alive: &mut dyn FnMut(&[LossReport]) -> Waiting,
    ) {
        let start = std::time::Instant::now();
        let mut reports = Vec::new();
        let limit = std::time::Duration::from_millis(LEARNER_PACED_WAIT_MS);
        while start.elapsed() < limit {
            match keep_alive(&reports) {
                Waiting::Continue => {}
                Waiting::StopLearning => {
                    self.stop();
                    return;
                }
                Waiting::Shutdown => return,
            }
            reports.clear();
            let Some(ev) = self
                .worker
                .recv_timeout(std::time::Duration::from_millis(100))
            else {
                continue;
            };
            let done = match &ev {
                AdaptEvent::JobDone {
                    keyframe_seq: s, ..
                } => *s == keyframe_seq,
                AdaptEvent::Stopped { .. } => true,
                AdaptEvent::Step {
                    report,
                    keyframe_seq,
                    guard,
                    times,
                } => {
                    self.phases.0 = **times;
                    // Handled here, not by `between_frames`: the step counts here too.
                    self.refined.on_step(*keyframe_seq);
                    reports.push(loss_report(report, *keyframe_seq, guard.as_deref()));
                    false
                }
                _ => false,
            };
            if !matches!(ev, AdaptEvent::Step { .. }) {
                self.pending.push(ev);
            }
            if done {
                keep_alive(&reports);
                return;
            }
        }
        tracing::warn!(keyframe_seq, "stopped waiting for the learner");
    }

    fn submit_keyframe(
        &mut self,
        h: &KeyframeHeader,
        matches: &[FeatureMatch],
        full: &dyn Fn(u64) -> Option<FullFrame>,
    ) -> KeyframeOutcome {
        if self.stopped {
            return KeyframeOutcome::Stopped;
        }
        let find = |s: u64| self.frames.iter().find(|k| k.seq == s);
        let (Some(t), Some(s)) = (find(h.keyframe_seq), find(h.neighbour_seq)) else {
            return KeyframeOutcome::NotBuffered;
        };
        // The gate took only rigid relative poses ([`Self::judge`]).
        let Ok(t_t_from_s) = sol_geometry::isometry_from_3x4(&h.t_kf_from_neighbour) else {
            return KeyframeOutcome::Gated(GateReason::NoPose);
        };
        let sx = self.cam_net.width as f32 / self.cam_full.width as f32;
        let sy = self.cam_net.height as f32 / self.cam_full.height as f32;
        let m = |u: f32, k: f32| (u + 0.5) * k - 0.5;
        let job = AdaptJob {
            seq_t: t.seq,
            seq_s: s.seq,
            rgb_t: t.rgb.clone(),
            rgb_s: s.rgb.clone(),
            depth_t: t.depth.clone(),
            depth_s: s.depth.clone(),
            classes_t: t.classes.clone(),
            instances_t: t.instances.clone(),
            instances_s: s.instances.clone(),
            frame_t: t.classes.is_empty().then(|| full(t.seq)).flatten(),
            frame_s: s.instances.is_empty().then(|| full(s.seq)).flatten(),
            matches: matches
                .iter()
                .map(|f| PixelMatch {
                    u_kf: m(f.u_kf, sx),
                    v_kf: m(f.v_kf, sy),
                    u_nb: m(f.u_nb, sx),
                    v_nb: m(f.v_nb, sy),
                })
                .collect(),
            t_t_from_s,
        };
        match self.worker.submit(job) {
            true => KeyframeOutcome::Submitted,
            false => KeyframeOutcome::Busy,
        }
    }

    /// The supervisor's stop command: no more learning; refiners are checkpointed when the
    /// learner confirms.
    pub fn stop(&mut self) {
        if !self.stopped {
            self.worker.stop();
            self.stopped = true;
        }
    }

    /// Call between two inferences: applies the newest refiner weights to `net` and returns
    /// the loss reports of the steps finished since the last call.
    pub fn between_frames(&mut self, net: &DepthNet) -> Result<Vec<LossReport>> {
        let mut reports = Vec::new();
        let mut newest: Option<(u64, RefinerState, Option<AdamState>)> = None;
        let mut finished = false;
        let mut events = std::mem::take(&mut self.pending);
        events.extend(self.worker.poll());
        for ev in events {
            match ev {
                AdaptEvent::Step {
                    report,
                    keyframe_seq,
                    guard,
                    times,
                } => {
                    self.phases.0 = *times;
                    self.refined.on_step(keyframe_seq);
                    reports.push(loss_report(&report, keyframe_seq, guard.as_deref()));
                }
                AdaptEvent::Weights {
                    step,
                    snapshot,
                    optimizer,
                } => {
                    self.refined.on_snapshot();
                    newest = Some((step, snapshot, optimizer));
                }
                AdaptEvent::Stopped { .. } => finished = true,
                AdaptEvent::Error(e) => tracing::warn!(error = %e, "adaptation job failed"),
                AdaptEvent::JobDone {
                    labelled,
                    labels_missed,
                    ..
                } => {
                    self.labels.0 += u64::from(labelled);
                    self.labels.1 += u64::from(labels_missed);
                }
            }
        }
        if let Some((step, state, optimizer)) = newest {
            let span = sol_trace::span("refiner swap", sol_trace::NO_FRAME);
            net.set_refiner_state(&state)
                .context("swapping adapted refiners")?;
            self.refined.on_swap(|kf| span.flow(kf));
            drop(span);
            self.applied_step = step;
            self.optimizer = optimizer;
        }
        let periodic = self.applied_step >= self.saved_step + CHECKPOINT_EVERY_STEPS;
        if finished || periodic {
            self.checkpoint
                .save(net, self.optimizer.as_ref(), self.applied_step, finished)
                .context("checkpointing the refiners")?;
            self.saved_step = self.applied_step;
            tracing::info!(step = self.applied_step, stopped = finished, path = %self.checkpoint.refiners.display(), "refiners checkpointed");
        }
        Ok(reports)
    }

    /// An inference just ran (inside its trace span): ends the keyframe → refiners path of
    /// the keyframes the current refiners learned from, once each.
    pub fn inferred(&mut self, span: &sol_trace::Span) {
        self.refined.on_inference(|kf| span.flow(kf));
    }

    /// Adds the learner's counters since the last call to `stats`: its time per phase
    /// (`learner_<phase>_{cpu,runqueue,wall}_us`, see [`sol_adapt::phases`]) and the frames
    /// it segmented (`adapt_frames_labelled`) or had to leave unlabelled
    /// (`adapt_labels_missed`).
    pub fn count_learner(&mut self, stats: &mut sol_runtime::service::ServiceStats) {
        for (name, n) in [
            ("adapt_frames_labelled", &mut self.labels.0),
            ("adapt_labels_missed", &mut self.labels.1),
        ] {
            if *n > 0 {
                stats.add(name, std::mem::take(n));
            }
        }
        let (now, counted) = &mut self.phases;
        if now == counted {
            return;
        }
        let us = |ns: u64| ns / 1000;
        for p in Phase::ALL {
            let (a, b) = (now.get(p), counted.get(p));
            for (what, x, y) in [
                ("cpu", a.cpu_ns, b.cpu_ns),
                ("runqueue", a.runqueue_ns, b.runqueue_ns),
                ("wall", a.wall_ns, b.wall_ns),
            ] {
                let d = us(x).saturating_sub(us(y));
                if d > 0 {
                    stats.add(&format!("learner_{}_{what}_us", p.name()), d);
                }
            }
        }
        *counted = *now;
    }

    /// Learning steps whose weights the inference network now uses.
    pub fn applied_step(&self) -> u64 {
        self.applied_step
    }

    /// True once learning was stopped (stop rule or end of run).
    pub fn stopped(&self) -> bool {
        self.stopped
    }
}

/// What [`AdaptHalf::on_keyframe`]'s caller wants while it waits for learning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waiting {
    /// Keep waiting.
    Continue,
    /// The supervisor sent StopLearning: stop the learner now (within one step).
    StopLearning,
    /// The service is shutting down: stop waiting.
    Shutdown,
}

/// The loss-report message of one learning step (with the guard's check after it, if any).
fn loss_report(
    r: &sol_adapt::StepReport,
    keyframe_seq: u64,
    guard: Option<&GuardReport>,
) -> LossReport {
    let (val_candidate, val_accepted, val_frozen, code, holdout, evidence) = match guard {
        Some(g) => (
            g.candidate,
            g.accepted,
            g.frozen,
            g.decision.code(),
            g.holdout as u32,
            g.evidence as u32,
        ),
        None => (f64::NAN, f64::NAN, f64::NAN, 0, 0, 0),
    };
    let counts = guard.map(|g| g.counts).unwrap_or_default();
    let count = |n: u64| u32::try_from(n).unwrap_or(u32::MAX);
    LossReport {
        held_out: count(counts.held_out),
        held_out_on_demand: count(counts.held_out_on_demand),
        expired: count(counts.expired),
        stale: count(counts.stale),
        scored: count(counts.scored),
        evidence,
        val_candidate,
        val_accepted,
        val_frozen,
        guard: code,
        holdout,
        step: r.step,
        loss: r.loss,
        lr: r.lr,
        step_ms: r.step_ms,
        keyframe_seq,
        ..Default::default()
    }
}
