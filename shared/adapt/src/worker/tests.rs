use super::*;
use crate::test_util::{plane_matches, render, Slant, H, W};
use nalgebra::Translation3;
use std::time::Duration;

fn unguarded() -> GuardParams {
    GuardParams {
        enabled: false,
        ..Default::default()
    }
}

/// What a `JobDone` event said.
struct Done {
    keyframe_seq: u64,
    steps: usize,
    labelled: u32,
    labels_missed: u32,
}

/// Waits (30 s at most) for the `JobDone` of the job just submitted; an error event fails the
/// test.
fn submitted_job_done<S: Send + 'static>(w: &AdaptWorker<S>) -> Done {
    loop {
        match w
            .recv_timeout(Duration::from_secs(30))
            .expect("learner stalled")
        {
            AdaptEvent::JobDone {
                keyframe_seq,
                steps,
                labelled,
                labels_missed,
            } => {
                return Done {
                    keyframe_seq,
                    steps,
                    labelled,
                    labels_missed,
                }
            }
            AdaptEvent::Error(e) => panic!("{e}"),
            _ => {}
        }
    }
}

/// The unguarded learners' settings (lr 2e-2, an 8-sample buffer, 10 points a pair) with
/// `steps_per_job` steps per job, a queue of `queue` jobs and replay on or off.
fn unguarded_params(
    cam: PinholeCamera,
    steps_per_job: usize,
    queue: usize,
    replay_when_idle: bool,
) -> WorkerParams {
    WorkerParams {
        camera: cam,
        adapter: AdapterParams {
            lr: 2e-2,
            buffer_size: 8,
            ..Default::default()
        },
        sample: SampleOptions::default(),
        steps_per_job,
        queue,
        min_points: 10,
        start_step: 0,
        replay_when_idle,
        guard: unguarded(),
    }
}

fn job(cam: &PinholeCamera, k: u64) -> AdaptJob {
    let tx = 0.15 + 0.02 * k as f64;
    AdaptJob {
        seq_t: k + 1,
        seq_s: 0,
        rgb_t: render(cam, tx),
        rgb_s: render(cam, 0.0),
        depth_t: vec![1.0; H * W],
        depth_s: vec![1.0; H * W],
        matches: plane_matches(cam, tx),
        t_t_from_s: Isometry3::from_parts(Translation3::new(-tx, 0.0, 0.0), Default::default()),
        ..Default::default()
    }
}

/// Jobs in, steps and weight snapshots out; the stop command ends learning; a bad job
/// yields an error event without killing the learner.
#[test]
fn learner_thread_reports_steps_weights_and_stops() {
    let cam = PinholeCamera::new(30.0, 30.0, 15.5, 11.5, W as u32, H as u32).unwrap();
    let params = unguarded_params(cam, 2, 16, false);
    let mut w = AdaptWorker::spawn(params, || Ok(Slant::new(0.4))).unwrap();
    let mut bad = job(&cam, 0);
    bad.rgb_t.truncate(5);
    assert!(w.submit(bad));
    for k in 0..6 {
        assert!(w.submit(job(&cam, k)));
    }
    let (mut steps, mut last_weights, mut errors) = (0, None, 0);
    let mut step_wall = 0;
    while steps < 6 {
        match w
            .recv_timeout(Duration::from_secs(30))
            .expect("learner stalled")
        {
            AdaptEvent::Step { report, times, .. } => {
                steps += 1;
                assert_eq!(report.step, steps);
                // Every step is charged to the step phase, after the samples it needed.
                let (st, sa) = (times.get(Phase::Step), times.get(Phase::Sample));
                assert!(st.wall_ns > step_wall, "{times:?}");
                assert!(sa.wall_ns > 0, "{times:?}");
                step_wall = st.wall_ns;
            }
            AdaptEvent::Weights { step, snapshot, .. } => last_weights = Some((step, snapshot)),
            AdaptEvent::Error(_) => errors += 1,
            AdaptEvent::Stopped { .. } => panic!("not stopped yet"),
            AdaptEvent::JobDone { .. } => {}
        }
    }
    w.stop();
    let rest = w.shutdown();
    assert_eq!(errors, 1, "the truncated job is reported");
    assert!(rest.iter().any(|e| matches!(e, AdaptEvent::Stopped { .. })));
    let (step, c) = rest
        .into_iter()
        .filter_map(|e| match e {
            AdaptEvent::Weights { step, snapshot, .. } => Some((step, snapshot)),
            _ => None,
        })
        .next_back()
        .or(last_weights)
        .unwrap();
    assert!(step >= 6);
    assert!(c[1] < 0.4, "the slant moved towards 0: {c:?}");
}

/// Each job ends with `JobDone` (with its step count); without replay the learner runs
/// exactly `steps_per_job` per job, with replay it keeps stepping on its buffer between jobs.
#[test]
fn job_done_counts_steps_and_replay_keeps_learning() {
    let cam = PinholeCamera::new(30.0, 30.0, 15.5, 11.5, W as u32, H as u32).unwrap();
    for replay in [false, true] {
        let params = unguarded_params(cam, 3, 16, replay);
        let mut w = AdaptWorker::spawn(params, || Ok(Slant::new(0.4))).unwrap();
        let mut done = Vec::new();
        for k in 0..5 {
            assert!(w.submit(job(&cam, k)));
            let d = submitted_job_done(&w);
            done.push((d.keyframe_seq, d.steps));
        }
        // The batch (4) is complete from the 4th job on.
        assert_eq!(done, vec![(1, 0), (2, 0), (3, 0), (4, 3), (5, 3)]);
        std::thread::sleep(Duration::from_millis(300));
        w.stop();
        let steps = w
            .shutdown()
            .iter()
            .filter(|e| matches!(e, AdaptEvent::Step { .. }))
            .count();
        if replay {
            assert!(steps > 0, "replay steps while idle");
        } else {
            assert_eq!(steps, 0, "no steps without jobs");
        }
    }
}

/// The guarded learners' settings (2-pair batches, 2 steps per job, no replay) with `guard`.
fn guarded_params(cam: PinholeCamera, guard: GuardParams) -> WorkerParams {
    WorkerParams {
        camera: cam,
        adapter: AdapterParams {
            lr: 2e-2,
            batch_size: 2,
            buffer_size: 8,
            ..Default::default()
        },
        sample: SampleOptions::default(),
        steps_per_job: 2,
        queue: 16,
        min_points: 10,
        start_step: 0,
        replay_when_idle: false,
        guard,
    }
}

/// With the guard on: every 2nd job is held out (never trained on), weights come only with
/// the checks (every 2 steps), and every published snapshot is the accepted state: the frozen
/// slant while waiting for held-out pairs, later only states that scored better on them.
#[test]
fn guarded_learner_publishes_only_checked_states() {
    let cam = PinholeCamera::new(30.0, 30.0, 15.5, 11.5, W as u32, H as u32).unwrap();
    let params = guarded_params(
        cam,
        GuardParams {
            enabled: true,
            holdout_every: 2,
            holdout_size: 4,
            min_holdout: 2,
            check_every: 2,
            margin: 0.0,
            // Periodic hold-out only, so the first check has too few pairs (waiting).
            hold_out_when_short: false,
            evidence: crate::guard::Evidence::Holdout,
            ..GuardParams::default()
        },
    );
    let mut w = AdaptWorker::spawn(params, || Ok(Slant::new(0.4))).unwrap();
    let mut events = Vec::new();
    for k in 0..10 {
        assert!(w.submit(job(&cam, k)));
        loop {
            let ev = w
                .recv_timeout(Duration::from_secs(30))
                .expect("learner stalled");
            let done = matches!(ev, AdaptEvent::JobDone { .. });
            if let AdaptEvent::Error(e) = &ev {
                panic!("{e}");
            }
            events.push(ev);
            if done {
                break;
            }
        }
    }
    w.stop();
    events.extend(w.shutdown());
    let mut checks = Vec::new();
    let mut weights = Vec::new();
    let mut moments = Vec::new();
    for ev in &events {
        match ev {
            AdaptEvent::Step { report, guard, .. } => {
                assert_eq!(guard.is_some(), report.step % 2 == 0, "check every 2 steps");
                checks.extend(guard.as_deref().copied());
            }
            AdaptEvent::Weights {
                step,
                snapshot,
                optimizer,
            } => {
                weights.push((*step, snapshot.clone()));
                moments.push(optimizer.is_some());
            }
            _ => {}
        }
    }
    // The optimiser state for a checkpoint comes with an accepted state and with the waiting
    // snapshot of one; fresh moments (none) before the first acceptance and after roll-backs.
    let mut accepted_yet = false;
    for (c, has) in checks.iter().zip(&moments) {
        match c.decision {
            GuardDecision::Accepted => accepted_yet = true,
            GuardDecision::Waiting => {}
            _ => accepted_yet = false,
        }
        assert_eq!(*has, accepted_yet, "{c:?}");
    }
    // Jobs 1, 3, 5, ... train (the batch of 2 is there from job 3); 2, 4, ... are held out.
    assert!(!checks.is_empty());
    assert_eq!(
        weights.len(),
        checks.len(),
        "one snapshot per check, none between"
    );
    assert_eq!(checks[0].decision, GuardDecision::Waiting, "{checks:?}");
    assert_eq!(
        weights[0].1,
        vec![0.5, 0.4],
        "waiting: the frozen state is published"
    );
    for (c, (_, snap)) in checks.iter().zip(&weights) {
        match c.decision {
            GuardDecision::Accepted => {
                assert!(c.candidate < c.accepted && c.candidate <= c.frozen, "{c:?}")
            }
            GuardDecision::Waiting => assert_eq!(snap, &vec![0.5, 0.4]),
            _ => assert!(c.candidate >= c.accepted.min(c.frozen), "{c:?}"),
        }
    }
    assert!(
        checks.iter().any(|c| c.decision == GuardDecision::Accepted),
        "learning the true slant from clean pairs is accepted: {checks:?}"
    );
    let last = &weights.last().unwrap().1;
    assert!(
        last[1] < 0.4,
        "the published slant moved towards 0: {last:?}"
    );
}

/// `has_room` says whether `submit` would queue a job: false while the queue is full (the
/// learner has not taken the job yet), true again once the learner took it.
#[test]
fn has_room_follows_the_queue() {
    let cam = PinholeCamera::new(30.0, 30.0, 15.5, 11.5, W as u32, H as u32).unwrap();
    let params = unguarded_params(cam, 1, 1, false);
    // The learner thread builds its network only when the test lets it, so nothing is taken
    // from the queue before that.
    let (release, gate) = mpsc::channel::<()>();
    let mut w = AdaptWorker::spawn(params, move || {
        let _ = gate.recv();
        Ok(Slant::new(0.4))
    })
    .unwrap();
    assert!(w.has_room());
    assert!(w.submit(job(&cam, 0)));
    assert!(!w.has_room(), "the one place is taken");
    assert!(!w.submit(job(&cam, 1)), "a full queue drops the job");
    assert_eq!(w.dropped(), 1);
    release.send(()).unwrap();
    loop {
        match w.recv_timeout(Duration::from_secs(30)) {
            Some(AdaptEvent::JobDone { .. }) => break,
            Some(_) => {}
            None => panic!("learner stalled"),
        }
    }
    assert!(w.has_room(), "the learner took the job: room again");
    assert!(w.submit(job(&cam, 2)));
    w.stop();
    let _ = w.shutdown();
}

/// Prequential evidence in the learner: no pair is held out, so learning starts with the
/// first full batch (job 2 of batch 2; held-out evidence every 2nd pair starts at job 3),
/// every pair is scored before it is trained on, the evidence grows, and snapshots still come
/// only with the checks.
#[test]
fn prequential_learner_trains_on_every_pair_from_the_first_batch() {
    let cam = PinholeCamera::new(30.0, 30.0, 15.5, 11.5, W as u32, H as u32).unwrap();
    let params = guarded_params(
        cam,
        GuardParams {
            enabled: true,
            check_every: 2,
            margin: 0.0,
            max_age: 0,
            half_life: 0.0,
            evidence: crate::guard::Evidence::Prequential,
            ..GuardParams::default()
        },
    );
    let mut w = AdaptWorker::spawn(params, || Ok(Slant::new(0.4))).unwrap();
    let (mut steps_per_job, mut checks, mut snapshots) = (Vec::new(), Vec::new(), 0);
    for k in 0..10 {
        assert!(w.submit(job(&cam, k)));
        loop {
            match w
                .recv_timeout(Duration::from_secs(30))
                .expect("learner stalled")
            {
                AdaptEvent::JobDone { steps, .. } => {
                    steps_per_job.push(steps);
                    break;
                }
                AdaptEvent::Step { guard, .. } => checks.extend(guard.map(|g| *g)),
                AdaptEvent::Weights { .. } => snapshots += 1,
                AdaptEvent::Error(e) => panic!("{e}"),
                _ => {}
            }
        }
    }
    w.stop();
    let _ = w.shutdown();
    assert_eq!(steps_per_job, [0, 2, 2, 2, 2, 2, 2, 2, 2, 2]);
    assert_eq!((checks.len(), snapshots), (9, 9), "one snapshot per check");
    let last = checks.last().unwrap();
    assert_eq!((last.counts.scored, last.counts.held_out), (10, 0));
    assert!(
        checks.iter().any(|c| c.decision == GuardDecision::Accepted),
        "{checks:?}"
    );
    // Without expiry the accepted state's evidence only grows between acceptances.
    for c in &checks {
        assert!(c.evidence >= c.holdout && c.evidence <= 10, "{c:?}");
    }
}

/// The toy model plus a labeller that records, per segmentation, the frame's first byte and
/// the thread it ran on.
struct LabelledSlant {
    slant: Slant,
    labeller: Option<Box<dyn crate::labels::FrameLabeller>>,
}

/// Per segmentation: the frame's first byte and the name of the thread it ran on.
type Calls = std::sync::Arc<std::sync::Mutex<Vec<(u8, Option<String>)>>>;

struct Recorder(Calls);

impl crate::labels::FrameLabeller for Recorder {
    fn label(
        &mut self,
        frame: &FullFrame,
        out: &mut crate::labels::FrameLabels,
    ) -> Result<(), String> {
        let first = *frame.pixels.first().ok_or("empty frame")?;
        let thread = std::thread::current().name().map(str::to_owned);
        self.0
            .lock()
            .map_err(|e| e.to_string())?
            .push((first, thread));
        out.classes.clear();
        out.classes.resize(H * W, 1);
        out.instances.clear();
        out.instances.resize(H * W, 0);
        Ok(())
    }
}

impl TrainableDepth for LabelledSlant {
    fn forward_train(
        &self,
        images: &candle_core::Tensor,
    ) -> candle_core::Result<candle_core::Tensor> {
        self.slant.forward_train(images)
    }
    fn trainable_vars(&self) -> Vec<candle_core::Var> {
        self.slant.trainable_vars()
    }
}

impl SnapshotDepth for LabelledSlant {
    type Snapshot = Vec<f32>;
    fn snapshot(&self) -> candle_core::Result<Vec<f32>> {
        self.slant.snapshot()
    }
    fn take_labeller(&mut self) -> Option<Box<dyn crate::labels::FrameLabeller>> {
        self.labeller.take()
    }
}

fn full(first: u8) -> FullFrame {
    FullFrame {
        width: W,
        height: H,
        layout: sol_networks::PixelLayout::Gray8,
        pixels: vec![first; H * W],
    }
}

/// Jobs carrying full-resolution frames are segmented on the learner's thread, each frame
/// once: a keyframe labelled as a target is not segmented again as the next pair's
/// neighbour; labels a job brings are used as they are; a frame with neither is counted.
#[test]
fn the_learner_segments_unlabelled_frames_once_on_its_thread() {
    let cam = PinholeCamera::new(30.0, 30.0, 15.5, 11.5, W as u32, H as u32).unwrap();
    let params = unguarded_params(cam, 1, 16, false);
    let calls: Calls = Default::default();
    let rec = Recorder(calls.clone());
    let mut w = AdaptWorker::spawn(params, move || {
        Ok(LabelledSlant {
            slant: Slant::new(0.4),
            labeller: Some(Box::new(rec) as Box<dyn crate::labels::FrameLabeller>),
        })
    })
    .unwrap();
    // Pairs (1, 0), (2, 1), (3, 2) with both frames; then (4, 3) labelled by the caller;
    // then (5, 9): the neighbour was never seen and comes without its frame.
    let mut jobs = Vec::new();
    for k in 0..3u64 {
        let mut j = job(&cam, k);
        j.seq_s = k;
        j.frame_t = Some(full(k as u8 + 1));
        j.frame_s = Some(full(k as u8));
        jobs.push(j);
    }
    let mut given = job(&cam, 3);
    given.seq_s = 3;
    given.classes_t = vec![2; H * W];
    given.instances_t = vec![0; H * W];
    given.instances_s = vec![0; H * W];
    given.frame_t = Some(full(4));
    jobs.push(given);
    let mut unseen = job(&cam, 4);
    unseen.seq_s = 9;
    unseen.frame_t = Some(full(5));
    jobs.push(unseen);
    let mut done = Vec::new();
    for j in jobs {
        assert!(w.submit(j));
        let d = submitted_job_done(&w);
        done.push((d.keyframe_seq, d.labelled, d.labels_missed));
    }
    w.stop();
    w.shutdown();
    assert_eq!(
        done,
        vec![(1, 2, 0), (2, 1, 0), (3, 1, 0), (4, 0, 0), (5, 1, 1)]
    );
    let calls = calls.lock().unwrap().clone();
    let firsts: Vec<u8> = calls.iter().map(|c| c.0).collect();
    assert_eq!(
        firsts,
        vec![1, 0, 2, 3, 5],
        "each frame once, the caller's labels kept"
    );
    assert!(
        calls.iter().all(|c| c.1.as_deref() == Some("sol-adapt")),
        "segmented on the learner's thread: {calls:?}"
    );
}
