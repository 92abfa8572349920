//! The stall watchdog: notices a service that stopped (heartbeat silence) or whose main loop
//! hangs (no progress while a frame waits for it) within `run.stall_detect_ms`, and restarts
//! it once the stall has lasted `run.stall_restart_ms`.
//!
//! Every service sends a heartbeat every `run.heartbeat_interval_ms` from a thread of its own
//! ([`sol_runtime::heartbeat`]), carrying its main loop's turn counter and its life phase, so:
//!
//! * **silent** — no heartbeat for `stall_detect_ms`: the process is stopped (SIGSTOP, a
//!   debugger), frozen or dead. A long item in the main loop does not silence the thread.
//! * **no progress** — heartbeats arrive, the service is in its main loop
//!   ([`ServicePhase::Running`]) and a frame waits for it (the camera published a newer frame
//!   than the service's last finished one; for the camera, its stream is not over), yet the
//!   loop has not turned for `stall_detect_ms` *and its threads do no work*: none of them
//!   (the learner and the heartbeat thread aside) was runnable or used CPU time over the last
//!   half of that (`/proc/<pid>/task/*/stat`). A long item — a segmentation or an inference
//!   that takes a second on a loaded machine — keeps a thread running or runnable, so it is
//!   not a stall; a deadlock or a wait that never ends is. A loop computing without a turn
//!   for `run.heartbeat_timeout_ms` (an endless loop) is a stall too. Deliberate waits turn
//!   the loop (lockstep acknowledgements, a SLAM waiting for a frame's depth, a learner-paced
//!   depth service waiting for learning, a publish held back by a full subscriber).
//!
//! A detected stall is logged (warning) and recorded (`report.json` `watchdog`, and the
//! fault's `detected_after_ms` when it was injected). If it ends before `stall_restart_ms`
//! the service keeps running with its state; if not, it is killed (SIGKILL) and restarted with
//! the usual backoff — map and learning are reloaded as after any crash. Before its first
//! heartbeat and before its main loop begins, a new instance has `run.heartbeat_timeout_ms`.

use super::children::ServiceProc;
use serde_json::{json, Map, Value};
use sol_config::SolConfig;
use sol_messages::{Heartbeat, ServiceKind, ServicePhase, NO_SEQ};
use std::time::{Duration, Instant};

/// The watchdog's thresholds (`[run]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Thresholds {
    /// A stall is reported after this long (`run.stall_detect_ms`).
    pub detect: Duration,
    /// A stall this long restarts the service (`run.stall_restart_ms`).
    pub restart: Duration,
    /// Allowance of a new instance for its first heartbeat and its main loop
    /// (`run.heartbeat_timeout_ms`).
    pub startup: Duration,
}

impl Thresholds {
    /// The thresholds of a configuration.
    pub fn from_config(cfg: &SolConfig) -> Self {
        Self {
            detect: Duration::from_millis(cfg.run.stall_detect_ms),
            restart: Duration::from_millis(cfg.run.stall_restart_ms),
            startup: Duration::from_millis(cfg.run.heartbeat_timeout_ms),
        }
    }
}

/// What kind of stall was seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StallKind {
    /// No heartbeat: the process is stopped or dead.
    Silent,
    /// Heartbeats, but the main loop did not turn while a frame waited for it.
    NoProgress,
}

impl StallKind {
    fn name(self) -> &'static str {
        match self {
            StallKind::Silent => "silent",
            StallKind::NoProgress => "no_progress",
        }
    }
}

/// How a stall ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StallEnd {
    /// Heartbeats / progress came back before `stall_restart_ms`.
    Resumed,
    /// Killed and restarted by the watchdog.
    Restarted,
    /// The instance exited, or the run ended, while stalled.
    Other,
}

/// One stall the watchdog detected.
#[derive(Debug, Clone, PartialEq)]
pub struct StallEvent {
    /// The stalled instance.
    pub pid: u32,
    /// Silent or no progress.
    pub kind: StallKind,
    /// The last sign of life: the last heartbeat, or the last main-loop turn seen.
    pub since: Instant,
    /// When the watchdog reported it.
    pub detected_at: Instant,
    /// When it ended, and how (`None` while it lasts).
    pub ended: Option<(Instant, StallEnd)>,
}

/// The instance a check is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Instance {
    /// Which service.
    pub service: ServiceKind,
    /// Its pid.
    pub pid: u32,
    /// When it was spawned.
    pub spawned_at: Instant,
    /// Its last heartbeat (`None` before the first).
    pub last_heartbeat: Option<Instant>,
}

impl Instance {
    /// The current instance of `p`.
    pub fn of(p: &ServiceProc) -> Self {
        Self {
            service: p.kind,
            pid: p.pid,
            spawned_at: p.spawned_at,
            last_heartbeat: p.last_heartbeat,
        }
    }
}

/// What the supervisor must do after a check.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Nothing.
    Fine,
    /// Kill the instance and restart it; the text says why.
    Restart(String),
}

/// What the service's threads were doing at a check: CPU time and state of every thread
/// but the learner ([`super::budget::LEARNER_THREAD`]) and the heartbeat thread
/// ([`sol_runtime::heartbeat::THREAD_NAME`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WorkSample {
    /// utime + stime summed, clock ticks.
    pub cpu_ticks: u64,
    /// Whether one of them is running or runnable (`R`), or blocked in the kernel on disk
    /// I/O (`D`, see [`state_is_busy`]).
    pub runnable: bool,
}

/// Samples the work threads of process `pid` (`None` if it is gone).
pub fn sample_work(pid: u32) -> Option<WorkSample> {
    let tasks = sol_runtime::procfs::tasks(pid as i32);
    if tasks.is_empty() {
        return None;
    }
    let mut s = WorkSample::default();
    for (_, t) in tasks.iter().filter(|(_, t)| {
        t.comm != super::budget::LEARNER_THREAD && t.comm != sol_runtime::heartbeat::THREAD_NAME
    }) {
        s.cpu_ticks += t.utime_ticks + t.stime_ticks;
        s.runnable |= state_is_busy(t.state);
    }
    Some(s)
}

/// Whether a thread in `/proc` state `state` is busy rather than idle-waiting: running or
/// runnable (`R`), or in uninterruptible sleep (`D`), which is a read or write the disk has
/// not finished. A camera reading a frame while three builds write to the same disk sits in
/// `D` for a second without using CPU; that is a slow disk, not a hung loop (a loop stuck
/// beyond `run.heartbeat_timeout_ms` is still a stall, busy or not).
pub fn state_is_busy(state: char) -> bool {
    matches!(state, 'R' | 'D')
}

/// The watchdog state of one supervised service, over all its instances.
#[derive(Debug, Clone, Default)]
pub struct Watch {
    phase: ServicePhase,
    progress: u64,
    /// Since when the main loop is overdue: its last turn, or the last check at which no
    /// frame waited for it (the clock runs only while one does).
    progress_at: Option<Instant>,
    open: Option<usize>,
    last_beat: Option<Instant>,
    /// While the loop is overdue: the previous work sample and the last time the threads
    /// were seen working (runnable, or CPU time grew).
    work: Option<WorkSample>,
    busy_at: Option<Instant>,
    /// Every stall detected, over all instances.
    pub events: Vec<StallEvent>,
    /// Longest time between two heartbeats (send stamps) outside a stall: the margin below
    /// `stall_detect_ms`.
    pub max_silence: Duration,
    /// Longest main-loop pause while a frame waited, outside a stall (a long item that kept
    /// a thread working may exceed `stall_detect_ms`), seen at heartbeat resolution.
    pub max_progress_gap: Duration,
}

impl Watch {
    /// A new instance was started: its phase and progress start over (events are kept).
    pub fn new_instance(&mut self, now: Instant) {
        self.close(now, StallEnd::Other);
        self.phase = ServicePhase::Starting;
        self.progress = 0;
        self.last_beat = None;
        self.progress_at = Some(now);
    }

    /// The instance exited or was killed: a stall still open ends with it.
    pub fn instance_ended(&mut self, now: Instant, how: StallEnd) {
        self.close(now, how);
    }

    /// The run is over: a stall still open is closed as it is.
    pub fn run_ended(&mut self, now: Instant) {
        self.close(now, StallEnd::Other);
    }

    fn close(&mut self, now: Instant, how: StallEnd) {
        if let Some(i) = self.open.take() {
            if let Some(e) = self.events.get_mut(i) {
                e.ended = Some((now, how));
            }
        }
    }

    fn open_kind(&self) -> Option<StallKind> {
        self.open.and_then(|i| self.events.get(i)).map(|e| e.kind)
    }

    /// A heartbeat of the current instance arrived; it was sent at `now` (its own stamp, so a
    /// supervisor that was slow to read it does not count as the service's silence).
    pub fn on_heartbeat(&mut self, hb: &Heartbeat, now: Instant) {
        let moved = hb.progress != self.progress;
        let previous = self.last_beat.replace(now);
        if self.open.is_none() {
            if let Some(p) = previous {
                self.max_silence = self.max_silence.max(now.saturating_duration_since(p));
            }
            if let (true, Some(p)) = (moved, self.progress_at) {
                self.max_progress_gap = self.max_progress_gap.max(now.saturating_duration_since(p));
            }
        }
        self.progress = hb.progress;
        self.phase = hb.phase;
        match self.open_kind() {
            Some(StallKind::Silent) => {
                // The process runs again: its main loop gets a fresh window to turn.
                self.close(now, StallEnd::Resumed);
                self.progress_at = Some(now);
            }
            Some(StallKind::NoProgress) if moved || hb.phase != ServicePhase::Running => {
                self.close(now, StallEnd::Resumed);
            }
            _ => {}
        }
        if moved {
            self.progress_at = Some(now);
        }
    }

    /// Checks instance `inst` at `now`; `input_waiting` says whether a frame waits for it;
    /// `sample` reads what its threads do (called only while its loop is overdue).
    pub fn check(
        &mut self,
        t: &Thresholds,
        inst: &Instance,
        input_waiting: bool,
        now: Instant,
        sample: &mut dyn FnMut() -> Option<WorkSample>,
    ) -> Verdict {
        let Instance {
            service,
            pid,
            spawned_at,
            last_heartbeat,
        } = *inst;
        let Some(last_hb) = last_heartbeat else {
            return if now.duration_since(spawned_at) > t.startup {
                Verdict::Restart(format!(
                    "no first heartbeat within {} ms of its start (run.heartbeat_timeout_ms)",
                    t.startup.as_millis()
                ))
            } else {
                Verdict::Fine
            };
        };
        if self.phase == ServicePhase::Starting && now.duration_since(spawned_at) > t.startup {
            return Verdict::Restart(format!(
                "main loop not begun within {} ms of its start (run.heartbeat_timeout_ms)",
                t.startup.as_millis()
            ));
        }
        let silence = now.duration_since(last_hb);
        let watched = self.phase == ServicePhase::Running && input_waiting;
        if !watched {
            self.progress_at = Some(now);
        }
        let progress_at = *self.progress_at.get_or_insert(now);
        let gap = now.duration_since(progress_at);
        // Over the last half of the detection window, were the threads working?
        let window = t.detect / 2;
        let working = if gap >= window {
            if let Some(w) = sample() {
                if w.runnable || self.work.is_some_and(|p| w.cpu_ticks > p.cpu_ticks) {
                    self.busy_at = Some(now);
                }
                self.work = Some(w);
            }
            self.busy_at.is_some_and(|b| now.duration_since(b) < window)
        } else {
            self.work = None;
            self.busy_at = None;
            // The first samples come half a window in; until then the loop counts as working.
            true
        };
        let hung = gap >= t.detect && (!working || gap >= t.startup);
        let stall = if silence >= t.detect {
            Some((StallKind::Silent, last_hb))
        } else if hung {
            Some((StallKind::NoProgress, progress_at))
        } else {
            None
        };
        let Some((kind, since)) = stall else {
            return Verdict::Fine;
        };
        // A stall that changes kind (a hung loop whose process then stops sending heartbeats,
        // as a SIGSTOP shows: the loop stops first, the heartbeat thread a moment later) is one
        // stall: it began at the earlier sign of life, and the restart clock runs from there,
        // so the restart follows the first detection by `restart - detect`, not by more.
        let since = self
            .open
            .and_then(|i| self.events.get(i))
            .map_or(since, |e| e.since.min(since));
        if self.open_kind() != Some(kind) {
            self.close(now, StallEnd::Resumed);
            let what = match kind {
                StallKind::Silent => "no heartbeat (process stopped or dead)",
                StallKind::NoProgress => "main loop made no progress while a frame waits",
            };
            tracing::warn!(
                service = service.name(),
                pid,
                stalled_ms = since_ms(since, now),
                "watchdog: stalled, {what}"
            );
            self.open = Some(self.events.len());
            self.events.push(StallEvent {
                pid,
                kind,
                since,
                detected_at: now,
                ended: None,
            });
        }
        let lasted = now.duration_since(since);
        if lasted < t.restart {
            return Verdict::Fine;
        }
        self.close(now, StallEnd::Restarted);
        Verdict::Restart(format!(
            "stalled ({}) for {} ms (run.stall_restart_ms {})",
            kind.name(),
            lasted.as_millis(),
            t.restart.as_millis()
        ))
    }

    /// The first stall of instance `pid` detected at or after `after`.
    pub fn detection_of(&self, pid: u32, after: Instant) -> Option<Instant> {
        self.events
            .iter()
            .find(|e| e.pid == pid && e.detected_at >= after)
            .map(|e| e.detected_at)
    }
}

fn since_ms(a: Instant, b: Instant) -> f64 {
    (b.saturating_duration_since(a).as_secs_f64() * 1e4).round() / 10.0
}

/// Whether a frame waits for service `p`: for the camera, always (its input is the dataset;
/// the phase says when its stream is over); for a consumer, when the camera's newest frame
/// (`camera_seq`) is newer than the consumer's last finished one.
pub fn input_waiting(p: &ServiceProc, camera_seq: u64) -> bool {
    if p.kind == ServiceKind::Camera {
        return true;
    }
    camera_seq != NO_SEQ && (p.last_seq == NO_SEQ || p.last_seq < camera_seq)
}

/// The `watchdog` section of `report.json`: the thresholds, per service the stalls detected
/// and restarted and the closest calls (longest heartbeat gap and main-loop pause outside a
/// stall), and every stall (times in s after `started`, durations in ms).
pub fn to_json(cfg: &SolConfig, procs: &[ServiceProc], started: Instant) -> Value {
    let mut services = Map::new();
    let mut events = Vec::new();
    let (mut detections, mut restarts) = (0usize, 0usize);
    for p in procs {
        let w = &p.watch;
        let restarted = w
            .events
            .iter()
            .filter(|e| matches!(e.ended, Some((_, StallEnd::Restarted))))
            .count();
        detections += w.events.len();
        restarts += restarted;
        services.insert(
            p.kind.name().to_string(),
            json!({
                "detections": w.events.len(),
                "restarts": restarted,
                "max_silence_ms": since_ms(started, started + w.max_silence),
                "max_progress_gap_ms": since_ms(started, started + w.max_progress_gap),
            }),
        );
        for e in &w.events {
            let (lasted, outcome) = match e.ended {
                Some((at, how)) => (
                    Some(since_ms(e.since, at)),
                    match how {
                        StallEnd::Resumed => "resumed",
                        StallEnd::Restarted => "restarted",
                        StallEnd::Other => "exited or run ended",
                    },
                ),
                None => (None, "ongoing"),
            };
            events.push(json!({
                "service": p.kind.name(),
                "pid": e.pid,
                "kind": e.kind.name(),
                "since_s": since_ms(started, e.since) / 1e3,
                "detected_s": since_ms(started, e.detected_at) / 1e3,
                "detected_after_ms": since_ms(e.since, e.detected_at),
                "lasted_ms": lasted,
                "outcome": outcome,
            }));
        }
    }
    json!({
        "heartbeat_interval_ms": cfg.run.heartbeat_interval_ms,
        "stall_detect_ms": cfg.run.stall_detect_ms,
        "stall_restart_ms": cfg.run.stall_restart_ms,
        "detections": detections,
        "restarts": restarts,
        "services": services,
        "events": events,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Thresholds = Thresholds {
        detect: Duration::from_millis(600),
        restart: Duration::from_millis(1200),
        startup: Duration::from_millis(15_000),
    };

    fn hb(progress: u64, phase: ServicePhase) -> Heartbeat {
        Heartbeat {
            progress,
            phase,
            ..Default::default()
        }
    }

    /// Feeds heartbeats every 200 ms from `t0` for `n` beats, progress from `f(i)`, checking
    /// every 50 ms; returns the verdicts that were not `Fine` with their time.
    fn drive(
        w: &mut Watch,
        t0: Instant,
        ms: u64,
        beat: impl Fn(u64) -> Option<(u64, ServicePhase)>,
        waiting: bool,
    ) -> Vec<(u64, Verdict)> {
        drive_working(w, t0, ms, beat, waiting, |_| None)
    }

    /// [`drive`] with the threads' work at each time (`None`: nothing runs, no CPU).
    fn drive_working(
        w: &mut Watch,
        t0: Instant,
        ms: u64,
        beat: impl Fn(u64) -> Option<(u64, ServicePhase)>,
        waiting: bool,
        work: impl Fn(u64) -> Option<WorkSample>,
    ) -> Vec<(u64, Verdict)> {
        let mut last_hb = None;
        let mut out = Vec::new();
        for t in (0..=ms).step_by(50) {
            let now = t0 + Duration::from_millis(t);
            if t % 200 == 0 {
                if let Some((p, ph)) = beat(t) {
                    w.on_heartbeat(&hb(p, ph), now);
                    last_hb = Some(now);
                }
            }
            let inst = Instance {
                service: ServiceKind::Slam,
                pid: 7,
                spawned_at: t0,
                last_heartbeat: last_hb,
            };
            let mut sample = || Some(work(t).unwrap_or_default());
            let v = w.check(&T, &inst, waiting, now, &mut sample);
            if v != Verdict::Fine {
                out.push((t, v));
            }
        }
        out
    }

    #[test]
    fn a_healthy_service_and_deliberate_waits_are_never_flagged() {
        let t0 = Instant::now();
        let mut w = Watch::default();
        w.new_instance(t0);
        // Turning loop, frames waiting: fine for a minute.
        assert!(drive(
            &mut w,
            t0,
            60_000,
            |t| Some((t / 200 + 1, ServicePhase::Running)),
            true
        )
        .is_empty());
        // A loop that stops turning while no frame waits (end of the stream) or while stopping.
        for (phase, waiting) in [
            (ServicePhase::Running, false),
            (ServicePhase::Stopping, true),
        ] {
            let mut w = Watch::default();
            w.new_instance(t0);
            assert!(drive(&mut w, t0, 10_000, |_| Some((5, phase)), waiting).is_empty());
        }
        // A long start-up (model loading) with heartbeats, under the start-up allowance.
        let mut w = Watch::default();
        w.new_instance(t0);
        assert!(drive(
            &mut w,
            t0,
            10_000,
            |_| Some((0, ServicePhase::Starting)),
            true
        )
        .is_empty());
        assert!(w.events.is_empty());
        assert_eq!(w.max_silence, Duration::from_millis(200));
    }

    #[test]
    fn silence_is_detected_within_the_threshold_and_restarts_after_the_restart_threshold() {
        let t0 = Instant::now();
        let mut w = Watch::default();
        w.new_instance(t0);
        // Beats until 1000 ms, then silence (SIGSTOP) for good.
        // (Driven up to the restart: the supervisor kills the instance there.)
        let v = drive(
            &mut w,
            t0,
            2_200,
            |t| (t <= 1_000).then_some((t / 200 + 1, ServicePhase::Running)),
            true,
        );
        let e = &w.events[0];
        assert_eq!(e.kind, StallKind::Silent);
        assert_eq!(
            e.detected_at.duration_since(t0),
            Duration::from_millis(1_600)
        );
        assert_eq!(v.len(), 1, "{v:?}");
        assert_eq!(v[0].0, 2_200, "restart 1200 ms after the last heartbeat");
        assert!(matches!(e.ended, Some((_, StallEnd::Restarted))));
    }

    #[test]
    fn a_short_stall_is_reported_and_resumes_without_restart() {
        let t0 = Instant::now();
        let mut w = Watch::default();
        w.new_instance(t0);
        // Stopped from 1000 to 1800 ms (beats at 1000, then 2000: 1000 ms of silence).
        let v = drive(
            &mut w,
            t0,
            6_000,
            |t| (!(1_001..2_000).contains(&t)).then_some((t / 200 + 1, ServicePhase::Running)),
            true,
        );
        assert!(v.is_empty(), "{v:?}");
        assert_eq!(w.events.len(), 1, "one stall, not a second no-progress one");
        assert!(matches!(w.events[0].ended, Some((_, StallEnd::Resumed))));
    }

    #[test]
    fn a_hung_main_loop_is_detected_from_progress_while_a_frame_waits() {
        let t0 = Instant::now();
        let mut w = Watch::default();
        w.new_instance(t0);
        // Heartbeats go on, the loop stops turning at 1000 ms.
        let v = drive(
            &mut w,
            t0,
            2_200,
            |t| Some((t.min(1_000) / 200 + 1, ServicePhase::Running)),
            true,
        );
        let e = &w.events[0];
        assert_eq!(e.kind, StallKind::NoProgress);
        assert_eq!(
            e.detected_at.duration_since(t0),
            Duration::from_millis(1_600)
        );
        assert_eq!(v.len(), 1);
        assert!(matches!(&v[0].1, Verdict::Restart(why) if why.contains("no_progress")));
    }

    #[test]
    fn a_hung_loop_that_then_falls_silent_restarts_from_the_first_sign_of_the_stall() {
        let t0 = Instant::now();
        let mut w = Watch::default();
        w.new_instance(t0);
        // The loop stops turning at 1000 ms; heartbeats go on until 1400 ms, then stop too
        // (a SIGSTOP: the loop was blocked first). One stall, begun at 1000 ms: detected at
        // 1600 (no progress), restarted at 2200, not 1200 ms after the last heartbeat (2600).
        // (Driven up to the restart: the supervisor kills the instance there.)
        let v = drive(
            &mut w,
            t0,
            2_200,
            |t| (t <= 1_400).then_some((t.min(1_000) / 200 + 1, ServicePhase::Running)),
            true,
        );
        assert_eq!(w.events[0].kind, StallKind::NoProgress);
        assert_eq!(
            w.events[0].detected_at.duration_since(t0),
            Duration::from_millis(1_600)
        );
        assert_eq!(v.len(), 1, "{v:?}");
        assert_eq!(v[0].0, 2_200, "restart 600 ms after the first detection");
        assert!(w
            .events
            .iter()
            .all(|e| e.since == t0 + Duration::from_millis(1_000)));
    }

    #[test]
    fn a_long_item_that_keeps_a_thread_working_is_not_a_stall_until_the_long_bound() {
        let t0 = Instant::now();
        // The loop stops turning at 1000 ms; a thread computes (runnable) from then on, e.g. a
        // segmentation slowed down by a CPU hog.
        let runnable = |_| {
            Some(WorkSample {
                cpu_ticks: 0,
                runnable: true,
            })
        };
        let mut w = Watch::default();
        w.new_instance(t0);
        let turn = |t: u64| Some((t.min(1_000) / 200 + 1, ServicePhase::Running));
        let resumes = |t: u64| {
            let p = if t < 9_000 { t.min(1_000) } else { t };
            Some((p / 200 + 1, ServicePhase::Running))
        };
        assert!(drive_working(&mut w, t0, 10_000, resumes, true, runnable).is_empty());
        assert!(w.events.is_empty());
        assert_eq!(w.max_progress_gap, Duration::from_secs(8));
        // Working shown by CPU time alone (sleeping between samples, but progressing).
        let mut w = Watch::default();
        w.new_instance(t0);
        let cpu = |t: u64| {
            Some(WorkSample {
                cpu_ticks: t / 50,
                runnable: false,
            })
        };
        assert!(drive_working(&mut w, t0, 10_000, turn, true, cpu).is_empty());
        // Past run.heartbeat_timeout_ms without a turn it is an endless loop: a stall.
        let mut w = Watch::default();
        w.new_instance(t0);
        let v = drive_working(&mut w, t0, 16_000, turn, true, runnable);
        assert_eq!(w.events.len(), 1);
        assert_eq!(w.events[0].kind, StallKind::NoProgress);
        assert_eq!(
            w.events[0].detected_at.duration_since(t0),
            Duration::from_millis(16_000)
        );
        assert_eq!(
            v.len(),
            1,
            "restarted at once: it lasted past the restart bound"
        );
        // A computation that ends in a deadlock: detected half a window after the work stops.
        let mut w = Watch::default();
        w.new_instance(t0);
        let until_3s = |t: u64| {
            (t < 3_000).then_some(WorkSample {
                cpu_ticks: t / 50,
                runnable: true,
            })
        };
        drive_working(&mut w, t0, 3_500, turn, true, until_3s);
        assert_eq!(
            w.events[0].detected_at.duration_since(t0),
            Duration::from_millis(3_250)
        );
    }

    #[test]
    fn a_new_instance_gets_the_startup_allowance() {
        let t0 = Instant::now();
        let mut w = Watch::default();
        w.new_instance(t0);
        let late = t0 + Duration::from_millis(15_001);
        let mut inst = Instance {
            service: ServiceKind::Depth,
            pid: 1,
            spawned_at: t0,
            last_heartbeat: None,
        };
        let mut idle = || None;
        assert!(matches!(
            w.check(&T, &inst, true, late, &mut idle),
            Verdict::Restart(why) if why.contains("first heartbeat")
        ));
        assert_eq!(
            w.check(&T, &inst, true, t0 + Duration::from_secs(14), &mut idle),
            Verdict::Fine
        );
        w.on_heartbeat(&hb(0, ServicePhase::Starting), late);
        inst.last_heartbeat = Some(late);
        assert!(matches!(
            w.check(&T, &inst, true, late, &mut idle),
            Verdict::Restart(why) if why.contains("main loop not begun")
        ));
    }

    #[test]
    fn disk_waits_count_as_busy_and_sleeps_do_not() {
        assert!(state_is_busy('R'));
        assert!(state_is_busy('D'));
        for idle in ['S', 'T', 't', 'Z', 'I'] {
            assert!(!state_is_busy(idle), "{idle}");
        }
    }
}
