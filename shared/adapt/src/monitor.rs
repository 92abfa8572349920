//! The supervisor's side of learning: feed each loss report to the [`StopRule`] and append a
//! row to `loss.csv` (step, terms, lr, EMA, variance, stopped, and the regression guard's
//! check after that step, if any: decision and the three mean validation scores).
//!
//! `loss.csv` columns ([`LOSS_CSV_HEADER`]): `step,total,photometric,smoothness,geometric,
//! depth,lr,step_ms,keyframe_seq,ema,variance,stopped,guard,val_candidate,val_accepted,
//! val_frozen,holdout,evidence,scored`. `guard` is empty on steps without a check, else
//! `waiting`, `accepted`, `rolled_back`, `rolled_back_to_frozen` or `pending`; the `val_*`
//! columns are the mean sparse depth error (scale-invariant relative error at the
//! triangulated points, see [`crate::guard`]) over the `holdout` pairs that could judge (held
//! out, or with prequential evidence the pairs scored on arrival in the candidate's branch),
//! of the candidate, the last accepted refiners (before the decision) and the frozen network
//! (empty while waiting). `evidence` is the pairs kept at the check (prequential: every fresh
//! pair vouching for the accepted state), `scored` the pairs scored on arrival so far.
//!
//! Integration in the supervisor (about ten lines):
//! ```ignore
//! let mut mon = LearningMonitor::create(&run_dir.join("loss.csv"), StopParams::from(&cfg.adapt.stop))?;
//! while let Some(msg) = loss_sub.recv_timeout(timeout)? {          // sol_messages::LossReport
//!     let d = mon.on_loss(&LossRow::from(&msg))?;
//!     if d.stop && !stop_sent {
//!         control_pub.send(Control { command: ControlCommand::StopLearning,
//!                                    target: ServiceKind::Depth, arg: d.step, ..Default::default() })?;
//!         stop_sent = true;
//!     }
//! }
//! ```

use crate::adapter::{LossTerms, StepReport};
use crate::guard::{GuardDecision, GuardReport};
use crate::stop::{StopDecision, StopParams, StopRule};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// One loss report, transport-independent (the fields of `sol_messages::LossReport`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossRow {
    /// Learning step.
    pub step: u64,
    /// The loss and its terms.
    pub loss: LossTerms,
    /// Learning rate.
    pub lr: f64,
    /// Step wall time (ms).
    pub step_ms: f64,
    /// Keyframe the step trained on (newest sample).
    pub keyframe_seq: u64,
    /// The regression guard's check after this step, if one ran.
    pub guard: Option<GuardReport>,
}

impl From<&StepReport> for LossRow {
    fn from(r: &StepReport) -> Self {
        Self {
            step: r.step,
            loss: r.loss,
            lr: r.lr,
            step_ms: r.step_ms,
            keyframe_seq: 0,
            guard: None,
        }
    }
}

/// The header line of `loss.csv`.
pub const LOSS_CSV_HEADER: &str =
    "step,total,photometric,smoothness,geometric,depth,lr,step_ms,keyframe_seq,ema,variance,stopped,guard,val_candidate,val_accepted,val_frozen,holdout,evidence,scored";

/// Name of a guard decision in `loss.csv` and `report.json`.
pub fn decision_name(d: GuardDecision) -> &'static str {
    match d {
        GuardDecision::Waiting => "waiting",
        GuardDecision::Accepted => "accepted",
        GuardDecision::RolledBack => "rolled_back",
        GuardDecision::RolledBackToFrozen => "rolled_back_to_frozen",
        GuardDecision::Pending => "pending",
    }
}

/// The guard columns of one row (all empty without a check; losses empty when not finite).
fn guard_columns(g: Option<&GuardReport>) -> String {
    let Some(g) = g else {
        return ",,,,,,".into();
    };
    let v = |x: f64| {
        if x.is_finite() {
            format!("{x:.6}")
        } else {
            String::new()
        }
    };
    format!(
        "{},{},{},{},{},{},{}",
        decision_name(g.decision),
        v(g.candidate),
        v(g.accepted),
        v(g.frozen),
        g.holdout,
        g.evidence,
        g.counts.scored
    )
}

/// Stop rule + CSV log of every loss.
#[derive(Debug)]
pub struct LearningMonitor<W: Write> {
    rule: StopRule,
    out: W,
    step_ms: Vec<f64>,
}

impl LearningMonitor<BufWriter<File>> {
    /// Creates (truncates) `path` and writes the header.
    pub fn create(path: &Path, params: StopParams) -> std::io::Result<Self> {
        Self::new(BufWriter::new(File::create(path)?), params)
    }
}

impl<W: Write> LearningMonitor<W> {
    /// A monitor writing to `out` (the header is written now).
    pub fn new(mut out: W, params: StopParams) -> std::io::Result<Self> {
        writeln!(out, "{LOSS_CSV_HEADER}")?;
        Ok(Self {
            rule: StopRule::new(params),
            out,
            step_ms: Vec::new(),
        })
    }

    /// Applies the rule to one report, logs it and returns the decision.
    pub fn on_loss(&mut self, r: &LossRow) -> std::io::Result<StopDecision> {
        let d = self.rule.push(r.loss.total);
        self.step_ms.push(r.step_ms);
        writeln!(
            self.out,
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:e},{:.2},{},{:.6},{},{},{}",
            r.step,
            r.loss.total,
            r.loss.photometric,
            r.loss.smoothness,
            r.loss.geometric,
            r.loss.depth,
            r.lr,
            r.step_ms,
            r.keyframe_seq,
            d.ema,
            d.variance.map_or(String::new(), |v| format!("{v:.6e}")),
            d.stop as u8,
            guard_columns(r.guard.as_ref()),
        )?;
        self.out.flush()?;
        Ok(d)
    }

    /// Step at which the rule fired.
    pub fn stopped_at(&self) -> Option<u64> {
        self.rule.stopped_at()
    }

    /// Median and 90th percentile of the learning-step time (ms) seen so far.
    pub fn step_time_ms(&self) -> Option<(f64, f64)> {
        if self.step_ms.is_empty() {
            return None;
        }
        let mut v = self.step_ms.clone();
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        Some((q(0.5), q(0.9)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::guard::GuardCounts;

    #[test]
    fn logs_every_row_and_stops_on_rule() {
        let params = StopParams {
            min_steps: 3,
            window: 2,
            tau: 1e-3,
            ema_smoothing: 0.6,
        };
        let mut m = LearningMonitor::new(Vec::new(), params).unwrap();
        let mut stops = Vec::new();
        for (i, l) in [1.0, 0.5, 0.5, 0.5, 0.5, 0.5].iter().enumerate() {
            let row = LossRow {
                step: i as u64 + 1,
                loss: LossTerms {
                    total: *l,
                    ..Default::default()
                },
                step_ms: 10.0 * (i + 1) as f64,
                ..Default::default()
            };
            stops.push(m.on_loss(&row).unwrap().stop);
        }
        // ema: 1, .8, .68, .608, .5648 → variance of the last two: .01, .0036, .001296, .000467
        // (< 1e-3 first at step 5, and step 5 ≥ N = 3).
        assert_eq!(stops, vec![false, false, false, false, true, true]);
        assert_eq!(m.stopped_at(), Some(5));
        assert_eq!(m.step_time_ms(), Some((40.0, 60.0)));
        let text = String::from_utf8(m.out.clone()).unwrap();
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(lines.len(), 7);
        assert_eq!(lines[0], LOSS_CSV_HEADER);
        assert!(lines[6].ends_with(",1,,,,,,,"), "{}", lines[6]);
    }

    #[test]
    fn guard_checks_fill_the_guard_columns() {
        let mut m = LearningMonitor::new(Vec::new(), StopParams::default()).unwrap();
        let g = |decision, candidate| GuardReport {
            step: 4,
            decision,
            candidate,
            accepted: 0.5,
            frozen: 0.6,
            holdout: 3,
            evidence: 5,
            counts: GuardCounts {
                scored: 7,
                ..Default::default()
            },
        };
        for guard in [
            None,
            Some(g(GuardDecision::Accepted, 0.25)),
            Some(g(GuardDecision::Waiting, f64::NAN)),
        ] {
            let row = LossRow {
                step: 4,
                loss: LossTerms {
                    total: 1.0,
                    ..Default::default()
                },
                guard,
                ..Default::default()
            };
            m.on_loss(&row).unwrap();
        }
        let text = String::from_utf8(m.out.clone()).unwrap();
        let lines: Vec<_> = text.lines().collect();
        let cols = LOSS_CSV_HEADER.split(',').count();
        assert!(lines.iter().all(|l| l.split(',').count() == cols), "{text}");
        assert!(lines[1].ends_with(",0,,,,,,,"), "{}", lines[1]);
        assert!(
            lines[2].ends_with(",accepted,0.250000,0.500000,0.600000,3,5,7"),
            "{}",
            lines[2]
        );
        assert!(
            lines[3].ends_with(",waiting,,0.500000,0.600000,3,5,7"),
            "{}",
            lines[3]
        );
    }
}
