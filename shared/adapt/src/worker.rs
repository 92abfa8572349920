//! The learning thread of the depth service: it owns a *training copy* of the network, turns
//! keyframe jobs into samples, runs learning steps, and hands back loss reports and refiner
//! snapshots. With the regression guard ([`crate::guard`]) on, snapshots are sent only at
//! the guard's checks and always hold the *accepted* refiners (never an unjudged or rejected
//! candidate), so whatever the service swaps in or checkpoints has passed validation.
//! The inference thread never waits for it: jobs are offered with a bounded
//! `try_send` (dropped when the learner is busy) and snapshots are applied between two
//! inferences by the caller (`set_refiner_state` on R-DepthNet).

use crate::adapter::{Adapter, AdapterParams, StepReport, TrainableDepth};
use crate::guard::{GuardDecision, GuardParams, GuardReport, RegressionGuard};
use crate::labels::{FrameLabeller, FullFrame, LabelCache};
use crate::phases::{Phase, PhaseClock, PhaseTimes};
use crate::sample::{PairInputs, SampleBuilder, SampleOptions};
use crate::sdd::PixelMatch;
use candle_core::Device;
use nalgebra::Isometry3;
use sol_geometry::camera::PinholeCamera;
use sol_networks::AdamState;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

/// A network whose refiner weights can be exported for the inference copy.
pub trait SnapshotDepth: TrainableDepth {
    /// The exported refiner weights (e.g. `sol_networks::RefinerState`).
    type Snapshot: Send + 'static;
    /// Copies the current refiner weights out.
    fn snapshot(&self) -> candle_core::Result<Self::Snapshot>;
    /// The optimiser state checkpointed with the refiners this network was loaded from (a
    /// restarted learner), handed over once to the learner's optimiser; `None` = fresh.
    fn take_resumed_optimizer(&mut self) -> Option<AdamState> {
        None
    }
    /// The segmenter that labels the full-resolution frames a job carries
    /// ([`AdaptJob::frame_t`]), handed over once to the learner; `None` = jobs come labelled
    /// (or unlabelled: SDD then uses one class and DCE no instances).
    fn take_labeller(&mut self) -> Option<Box<dyn FrameLabeller>> {
        None
    }
}

/// An owned keyframe pair (network resolution), as the service assembles it from its frame
/// buffer and the SLAM's keyframe event.
#[derive(Debug, Clone, Default)]
pub struct AdaptJob {
    /// Keyframe sequence number.
    pub seq_t: u64,
    /// Neighbour sequence number.
    pub seq_s: u64,
    /// Keyframe RGB8, interleaved.
    pub rgb_t: Vec<u8>,
    /// Neighbour RGB8, interleaved.
    pub rgb_s: Vec<u8>,
    /// Inference depth of the keyframe.
    pub depth_t: Vec<f32>,
    /// Inference depth of the neighbour.
    pub depth_s: Vec<f32>,
    /// Semantic classes of the keyframe (empty = none).
    pub classes_t: Vec<u8>,
    /// Instance ids of the keyframe (empty = none).
    pub instances_t: Vec<u8>,
    /// Instance ids of the neighbour (empty = none).
    pub instances_s: Vec<u8>,
    /// The keyframe at full resolution, for the learner to segment when `classes_t` is
    /// empty (see [`crate::labels`]); `None` = not available.
    pub frame_t: Option<FullFrame>,
    /// The neighbour at full resolution, for the learner to segment when `instances_s` is
    /// empty and it did not label that frame already.
    pub frame_s: Option<FullFrame>,
    /// Matches in network-resolution pixels.
    pub matches: Vec<PixelMatch>,
    /// Neighbour camera → keyframe camera (SLAM units).
    pub t_t_from_s: Isometry3<f64>,
}

/// What the learner reports.
#[derive(Debug)]
pub enum AdaptEvent<S> {
    /// One learning step finished.
    Step {
        /// Its losses and timing.
        report: StepReport,
        /// The keyframe whose job triggered it.
        keyframe_seq: u64,
        /// The regression guard's check after this step, if one ran (boxed: the other
        /// events stay small).
        guard: Option<Box<GuardReport>>,
        /// The learner's time per phase since it started, up to and including this step
        /// and its check (boxed: the other events stay small).
        times: Box<PhaseTimes>,
    },
    /// New refiner weights to swap into the inference network.
    Weights {
        /// Learning steps behind these weights.
        step: u64,
        /// The weights.
        snapshot: S,
        /// The optimiser state these weights belong to, for a checkpoint (with the guard:
        /// the state taken when they were accepted); `None` = fresh moments (nothing accepted
        /// yet, or just rolled back), which is what a restart from them then starts with.
        optimizer: Option<AdamState>,
    },
    /// Learning stopped (stop command); the last `Weights` are final: checkpoint them.
    Stopped {
        /// Steps done.
        steps: u64,
    },
    /// A job failed (bad input); learning continues with the next job.
    Error(String),
    /// A job was handled (sample buffered or rejected, its steps run): what a caller that
    /// waits for learning (`adapt.lockstep_wait_for_learning`) waits for.
    JobDone {
        /// The job's keyframe.
        keyframe_seq: u64,
        /// Steps run for this job (0 while the buffer holds less than a batch or the pair
        /// had too few triangulated points).
        steps: usize,
        /// Frames of the job the learner segmented (0–2).
        labelled: u32,
        /// Frames of the job that stayed without labels: neither labelled by the caller,
        /// nor carried at full resolution, nor labelled earlier by the learner.
        labels_missed: u32,
    },
}

/// Settings of the learner.
#[derive(Debug, Clone)]
pub struct WorkerParams {
    /// Camera at the network resolution.
    pub camera: PinholeCamera,
    /// Optimiser, schedule and loss.
    pub adapter: AdapterParams,
    /// SDD/DCE variant.
    pub sample: SampleOptions,
    /// Learning steps per accepted job.
    pub steps_per_job: usize,
    /// Jobs waiting at most (further jobs are dropped, never block the caller).
    pub queue: usize,
    /// Jobs with fewer triangulated points are not added to the buffer.
    pub min_points: usize,
    /// Between jobs, keep taking steps on the buffered samples (experience replay) instead of
    /// idling; the learner then uses whatever CPU time it gets.
    pub replay_when_idle: bool,
    /// Steps already taken by an earlier instance of this learner (a restarted service that
    /// reloaded its refiners): step numbers and the learning-rate schedule continue from here.
    pub start_step: u64,
    /// The regression guard (disabled: every job's weights are published, as before).
    pub guard: GuardParams,
}

enum Command {
    Job(Box<AdaptJob>),
    Stop,
}

/// Handle on the learning thread.
pub struct AdaptWorker<S> {
    tx: Option<SyncSender<Command>>,
    rx: Receiver<AdaptEvent<S>>,
    handle: Option<JoinHandle<()>>,
    dropped: u64,
    /// Set by [`AdaptWorker::stop`]; the learner checks it before every step, so a stop
    /// lands within one step even in the middle of a job's steps.
    stop_flag: Arc<AtomicBool>,
    /// Jobs submitted and not yet taken by the learner (it decrements on taking one).
    queued: Arc<AtomicUsize>,
    /// The queue's capacity (`WorkerParams::queue`, at least 1).
    capacity: usize,
}

impl<S: Send + 'static> AdaptWorker<S> {
    /// Starts the thread; `make_net` builds the training copy of the network on it.
    pub fn spawn<N, F>(params: WorkerParams, make_net: F) -> std::io::Result<Self>
    where
        N: SnapshotDepth<Snapshot = S>,
        F: FnOnce() -> Result<N, String> + Send + 'static,
    {
        let capacity = params.queue.max(1);
        let (tx, job_rx) = mpsc::sync_channel(capacity);
        let (ev_tx, rx) = mpsc::channel();
        let stop_flag = Arc::new(AtomicBool::new(false));
        let queued = Arc::new(AtomicUsize::new(0));
        let jobs = JobQueue {
            rx: job_rx,
            queued: queued.clone(),
        };
        let flag = stop_flag.clone();
        let handle = std::thread::Builder::new()
            .name("sol-adapt".into())
            .spawn(move || learner(params, make_net, jobs, ev_tx, flag))?;
        Ok(Self {
            tx: Some(tx),
            rx,
            handle: Some(handle),
            dropped: 0,
            stop_flag,
            queued,
            capacity,
        })
    }

    /// Offers a job; returns false (and counts it) when the learner is busy or gone.
    pub fn submit(&mut self, job: AdaptJob) -> bool {
        let ok = match &self.tx {
            Some(tx) => {
                // Counted before sending, so the learner's decrement on taking it can never
                // come first.
                self.queued.fetch_add(1, Ordering::SeqCst);
                match tx.try_send(Command::Job(Box::new(job))) {
                    Ok(()) => true,
                    Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                        self.queued.fetch_sub(1, Ordering::SeqCst);
                        false
                    }
                }
            }
            None => false,
        };
        self.dropped += (!ok) as u64;
        ok
    }

    /// True when a job submitted now would be queued (the learner runs and its queue is not
    /// full): lets the caller skip preparing a job (e.g. segmenting its frames) that
    /// [`AdaptWorker::submit`] would drop.
    pub fn has_room(&self) -> bool {
        self.tx.is_some()
            && !self.handle.as_ref().is_none_or(|h| h.is_finished())
            && self.queued.load(Ordering::SeqCst) < self.capacity
    }

    /// Counts a job the caller did not submit because [`AdaptWorker::has_room`] said no (it
    /// is dropped all the same, only earlier).
    pub fn count_dropped(&mut self) {
        self.dropped += 1;
    }

    /// Jobs dropped because the learner was busy.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Asks the learner to stop learning (after its current step).
    pub fn stop(&self) {
        self.stop_flag.store(true, Ordering::SeqCst);
        if let Some(tx) = &self.tx {
            // A full queue is fine: Stop is sent blocking so it is never lost.
            let _ = tx.send(Command::Stop);
        }
    }

    /// Events available now, without waiting.
    pub fn poll(&self) -> Vec<AdaptEvent<S>> {
        self.rx.try_iter().collect()
    }

    /// Waits up to `timeout` for one event.
    pub fn recv_timeout(&self, timeout: std::time::Duration) -> Option<AdaptEvent<S>> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// Closes the job queue and joins the thread; returns the remaining events.
    pub fn shutdown(mut self) -> Vec<AdaptEvent<S>> {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        self.rx.try_iter().collect()
    }
}

/// `None` for an empty optional map.
fn opt(v: &[u8]) -> Option<&[u8]> {
    (!v.is_empty()).then_some(v)
}

/// The learner's end of the job queue: taking a job counts it out of
/// [`AdaptWorker::has_room`]'s tally.
struct JobQueue {
    rx: Receiver<Command>,
    queued: Arc<AtomicUsize>,
}

impl JobQueue {
    fn taken(&self, c: Command) -> Command {
        if matches!(c, Command::Job(_)) {
            // The count rose (in submit) before the job was sent, so this never goes below 0.
            self.queued.fetch_sub(1, Ordering::SeqCst);
        }
        c
    }

    fn try_recv(&self) -> Result<Command, TryRecvError> {
        self.rx.try_recv().map(|c| self.taken(c))
    }

    fn recv(&self) -> Result<Command, mpsc::RecvError> {
        self.rx.recv().map(|c| self.taken(c))
    }
}

fn learner<N, F, S>(
    params: WorkerParams,
    make_net: F,
    jobs: JobQueue,
    events: mpsc::Sender<AdaptEvent<S>>,
    stop_flag: Arc<AtomicBool>,
) where
    N: SnapshotDepth<Snapshot = S>,
    F: FnOnce() -> Result<N, String>,
{
    type Setup<N> = (
        N,
        Adapter,
        SampleBuilder,
        Option<RegressionGuard>,
        Option<Box<dyn FrameLabeller>>,
    );
    let setup = || -> Result<Setup<N>, String> {
        let mut net = make_net()?;
        let resumed = net.take_resumed_optimizer();
        let labeller = net.take_labeller();
        let c = &params.camera;
        let mut adapter = Adapter::new(
            params.adapter,
            [c.fx, c.fy, c.cx, c.cy],
            c.width as usize,
            c.height as usize,
            net.trainable_vars(),
            &Device::Cpu,
        )
        .map_err(|e| e.to_string())?
        .resumed_at(params.start_step);
        if let Some(state) = resumed {
            // A checkpoint whose moments do not fit is reported; learning goes on with fresh
            // moments rather than not at all.
            match adapter.restore_optimizer(&state) {
                // At the level of the service's own "resuming" line: both say a restart.
                Ok(()) => tracing::warn!(
                    adam_step = state.step,
                    "resuming: optimiser moments restored from the checkpoint"
                ),
                Err(e) => {
                    let _ = events.send(AdaptEvent::Error(format!(
                        "checkpointed optimiser state not restored: {e}"
                    )));
                }
            }
        }
        let builder = SampleBuilder::new(params.sample).map_err(|e| e.to_string())?;
        let guard = match params.guard.enabled {
            true => Some(
                RegressionGuard::new(params.guard, adapter.vars(), net.frozen_values())
                    .map_err(|e| e.to_string())?
                    .starting_at(adapter.steps()),
            ),
            false => None,
        };
        Ok((net, adapter, builder, guard, labeller))
    };
    let (net, mut adapter, mut builder, mut guard, labeller) = match setup() {
        Ok(x) => x,
        Err(e) => {
            let _ = events.send(AdaptEvent::Error(format!("learner setup: {e}")));
            return;
        }
    };
    let mut lp = LearnerLoop {
        params: &params,
        net: &net,
        adapter: &mut adapter,
        builder: &mut builder,
        guard: guard.as_mut(),
        events: &events,
        stop_flag: &stop_flag,
        labeller,
        labels: LabelCache::default(),
        // After setup: the network's pool threads exist now.
        clock: PhaseClock::for_this_thread(),
    };
    loop {
        let replay = params.replay_when_idle && !stop_flag.load(Ordering::SeqCst);
        let cmd = if replay && lp.adapter.ready() {
            match jobs.try_recv() {
                Ok(c) => Some(c),
                Err(TryRecvError::Empty) => None,
                Err(TryRecvError::Disconnected) => return,
            }
        } else {
            lp.clock.enter(Phase::Idle);
            let got = jobs.recv();
            lp.clock.enter(Phase::Other);
            match got {
                Ok(c) => Some(c),
                Err(_) => return,
            }
        };
        match cmd {
            None => {
                let seq = lp.adapter.newest_seq().unwrap_or(0);
                if lp.step(seq) {
                    lp.send_weights();
                } else {
                    // A failing replay step must not spin; the next job may fix the batch.
                    lp.clock.enter(Phase::Idle);
                    std::thread::sleep(std::time::Duration::from_millis(50));
                    lp.clock.enter(Phase::Other);
                }
            }
            Some(Command::Stop) => {
                let _ = events.send(AdaptEvent::Stopped {
                    steps: lp.adapter.steps(),
                });
                return;
            }
            Some(Command::Job(job)) => lp.job(&job),
        }
    }
}

/// The learner's state while it runs (one job or one replay step at a time).
struct LearnerLoop<'a, N: SnapshotDepth> {
    params: &'a WorkerParams,
    net: &'a N,
    adapter: &'a mut Adapter,
    builder: &'a mut SampleBuilder,
    guard: Option<&'a mut RegressionGuard>,
    events: &'a mpsc::Sender<AdaptEvent<N::Snapshot>>,
    stop_flag: &'a AtomicBool,
    /// Segments the frames jobs carry unlabelled.
    labeller: Option<Box<dyn FrameLabeller>>,
    /// Labels of the frames segmented last (a keyframe is the next pair's neighbour).
    labels: LabelCache,
    /// Time per phase of this loop.
    clock: PhaseClock,
}

impl<N: SnapshotDepth> LearnerLoop<'_, N> {
    /// Builds the job's sample (segmenting its frames first if they came unlabelled), buffers
    /// it, runs `steps_per_job` steps, reports `JobDone`.
    fn job(&mut self, job: &AdaptJob) {
        self.clock.enter(Phase::Sample);
        let (mut labelled, mut labels_missed) = (0, 0);
        // The job's own labels win; otherwise the learner's (kept, or segmented now).
        let mut own = |seq: u64, given: bool, frame: &Option<FullFrame>| -> bool {
            if given {
                return false;
            }
            let Some(labeller) = self.labeller.as_deref_mut() else {
                labels_missed += 1;
                return false;
            };
            // Traced only when a segmentation may run (not for labels the cache holds).
            let span = self
                .labels
                .get(seq)
                .is_none()
                .then(|| sol_trace::span("segmentation", seq));
            let mut made = false;
            let got = self
                .labels
                .get_or_label(seq, frame.as_ref(), labeller, &mut made)
                .map(|l| l.is_some());
            drop(span);
            labelled += u32::from(made);
            match got {
                Ok(found) => {
                    labels_missed += u32::from(!found);
                    found
                }
                Err(e) => {
                    labels_missed += 1;
                    let _ = self
                        .events
                        .send(AdaptEvent::Error(format!("segmenting frame {seq}: {e}")));
                    false
                }
            }
        };
        let mine_t = own(job.seq_t, !job.classes_t.is_empty(), &job.frame_t);
        let mine_s = own(job.seq_s, !job.instances_s.is_empty(), &job.frame_s);
        // Both are kept: the cache holds more than the two frames of one pair.
        let labels_t = self.labels.get(job.seq_t).filter(|_| mine_t);
        let labels_s = self.labels.get(job.seq_s).filter(|_| mine_s);
        let inputs = PairInputs {
            seq_t: job.seq_t,
            seq_s: job.seq_s,
            camera: &self.params.camera,
            rgb_t: &job.rgb_t,
            rgb_s: &job.rgb_s,
            depth_t: &job.depth_t,
            depth_s: &job.depth_s,
            classes_t: opt(labels_t.map_or(&job.classes_t, |l| &l.classes)),
            instances_t: opt(labels_t.map_or(&job.instances_t, |l| &l.instances)),
            instances_s: opt(labels_s.map_or(&job.instances_s, |l| &l.instances)),
            matches: &job.matches,
            t_t_from_s: &job.t_t_from_s,
        };
        let min_points = self.params.min_points;
        let span = sol_trace::span("learning sample", job.seq_t);
        span.flow(job.seq_t);
        let built = self.builder.build(&inputs);
        drop(span);
        // Every job ages the held-out pairs (frames since the newest keyframe), whether its
        // pair is used or not; pairs the gate refused never come here, but the next job's
        // keyframe number counts the frames they spanned.
        if let Some(g) = self.guard.as_deref_mut() {
            g.observe(job.seq_t);
        }
        let result = built.and_then(|s| {
            let accepted = s.triangulation.accepted >= min_points;
            let t = &s.triangulation;
            tracing::debug!(
                keyframe = job.seq_t,
                neighbour = job.seq_s,
                matches = job.matches.len(),
                accepted = t.accepted,
                low_parallax = t.low_parallax,
                reprojection = t.reprojection,
                depth_outlier = t.depth_outlier,
                learned = accepted,
                "keyframe pair triangulated"
            );
            if accepted {
                // A held-out pair is never trained on; the job's steps still run on the
                // buffer, so the step cadence does not depend on the guard.
                // Prequential evidence scores the pair first (no state has trained on it).
                let train = match self.guard.as_deref_mut() {
                    Some(g) => g.offer(s, self.adapter, self.net)?,
                    None => Some(s),
                };
                if let Some(s) = train {
                    self.adapter.push(s)?;
                }
            }
            Ok(accepted)
        });
        self.clock.enter(Phase::Other);
        let mut steps = 0;
        match result {
            Err(e) => {
                let _ = self
                    .events
                    .send(AdaptEvent::Error(format!("keyframe {}: {e}", job.seq_t)));
            }
            Ok(accepted) => {
                while accepted && steps < self.params.steps_per_job && self.step(job.seq_t) {
                    steps += 1;
                }
                if steps > 0 {
                    self.send_weights();
                }
            }
        }
        let _ = self.events.send(AdaptEvent::JobDone {
            keyframe_seq: job.seq_t,
            steps,
            labelled,
            labels_missed,
        });
    }

    /// One learning step; false when none ran (buffer not ready, or an error, reported).
    fn step(&mut self, keyframe_seq: u64) -> bool {
        if self.stop_flag.load(Ordering::SeqCst) {
            return false;
        }
        let start = sol_trace::now_ns();
        self.clock.enter(Phase::Step);
        let stepped = self.adapter.step(self.net);
        self.clock.enter(Phase::Other);
        match stepped {
            Ok(Some(report)) => {
                tracing::debug!(
                    step = report.step,
                    images = report.images,
                    forward_ms = report.forward_ms,
                    loss_ms = report.loss_ms,
                    backward_ms = report.backward_ms,
                    "learning step"
                );
                // Traced only when a step ran (not for a buffer short of a batch).
                let dur = sol_trace::now_ns().saturating_sub(start);
                sol_trace::record_with_flow(
                    "learning step",
                    keyframe_seq,
                    start,
                    dur,
                    keyframe_seq,
                );
                self.clock.enter(Phase::Guard);
                let guard = self.check(report.step);
                // The snapshot after a check is charged to the guard too, in the next
                // step's cumulative times (this event goes first, as the weights follow it).
                self.clock.enter(Phase::Guard);
                let _ = self.events.send(AdaptEvent::Step {
                    report,
                    keyframe_seq,
                    guard: guard.map(Box::new),
                    times: Box::new(self.clock.totals()),
                });
                if let Some(g) = guard {
                    self.send_guarded_weights(g.decision);
                }
                self.clock.enter(Phase::Other);
                true
            }
            Ok(None) => false,
            Err(e) => {
                let _ = self.events.send(AdaptEvent::Error(format!("step: {e}")));
                false
            }
        }
    }

    /// The guard's check after `step`, if one is due (a failing check is reported and skipped).
    fn check(&mut self, step: u64) -> Option<GuardReport> {
        let g = self.guard.as_deref_mut().filter(|g| g.due(step))?;
        let _span = sol_trace::span("guard check", sol_trace::NO_FRAME);
        match g.check(self.adapter, self.net, step) {
            Ok(r) => {
                tracing::debug!(step, decision = ?r.decision, candidate = r.candidate,
                    accepted = r.accepted, frozen = r.frozen, "regression guard");
                Some(r)
            }
            Err(e) => {
                let _ = self.events.send(AdaptEvent::Error(format!("guard: {e}")));
                None
            }
        }
    }

    /// After a check: the accepted refiners (the training copy itself unless the candidate is
    /// still waiting to be judged or pending, then the accepted values swapped in for the
    /// snapshot).
    fn send_guarded_weights(&mut self, decision: GuardDecision) {
        let (snap, optimizer) = match (decision, self.guard.as_deref_mut()) {
            (GuardDecision::Waiting | GuardDecision::Pending, Some(g)) => {
                let net = self.net;
                let snap = g
                    .with_accepted(self.adapter.vars(), || net.snapshot())
                    .map_err(|e| e.to_string())
                    .and_then(|r| r.map_err(|e| e.to_string()));
                (snap, g.accepted_optimizer().cloned())
            }
            // Accepted or rolled back: the training copy is the accepted state and the
            // optimiser's moments are its own (fresh after a roll-back).
            _ => (
                self.net.snapshot().map_err(|e| e.to_string()),
                self.optimizer_state(),
            ),
        };
        self.send_snapshot(snap, optimizer);
    }

    /// The optimiser state for a checkpoint (a failure is reported; the weights still go).
    fn optimizer_state(&self) -> Option<AdamState> {
        match self.adapter.optimizer_state() {
            Ok(s) => Some(s),
            Err(e) => {
                let _ = self
                    .events
                    .send(AdaptEvent::Error(format!("optimiser state: {e}")));
                None
            }
        }
    }

    fn send_snapshot(&self, snap: Result<N::Snapshot, String>, optimizer: Option<AdamState>) {
        let ev = match snap {
            Ok(snapshot) => AdaptEvent::Weights {
                step: self.adapter.steps(),
                snapshot,
                optimizer,
            },
            Err(e) => AdaptEvent::Error(format!("snapshot: {e}")),
        };
        let _ = self.events.send(ev);
    }

    /// Unguarded learning publishes every state; with the guard only its checks publish.
    fn send_weights(&mut self) {
        if self.guard.is_some() {
            return;
        }
        let snap = self.net.snapshot().map_err(|e| e.to_string());
        let optimizer = self.optimizer_state();
        self.send_snapshot(snap, optimizer);
    }
}

#[cfg(test)]
mod tests;
