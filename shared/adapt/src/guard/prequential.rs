//! Prequential ("test-then-train") evidence for the regression guard ([`Evidence::Prequential`]).
//!
//! Held-out evidence costs training: every held-out pair is lost to the learner, a realtime
//! learner waits for `min_holdout` pairs before its first step, and a ring of two pairs makes
//! the decision a coin flip when the pairs change. Here every pair that passes the gate is
//! first evidence and then training data ([`RegressionGuard::admit`]): when it arrives, before
//! any step has trained on it, it is scored ([`Adapter::validate`]) by
//!
//! * the **candidate** (the training copy as it is then; no score when it still equals the
//!   accepted state, i.e. no step since the last decision that reset it),
//! * the **accepted** state (what inference uses then), and
//! * the **frozen** network,
//!
//! and the scores are kept in a ledger with the pair's keyframe number; then the pair goes
//! into the training buffer. Checks cost no forward pass: they decide on the ledger.
//!
//! **The candidate's evidence is its branch.** A candidate grows from the accepted state in
//! a branch of training that starts at every decision that resets it (accepted: training
//! goes on from the published state; rolled back; back to frozen). The candidate tests of
//! [`decide_weighted`] (better than the accepted state by the margin plus
//! `accept_standard_errors` standard errors, better than frozen, loss and photometric veto) run on the branch's pairs that a distinct
//! candidate scored: each pair's candidate score comes from the branch's state just before it
//! trained on that pair, the standard prequential estimate of the online learner against the
//! fixed accepted state. A branch's pairs are at most `check_every` steps apart from the state
//! they judge, and the newest weigh most (`0.5^(age / half_life)`).
//!
//! **The accepted state's evidence is everything fresh since it was formed.** When a
//! candidate is accepted, its branch's pairs stay in the ledger with the candidate score as
//! the accepted state's (the score of the process that made it, on pairs it had not seen
//! then); older pairs go (the new state has trained on them). Pairs that arrive afterwards
//! score the accepted state itself. At every check the accepted state is compared with the
//! frozen network on all these pairs (mean relative change of the deciding score, and the
//! photometric veto): worse → back to frozen; no fresh pair left (all older than `max_age`) →
//! back to frozen (`stale`). So the evidence grows with every pair instead of being two.
//!
//! Deterministic and single-threaded like the rest of the guard. The ledger keeps at most
//! [`MAX_EVIDENCE`] pairs (and none older than `max_age` frames).

use super::{
    assign, decide_weighted, Evidence, GuardDecision, GuardReport, Paired, RegressionGuard,
};
use crate::adapter::{Adapter, TrainableDepth, Validation};
use crate::error::Result;
use crate::sample::Sample;
use candle_core::Var;
use std::collections::VecDeque;

/// Most pairs the prequential ledger keeps (the oldest go first; `max_age` usually keeps it
/// far smaller: a keyframe pair every ~12 frames and a 60-frame window hold about 5).
pub const MAX_EVIDENCE: usize = 256;

/// One pair's scores, all taken when it arrived, before any step trained on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scored {
    /// Keyframe number of the pair (its age is counted from it).
    pub seq_t: u64,
    /// The candidate branch it arrived in (see [`RegressionGuard::branch`]).
    pub branch: u64,
    /// The candidate's score; `None` when the candidate was the accepted state then.
    pub candidate: Option<Validation>,
    /// The accepted state's score (after an acceptance: that of the branch that made it).
    pub accepted: Validation,
    /// The frozen network's score.
    pub frozen: Validation,
}

/// The prequential evidence of a guard.
#[derive(Debug, Default)]
pub(super) struct Ledger {
    pairs: VecDeque<Scored>,
    /// The current candidate branch (bumped at every decision that resets the candidate).
    branch: u64,
    /// The adapter's step count when the candidate last equalled the accepted state (`None`:
    /// not known, so the candidate is always scored).
    branch_step: Option<u64>,
}

impl RegressionGuard {
    /// Declares that the adapter the guard watches has taken `steps` steps and that its
    /// variables are the accepted state now (as at [`RegressionGuard::new`]): prequential
    /// scoring then skips the candidate's forward pass until the next step.
    pub fn starting_at(mut self, steps: u64) -> Self {
        self.preq.branch_step = Some(steps);
        self
    }

    /// Prequential evidence pairs held now (0 with held-out evidence).
    pub fn evidence_len(&self) -> usize {
        self.preq.pairs.len()
    }

    /// The prequential ledger, oldest pair first (for tests and diagnostics).
    pub fn evidence(&self) -> impl Iterator<Item = &Scored> + '_ {
        self.preq.pairs.iter()
    }

    /// The current candidate branch: pairs of this branch judge the candidate.
    pub fn branch(&self) -> u64 {
        self.preq.branch
    }

    /// Test-then-train: scores a pair that just arrived by the candidate (the adapter's
    /// variables, which have not trained on it), the accepted and the frozen state, and
    /// records the scores. The caller then trains on the pair. The adapter's variables are
    /// left as they were.
    pub fn admit(
        &mut self,
        adapter: &Adapter,
        net: &dyn TrainableDepth,
        sample: &Sample,
    ) -> Result<()> {
        self.observe(sample.seq_t);
        self.expire_evidence();
        let same = self.preq.branch_step == Some(adapter.steps());
        let own = adapter.validate(net, sample)?;
        let (candidate, accepted, frozen) = match (same, self.accepted_is_frozen) {
            (true, true) => (None, own, own),
            (true, false) => (
                None,
                own,
                self.score_as(Kept::Frozen, adapter, net, sample)?,
            ),
            (false, true) => {
                let frozen = self.score_as(Kept::Frozen, adapter, net, sample)?;
                (Some(own), frozen, frozen)
            }
            (false, false) => (
                Some(own),
                self.score_as(Kept::Accepted, adapter, net, sample)?,
                self.score_as(Kept::Frozen, adapter, net, sample)?,
            ),
        };
        if self.preq.pairs.len() == MAX_EVIDENCE {
            self.preq.pairs.pop_front();
            self.counts.expired += 1;
        }
        self.preq.pairs.push_back(Scored {
            seq_t: sample.seq_t,
            branch: self.preq.branch,
            candidate,
            accepted,
            frozen,
        });
        self.counts.scored += 1;
        Ok(())
    }

    /// Scores `sample` with the adapter's variables set to a kept state, then restores them.
    fn score_as(
        &mut self,
        which: Kept,
        adapter: &Adapter,
        net: &dyn TrainableDepth,
        sample: &Sample,
    ) -> Result<Validation> {
        let vars = adapter.vars();
        assign(&self.candidate, vars)?;
        let state: &[Var] = match which {
            Kept::Frozen => &self.frozen,
            Kept::Accepted => &self.accepted,
        };
        let scored = assign(vars, state).and_then(|()| adapter.validate(net, sample));
        assign(vars, &self.candidate)?;
        scored
    }

    /// Drops ledger pairs older than `max_age` frames.
    fn expire_evidence(&mut self) {
        let (now, max_age) = (self.now, self.params.max_age);
        if max_age == 0 {
            return;
        }
        let before = self.preq.pairs.len();
        self.preq
            .pairs
            .retain(|p| now.saturating_sub(p.seq_t) <= max_age);
        self.counts.expired += (before - self.preq.pairs.len()) as u64;
    }

    /// The prequential check (module docs): decides on the ledger and leaves the adapter's
    /// variables at the state to go on training from.
    pub(super) fn check_prequential(
        &mut self,
        adapter: &mut Adapter,
        vars: &[Var],
        mut report: GuardReport,
    ) -> Result<GuardReport> {
        debug_assert_eq!(self.params.evidence, Evidence::Prequential);
        self.expire_evidence();
        let (now, half_life, branch) = (self.now, self.params.half_life, self.preq.branch);
        let weight = |seq: u64| match half_life > 0.0 {
            true => 0.5f64.powf(now.saturating_sub(seq) as f64 / half_life),
            false => 1.0,
        };
        let (scores, weights): (Vec<[Validation; 3]>, Vec<f64>) = self
            .preq
            .pairs
            .iter()
            .filter(|p| p.branch == branch)
            .filter_map(|p| Some(([p.candidate?, p.accepted, p.frozen], weight(p.seq_t))))
            .unzip();
        // The candidate tests only: whether the accepted state must go back to frozen is
        // judged below on all of its evidence.
        let judged = decide_weighted(&scores, &weights, true, &self.params);
        report.holdout = judged.pairs;
        report.evidence = self.preq.pairs.len();
        (report.candidate, report.accepted, report.frozen) = judged.means;
        let decision = match (judged.decision, self.accepted_is_frozen) {
            (GuardDecision::Accepted, _) | (_, true) => judged.decision,
            (undecided, false) => match self.accepted_worse_than_frozen(&weight) {
                None => {
                    self.counts.stale += 1;
                    GuardDecision::RolledBackToFrozen
                }
                Some(true) => GuardDecision::RolledBackToFrozen,
                Some(false) => undecided,
            },
        };
        match decision {
            GuardDecision::Accepted => {
                assign(&self.accepted, vars)?;
                self.accepted_is_frozen = false;
                self.accepted_optimizer = Some(adapter.optimizer_state()?);
                // The branch's pairs vouch for the state it made; older ones were trained on.
                self.preq.pairs.retain(|p| p.branch == branch);
                for p in self.preq.pairs.iter_mut() {
                    p.accepted = p.candidate.unwrap_or(p.accepted);
                }
            }
            GuardDecision::RolledBack => {
                assign(vars, &self.accepted)?;
                adapter.reset_optimizer()?;
                self.accepted_optimizer = None;
            }
            GuardDecision::RolledBackToFrozen => {
                self.roll_back_to_frozen(adapter, vars)?;
                for p in self.preq.pairs.iter_mut() {
                    p.accepted = p.frozen;
                }
            }
            GuardDecision::Waiting | GuardDecision::Pending => {}
        }
        if !matches!(decision, GuardDecision::Waiting | GuardDecision::Pending) {
            // The candidate is the accepted state again: a new branch begins.
            self.preq.branch += 1;
            self.preq.branch_step = Some(adapter.steps());
        }
        report.decision = decision;
        self.counts.add(decision);
        report.counts = self.counts;
        Ok(report)
    }

    /// The accepted state against the frozen network over every ledger pair where both scores
    /// are finite: `Some(true)` when it is worse by the deciding score's weighted mean
    /// relative change or (veto) by the photometric error's, `None` without such a pair.
    fn accepted_worse_than_frozen(&self, weight: &dyn Fn(u64) -> f64) -> Option<bool> {
        let score = self.params.score;
        let usable: Vec<(&Scored, f64)> = self
            .preq
            .pairs
            .iter()
            .filter(|p| score.of(&p.accepted).is_finite() && score.of(&p.frozen).is_finite())
            .map(|p| (p, weight(p.seq_t)))
            .collect();
        if usable.is_empty() {
            return None;
        }
        let by = |f: &dyn Fn(&Validation) -> f64| {
            Paired::weighted(
                usable
                    .iter()
                    .map(|(p, w)| (f(&p.accepted), f(&p.frozen), *w)),
            )
        };
        let drop = |p: Paired| self.params.roll_back.drops_accepted(&p);
        let worse = drop(by(&|v| score.of(v)));
        let veto = self.params.photometric_veto && drop(by(&|v| v.photometric));
        Some(worse || veto)
    }
}

/// A state the guard keeps besides the candidate.
#[derive(Debug, Clone, Copy)]
enum Kept {
    Frozen,
    Accepted,
}

#[cfg(test)]
mod tests;
