//! Runtime stop-learning rule: loss reports from the adaptation are fed to `sol-adapt`'s
//! `LearningMonitor` (StopRule + `loss.csv`); when it decides to stop, the supervisor sends
//! `Control { StopLearning }` to the depth service.

use serde_json::{json, Value};
use sol_adapt::guard::{GuardCounts, GuardDecision, GuardReport};
use sol_adapt::monitor::{LearningMonitor, LossRow};
use sol_adapt::stop::StopParams;
use sol_ipc::{topics, IpcNode, MsgSubscriber, TopicOptions};
use sol_messages::LossReport;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// Loss subscriber + stop rule.
pub struct Learning {
    sub: MsgSubscriber<LossReport>,
    monitor: LearningMonitor<BufWriter<File>>,
    reports: u64,
    stop_sent_at: Option<u64>,
    guard: GuardCounts,
    last_check: Option<GuardReport>,
    /// Highest step number reported since the last drop.
    max_step: Option<u64>,
    /// When the step numbers dropped (a restarted learner went back to its checkpoint) and
    /// how many steps it takes again.
    regressions: Vec<(std::time::Instant, u64)>,
}

/// The guard's check carried by a loss report, if any.
fn guard_of(r: &LossReport) -> Option<GuardReport> {
    Some(GuardReport {
        step: r.step,
        decision: GuardDecision::from_code(r.guard)?,
        candidate: r.val_candidate,
        accepted: r.val_accepted,
        frozen: r.val_frozen,
        holdout: r.holdout as usize,
        evidence: r.evidence as usize,
        counts: GuardCounts {
            held_out: r.held_out.into(),
            held_out_on_demand: r.held_out_on_demand.into(),
            expired: r.expired.into(),
            stale: r.stale.into(),
            scored: r.scored.into(),
            ..Default::default()
        },
    })
}

impl Learning {
    /// Subscribes to the loss topic and creates `<out>/loss.csv`.
    pub fn new(
        node: &IpcNode,
        cfg: &sol_config::SolConfig,
        out_dir: &Path,
    ) -> anyhow::Result<Self> {
        let sub = node.msg_subscriber(topics::LOSS, &TopicOptions::control())?;
        let monitor =
            LearningMonitor::create(&out_dir.join("loss.csv"), StopParams::from(&cfg.adapt.stop))?;
        Ok(Self {
            sub,
            monitor,
            reports: 0,
            stop_sent_at: None,
            guard: GuardCounts::default(),
            last_check: None,
            max_step: None,
            regressions: Vec::new(),
        })
    }

    /// Drains loss reports; returns `Some(step)` once when the rule says stop.
    pub fn poll(&mut self) -> anyhow::Result<Option<u64>> {
        let mut stop = None;
        while let Some(r) = self.sub.try_recv()? {
            self.reports += 1;
            if let Some(max) = self.max_step.filter(|&m| r.step <= m) {
                self.regressions
                    .push((std::time::Instant::now(), max - r.step + 1));
            }
            self.max_step = Some(r.step);
            let guard = guard_of(&r);
            if let Some(g) = guard {
                self.guard.add(g.decision);
                self.last_check = Some(g);
            }
            let row = LossRow {
                step: r.step,
                loss: r.loss,
                lr: r.lr,
                step_ms: r.step_ms,
                keyframe_seq: r.keyframe_seq,
                guard,
            };
            let d = self.monitor.on_loss(&row)?;
            if d.stop && self.stop_sent_at.is_none() {
                self.stop_sent_at = Some(r.step);
                stop = Some(r.step);
            }
        }
        Ok(stop)
    }

    /// Step number of the newest loss report (`None` before the first): what the progress
    /// line shows.
    pub fn last_step(&self) -> Option<u64> {
        self.max_step
    }

    /// Each drop of the learner's step numbers (when it was seen, steps taken again): what a
    /// restart from the last checkpoint cost (`report.json` `faults`).
    pub fn regressions(&self) -> &[(std::time::Instant, u64)] {
        &self.regressions
    }

    /// Summary for the report: the stop rule, and the regression guard's decisions (counted
    /// from the loss reports; the validation scores over time are `loss.csv`'s `val_*`
    /// columns) with its last check. `stale_to_frozen` (of `rolled_back_to_frozen`: no fresh
    /// evidence left), `held_out`, `held_out_on_demand`, `expired` and `scored` (pairs the
    /// prequential guard scored on arrival) are the guard's own
    /// cumulative counts at its last check: after a restart of the depth service, those of the
    /// restarted learner (its guard starts empty), while the decision counts above span the run.
    pub fn summary(&self) -> Value {
        let finite = |x: f64| x.is_finite().then_some(x);
        let last = self.last_check.map(|g| {
            json!({
                "step": g.step,
                "decision": sol_adapt::monitor::decision_name(g.decision),
                "val_candidate": finite(g.candidate),
                "val_accepted": finite(g.accepted),
                "val_frozen": finite(g.frozen),
                "holdout": g.holdout,
                "evidence": g.evidence,
            })
        });
        let g = &self.guard;
        let held = self.last_check.map(|c| c.counts).unwrap_or_default();
        json!({
            "loss_reports": self.reports,
            "stop_learning_sent_at_step": self.stop_sent_at,
            "stopped_at_step": self.monitor.stopped_at(),
            "step_time_ms_median_p90": self.monitor.step_time_ms(),
            "guard": {
                "checks": g.waiting + g.accepted + g.rolled_back + g.rolled_back_to_frozen
                    + g.pending,
                "waiting": g.waiting,
                "accepted": g.accepted,
                "rolled_back": g.rolled_back,
                "rolled_back_to_frozen": g.rolled_back_to_frozen,
                "pending": g.pending,
                "stale_to_frozen": held.stale,
                "held_out": held.held_out,
                "held_out_on_demand": held.held_out_on_demand,
                "expired": held.expired,
                "scored": held.scored,
                "last_check": last,
            },
        })
    }
}
