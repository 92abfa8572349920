//! The regression guard: learning may only ever make the published depth better.
//!
//! A robot cannot check ground truth, so the learner checks itself on data it has not trained
//! on. Where that data comes from is [`Evidence`] (`adapt.guard.evidence`):
//!
//! * **prequential** (test-then-train, [`prequential`]): every pair is scored when it arrives,
//!   before any step has trained on it, and then trained on; no pair is lost, learning starts
//!   at the first batch, the evidence grows to every fresh pair, and checks decide on the
//!   scores kept per pair (no forward pass). The decision rule below is the same; what
//!   differs is which pairs judge (see that module);
//! * **holdout** (the rest of this page): pairs are held out in a ring, never trained on.
//!
//! Every `holdout_every`-th pair that reaches the learner is held out in a small ring
//! (newest replace oldest, so the set follows the scene). Every `check_every` learning steps
//! the guard scores three refiner states on every held-out pair ([`Adapter::validate`]):
//!
//! * the **candidate** (the training copy as it is now),
//! * the **last accepted** refiners (what inference uses),
//! * the **frozen** network (fresh refiners: the network as shipped).
//!
//! Each state gets three scores per pair ([`Validation`]): the **sparse depth error**, the
//! scale-invariant relative error of its depth at the pair's triangulated SLAM points (the
//! AbsRel of depth evaluation with SDD's points in place of ground truth), the
//! **self-supervised loss** the learner minimises, and the **photometric error** of the pair
//! (`L_p`'s SSIM + L1 without the `W_s` weight, which the state's own depth would set, with
//! the depth median-scaled to the pair's SDD depth so that neither its scale nor a fit to
//! the points can lower it). `score` (default the sparse error) decides; with
//! `photometric_veto` the photometric error must agree. The photometric loss alone had let
//! the guard accept refiners that scored 5 % better on it and were 14 % worse in AbsRel than
//! the frozen network on the frames they then served (poison bench, issue 11). States are
//! compared pair by pair ([`Paired`]: weighted mean and standard error of the relative
//! change), so the bar scales with how much the held-out pairs disagree.
//!
//! **Fresh evidence.** Every keyframe event ages the held-out pairs ([`RegressionGuard::observe`]:
//! the age of a pair is the frames between its keyframe and the newest one, so a stretch of
//! gated pairs ages them too). Pairs older than `max_age` frames expire; in every comparison
//! a pair weighs `0.5^(age / half_life)`, so the newest evidence counts most. An accepted
//! state is re-judged against the frozen network at every check on the pairs that are fresh
//! then, and when fewer than `min_holdout` are left it goes back to the frozen network
//! (`stale` in [`GuardCounts`]): a state validated on where the camera was is not vouched for
//! where it goes.
//!
//! Decision ([`GuardDecision`], [`decide_weighted`]; `k` = `accept_standard_errors`,
//! default 0, and [`RollBack`], default [`RollBack::WhenWorse`]):
//! * candidate better than the accepted state by `margin` plus `k` standard errors (default:
//!   on the mean), better than the frozen network by `k` standard errors, its
//!   self-supervised loss not worse than the accepted state's by more than `margin`, and
//!   (veto) its photometric error below the frozen network's and not above the accepted
//!   state's by more than `margin` → **Accepted**: published;
//! * else, the accepted state worse than the frozen network on the fresh pairs by the
//!   deciding score or (veto) by the photometric error — by more than one standard error
//!   (`WhenWorse`) or on the mean (`UnlessBetter`) — or no fresh pair left →
//!   **RolledBackToFrozen**: accepted state and training copy become the frozen network;
//! * else, the candidate worse than the accepted state — by `margin` plus one standard error
//!   (`WhenWorse`) or on the mean, equal included (`UnlessBetter`) — or non-finite →
//!   **RolledBack**: the training copy returns to the accepted state;
//! * else → **Pending**: nothing is published and training goes on from the candidate.
//!   Rolling candidates back on noise locks learning in at an early state (each restart from
//!   the accepted state with fresh optimiser moments gets only `check_every` steps to beat
//!   it): measured on the poison bench with held-out evidence, 37 of 46 checks. With
//!   held-out evidence and acceptance at one standard error, keeping also candidates a
//!   little *worse* (`WhenWorse`) measured worse over the whole poison-bench run (AbsRel vs
//!   frozen −5.8 % against −14.1 %); with prequential evidence and acceptance on the mean it
//!   is the default, measured better on every dev setting (figures in
//!   `sol_config::adapt::GuardConfig::roll_back`'s doc).
//!
//! **The +18 % of the poisoned window is not the poison** (measured on the bench, 7-Scenes,
//! `--poison-from 40 --poison-count 20`, one thread; figures are means of `frames.csv`'s
//! per-frame AbsRel, the report's `during_abs_rel_change` of the same 5° run is +18.27 %):
//! with `--poison-deg 0` the window (frames 123–180) is +18.16 % against the frozen
//! network, exactly as with 5°. The
//! corrupted pairs never reached the learner or the held-out ring: SDD's triangulation
//! (2 px reprojection test) kept 0–3 points of each, below the 20 a sample needs; since the
//! gate's pose-consistency check ([`crate::gate::consistency`]) they are refused and counted
//! (`inconsistent_pose`, all 20). With that test off (`adapt.sdd.max_reproj_px = 0`) the
//! poison does reach training, and the window is still +18.16 % with the guard (with or
//! without the gate), −9.68 % without guard and gate. What fails is the guard itself: it
//! accepts a state at step 8 and 16 on 2–3 held-out pairs (9–13 % better than frozen in
//! sparse error) and, every later candidate scoring within ±1 % of it, serves that state
//! through frames 123–180, where it is 18 % worse than frozen on ground truth while its
//! sparse error on the held-out pairs of that stretch still says 5–9 % better.
//!
//! **Which score, and fresh evidence, measured** (`adapt_offline --guard-diag` writes each
//! check's per-pair scores beside each state's ground-truth AbsRel on the pair's keyframe;
//! `tools/guard_score_corr.py` ranks them; poison bench 300 frames, main's rule). The
//! relative change of a state against frozen per pair (228 pairs) tracks the change of its
//! ground-truth AbsRel with Spearman 0.228 (sparse), 0.120 (loss), 0.225 (photometric), sign
//! agreement 0.583 / 0.535 / 0.618; averaged per check (41 checks) −0.037 / 0.186 / 0.251.
//! No score is good alone; the sparse and the photometric error fail on different pairs
//! (keyframe 108, the newest before the window: sparse −10 % for the accepted state,
//! photometric +2.4 %, ground truth +3.2 %), so the photometric error vetoes. With the
//! defaults (`max_age` 60, `half_life` 20 frames, veto) the bench's accepted state goes back
//! to frozen at step 28 (keyframe 108 held out) instead of serving frames 123–180: window
//! +18.19 % -> +0.00 %, from the window to the end +3.62 % -> +2.84 % (floor +2 %). **Not
//! covered**: the excess is frames 260–299 (+7 %, +5 %, +31 %, +13 % per 10 frames), served
//! by the state accepted at step 84 on four fresh pairs on which both sparse (−9..−33 %) and
//! photometric error (−6..−11 %) and ground truth (−13..−23 %) agreed it was better; on the
//! next pair (keyframe 285) ground truth says +38 % while sparse says −14 % and photometric
//! −18 %: both self-supervised scores are wrong there, in the same direction.
//!
//! **Evidence on demand.** A realtime learner sees few usable pairs: in the README main job
//! (7-Scenes, 30 Hz, 2 cores) 61 pairs passed the gate in 1000 frames, one every ~16 frames,
//! so every 5th held out gave one per ~80 frames and a 60-frame window never held
//! `min_holdout` = 2 (14 of 14 checks waiting, nothing ever published). With
//! `hold_out_when_short` a pair is also held out whenever fewer than `min_holdout` fresh
//! pairs are held; where pairs come often (learner-paced runs, the poison bench) the periodic
//! rule already keeps the ring full and little changes.
//!
//! A rollback also resets the optimiser's moments (they belong to the abandoned trajectory);
//! the step count and so the learning-rate schedule continue. Until `min_holdout` pairs with
//! enough triangulated points are held out nothing can be judged: the decision is
//! **Waiting**, the candidate keeps training and inference keeps the accepted (initially
//! frozen) refiners.
//!
//! Scores of the frozen and the accepted state are kept per held-out pair and only computed
//! for pairs that are new (or after an accepted state changed), so a check costs about one
//! forward pass per held-out pair. All state copies go into variables allocated once
//! (`Var::set` copies in place). Everything is deterministic and runs in one thread.

use crate::adapter::{Adapter, TrainableDepth, Validation};
use crate::error::{AdaptError, Result};
use crate::sample::Sample;
use candle_core::{Tensor, Var};
use sol_networks::AdamState;
use std::collections::VecDeque;

/// Settings of the guard (see `sol_config::adapt::GuardConfig` for the defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardParams {
    /// False: no pair is held out, every state is published (the paper's behaviour).
    pub enabled: bool,
    /// Every this-many-th offered pair is held out (held-out evidence only).
    pub holdout_every: u32,
    /// Held-out pairs kept (held-out evidence only).
    pub holdout_size: usize,
    /// Pairs needed before a candidate can be judged (held out; prequential: scored on
    /// arrival by a candidate of the current branch).
    pub min_holdout: usize,
    /// Learning steps between two checks.
    pub check_every: u32,
    /// Relative margin the candidate must beat the accepted state by.
    pub margin: f64,
    /// Held-out pairs whose keyframe is more than this many frames older than the newest
    /// keyframe the learner saw expire (0 = never): evidence stays fresh.
    pub max_age: u64,
    /// The per-pair score that decides.
    pub score: GuardScore,
    /// The photometric error can veto: no acceptance unless it too says the candidate is
    /// better than frozen (and not worse than the accepted state by more than `margin`), and
    /// the accepted state goes back to frozen when it says frozen is better.
    pub photometric_veto: bool,
    /// Frames after which a held-out pair weighs half as much in every comparison (0 = all
    /// pairs weigh the same).
    pub half_life: f64,
    /// Hold out on demand: a pair is held out whenever fewer than `min_holdout` fresh pairs
    /// are held, besides every `holdout_every`-th, so that evidence stays both fresh and
    /// plentiful when usable pairs come rarely (a realtime learner, a slow camera). Held-out
    /// evidence only.
    pub hold_out_when_short: bool,
    /// Where the evidence comes from: held-out pairs or every pair, scored on arrival.
    pub evidence: Evidence,
    /// When a candidate or the accepted state is given up.
    pub roll_back: RollBack,
    /// Standard errors beyond the margin a candidate's mean gain must reach to be accepted.
    pub accept_standard_errors: f64,
}

/// When the guard gives a state up: the candidate (back to the accepted state, its training
/// discarded) or the accepted state (back to the frozen network).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RollBack {
    /// Whenever the evidence's mean does not say it is better: a candidate whose mean change
    /// against the accepted state is ≥ 0, an accepted state whose mean against frozen is > 0
    /// (or, with the veto, whose photometric mean is).
    UnlessBetter,
    /// Only on evidence of harm: a candidate worse than the accepted state by more than the
    /// margin plus one standard error, an accepted state worse than frozen by more than one
    /// standard error (deciding score or, with the veto, photometric error). A candidate that
    /// is neither accepted nor rolled back stays pending: unpublished, it trains on.
    WhenWorse,
}

impl RollBack {
    /// Whether a candidate goes back to the accepted state, by its paired comparison with
    /// it (relative changes: positive = the candidate is worse).
    pub fn drops_candidate(self, cand_vs_accepted: &Paired, margin: f64) -> bool {
        match self {
            Self::UnlessBetter => cand_vs_accepted.mean >= 0.0,
            Self::WhenWorse => cand_vs_accepted.worse_by(margin),
        }
    }

    /// Whether the accepted state goes back to the frozen network, by one paired comparison
    /// with it (the deciding score's, or the photometric veto's).
    pub fn drops_accepted(self, accepted_vs_frozen: &Paired) -> bool {
        match self {
            Self::UnlessBetter => accepted_vs_frozen.mean > 0.0,
            Self::WhenWorse => accepted_vs_frozen.worse_by(0.0),
        }
    }
}

impl From<sol_config::adapt::GuardRollBackConfig> for RollBack {
    fn from(c: sol_config::adapt::GuardRollBackConfig) -> Self {
        use sol_config::adapt::GuardRollBackConfig as C;
        match c {
            C::UnlessBetter => Self::UnlessBetter,
            C::WhenWorse => Self::WhenWorse,
        }
    }
}

/// The guard's source of evidence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Evidence {
    /// Every `holdout_every`-th pair (and on demand) is held out in a ring, never trained on,
    /// and re-scored by the candidate at every check.
    Holdout,
    /// Test-then-train ([`prequential`]): every pair is scored when it arrives, by states
    /// that have not trained on it, and then trained on.
    Prequential,
}

impl From<sol_config::adapt::GuardEvidenceConfig> for Evidence {
    fn from(c: sol_config::adapt::GuardEvidenceConfig) -> Self {
        use sol_config::adapt::GuardEvidenceConfig as C;
        match c {
            C::Holdout => Self::Holdout,
            C::Prequential => Self::Prequential,
        }
    }
}

/// Which per-pair validation score decides ([`Validation`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuardScore {
    /// Scale-invariant relative depth error at the triangulated points.
    Sparse,
    /// The self-supervised loss (the training objective).
    Loss,
    /// Unweighted, scale-aligned photometric error of the pair.
    Photometric,
}

impl GuardScore {
    /// The score of one validation.
    pub fn of(self, v: &Validation) -> f64 {
        match self {
            Self::Sparse => v.sparse_rel,
            Self::Loss => v.loss,
            Self::Photometric => v.photometric,
        }
    }
}

impl From<sol_config::adapt::GuardScoreConfig> for GuardScore {
    fn from(c: sol_config::adapt::GuardScoreConfig) -> Self {
        use sol_config::adapt::GuardScoreConfig as C;
        match c {
            C::Sparse => Self::Sparse,
            C::Loss => Self::Loss,
            C::Photometric => Self::Photometric,
        }
    }
}

impl Default for GuardParams {
    fn default() -> Self {
        Self::from(&sol_config::adapt::GuardConfig::default())
    }
}

impl From<&sol_config::adapt::GuardConfig> for GuardParams {
    fn from(c: &sol_config::adapt::GuardConfig) -> Self {
        Self {
            enabled: c.enabled,
            holdout_every: c.holdout_every,
            holdout_size: c.holdout_size as usize,
            min_holdout: c.min_holdout as usize,
            check_every: c.check_every,
            margin: c.margin,
            max_age: c.max_age_frames,
            score: c.score.into(),
            photometric_veto: c.photometric_veto,
            half_life: c.half_life_frames,
            hold_out_when_short: c.hold_out_when_short,
            evidence: c.evidence.into(),
            roll_back: c.roll_back.into(),
            accept_standard_errors: c.accept_standard_errors,
        }
    }
}

/// What one check decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GuardDecision {
    /// Too few held-out pairs: nothing judged, nothing published.
    Waiting,
    /// The candidate became the accepted state (published).
    Accepted,
    /// The training copy went back to the last accepted state.
    RolledBack,
    /// The frozen network scored best: accepted state and training copy are the frozen one.
    RolledBackToFrozen,
    /// The candidate is better than the accepted state, but not by enough: not published,
    /// training goes on from it.
    Pending,
}

impl GuardDecision {
    /// Code used in `loss.csv`'s `guard` column: 1 waiting, 2 accepted, 3 rolled back,
    /// 4 rolled back to frozen, 5 pending (0 = no check at that step).
    pub fn code(self) -> u32 {
        match self {
            Self::Waiting => 1,
            Self::Accepted => 2,
            Self::RolledBack => 3,
            Self::RolledBackToFrozen => 4,
            Self::Pending => 5,
        }
    }

    /// Inverse of [`GuardDecision::code`] (`None` for 0 or unknown codes).
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            1 => Some(Self::Waiting),
            2 => Some(Self::Accepted),
            3 => Some(Self::RolledBack),
            4 => Some(Self::RolledBackToFrozen),
            5 => Some(Self::Pending),
            _ => None,
        }
    }
}

/// One check: the decision and the three states' mean sparse depth errors over the held-out
/// pairs that can judge (NaN while waiting). `loss.csv`'s `val_*` columns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardReport {
    /// Learning step of the check.
    pub step: u64,
    /// What was decided.
    pub decision: GuardDecision,
    /// Mean sparse depth error of the candidate.
    pub candidate: f64,
    /// Mean sparse depth error of the last accepted state (before the decision).
    pub accepted: f64,
    /// Mean sparse depth error of the frozen network.
    pub frozen: f64,
    /// Held-out pairs that could judge (enough triangulated points); prequential: the
    /// evidence pairs that judged the candidate (scored on arrival since its branch began).
    pub holdout: usize,
    /// Prequential: evidence pairs kept at this check for the accepted state (fresh pairs
    /// since it was formed, including those that accepted it); holdout: the held-out pairs.
    pub evidence: usize,
    /// The guard's counts after this check (cumulative), for the run report.
    pub counts: GuardCounts,
}

/// Decisions counted since the guard was built (serialised as `adapt_offline`'s summary).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct GuardCounts {
    /// Checks that could not judge yet.
    pub waiting: u64,
    /// Candidates accepted.
    pub accepted: u64,
    /// Rollbacks to the last accepted state.
    pub rolled_back: u64,
    /// Rollbacks to the frozen network.
    pub rolled_back_to_frozen: u64,
    /// Checks that found the candidate better but not by enough (training went on).
    pub pending: u64,
    /// Pairs held out (never trained on).
    pub held_out: u64,
    /// Of `held_out`: held out because fewer than `min_holdout` fresh pairs were held
    /// (`hold_out_when_short`).
    pub held_out_on_demand: u64,
    /// Held-out pairs that expired (older than `max_age`).
    pub expired: u64,
    /// Of `rolled_back_to_frozen`: because no fresh evidence was left for the accepted state.
    pub stale: u64,
    /// Prequential: pairs scored on arrival (each then trained on).
    pub scored: u64,
}

impl GuardCounts {
    /// Counts one decision.
    pub fn add(&mut self, d: GuardDecision) {
        match d {
            GuardDecision::Waiting => self.waiting += 1,
            GuardDecision::Accepted => self.accepted += 1,
            GuardDecision::RolledBack => self.rolled_back += 1,
            GuardDecision::RolledBackToFrozen => self.rolled_back_to_frozen += 1,
            GuardDecision::Pending => self.pending += 1,
        }
    }
}

struct Held {
    sample: Sample,
    frozen: Option<Validation>,
    accepted: Option<Validation>,
    candidate: Validation,
}

/// Not scored yet.
const UNSCORED: Validation = Validation {
    loss: f64::NAN,
    sparse_rel: f64::NAN,
    photometric: f64::NAN,
};

/// The guard's state: held-out pairs and the accepted / frozen refiner values.
pub struct RegressionGuard {
    params: GuardParams,
    offered: u64,
    /// Newest keyframe sequence number seen ([`RegressionGuard::observe`]).
    now: u64,
    held: VecDeque<Held>,
    accepted: Vec<Var>,
    frozen: Vec<Var>,
    /// Scratch copy of the candidate while other states are scored.
    candidate: Vec<Var>,
    accepted_is_frozen: bool,
    /// The optimiser state of the accepted refiners, taken when they were accepted (`None`
    /// = fresh moments: the initial state, or after a roll-back).
    accepted_optimizer: Option<AdamState>,
    counts: GuardCounts,
    /// The prequential evidence (empty with [`Evidence::Holdout`]).
    preq: prequential::Ledger,
}

impl std::fmt::Debug for RegressionGuard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RegressionGuard")
            .field("params", &self.params)
            .field("held", &self.held.len())
            .field("counts", &self.counts)
            .finish()
    }
}

fn terr(op: &'static str) -> impl Fn(candle_core::Error) -> AdaptError {
    move |source| AdaptError::Tensor { op, source }
}

fn copies(vars: &[Var]) -> Result<Vec<Var>> {
    vars.iter()
        .map(|v| Var::from_tensor(&v.as_tensor().copy()?))
        .collect::<candle_core::Result<Vec<_>>>()
        .map_err(terr("guard copy"))
}

fn assign(dst: &[Var], src: &[Var]) -> Result<()> {
    for (d, s) in dst.iter().zip(src) {
        d.set(s.as_tensor()).map_err(terr("guard set"))?;
    }
    Ok(())
}

impl RegressionGuard {
    /// A guard over the learner's `vars`, whose current values are the accepted state (what
    /// inference starts with). `frozen`: the values that give the frozen network, in the order
    /// of `vars`; `None` = the current values (a fresh learner).
    pub fn new(params: GuardParams, vars: &[Var], frozen: Option<Vec<Tensor>>) -> Result<Self> {
        if params.holdout_every < 2 || params.check_every == 0 || params.holdout_size == 0 {
            return Err(AdaptError::InvalidParam {
                name: "guard",
                value: format!("{params:?}"),
                reason: "need holdout_every >= 2, check_every > 0, holdout_size > 0",
            });
        }
        let accepted = copies(vars)?;
        let (frozen, accepted_is_frozen) = match frozen {
            None => (copies(vars)?, true),
            Some(t) => {
                if t.len() != vars.len() {
                    return Err(AdaptError::InvalidParam {
                        name: "frozen",
                        value: format!("{} tensors", t.len()),
                        reason: "need one frozen tensor per trainable variable",
                    });
                }
                let f = t
                    .iter()
                    .map(Var::from_tensor)
                    .collect::<candle_core::Result<Vec<_>>>()
                    .map_err(terr("guard frozen"))?;
                (f, false)
            }
        };
        Ok(Self {
            params,
            offered: 0,
            now: 0,
            held: VecDeque::with_capacity(params.holdout_size),
            candidate: copies(vars)?,
            accepted,
            frozen,
            accepted_is_frozen,
            accepted_optimizer: None,
            counts: GuardCounts::default(),
            preq: prequential::Ledger::default(),
        })
    }

    /// The settings.
    pub fn params(&self) -> &GuardParams {
        &self.params
    }

    /// Decisions and held-out pairs so far.
    pub fn counts(&self) -> GuardCounts {
        self.counts
    }

    /// Held-out pairs now.
    pub fn holdout_len(&self) -> usize {
        self.held.len()
    }

    /// The held-out pairs with the scores of the last check, oldest first: the sample and its
    /// `[candidate, accepted, frozen]` validations (NaN where not scored yet). For diagnostics
    /// (e.g. comparing the guard's score with ground truth offline).
    pub fn held_scores(&self) -> impl Iterator<Item = (&Sample, [Validation; 3])> + '_ {
        self.held.iter().map(|h| {
            let f = h.frozen.unwrap_or(UNSCORED);
            (&h.sample, [h.candidate, h.accepted.unwrap_or(f), f])
        })
    }

    /// A keyframe event with sequence number `seq` happened (whether its pair was used,
    /// gated or failed): held-out pairs age by the frames between them and the newest
    /// keyframe, so a stretch without usable pairs ages the evidence too.
    pub fn observe(&mut self, seq: u64) {
        self.now = self.now.max(seq);
    }

    /// Drops the held-out pairs older than `max_age` frames.
    fn expire(&mut self) {
        let (now, max_age) = (self.now, self.params.max_age);
        if max_age == 0 {
            return;
        }
        let before = self.held.len();
        self.held
            .retain(|h| now.saturating_sub(h.sample.seq_t) <= max_age);
        self.counts.expired += (before - self.held.len()) as u64;
    }

    /// Offers a pair that passed the gate and returns it when it is to be trained on:
    /// prequential evidence scores it first ([`RegressionGuard::admit`]) and always returns
    /// it; held-out evidence routes it ([`RegressionGuard::route`]: `None` = held out).
    pub fn offer(
        &mut self,
        sample: Sample,
        adapter: &Adapter,
        net: &dyn TrainableDepth,
    ) -> Result<Option<Sample>> {
        match (self.params.enabled, self.params.evidence) {
            (true, Evidence::Prequential) => {
                self.admit(adapter, net, &sample)?;
                Ok(Some(sample))
            }
            _ => Ok(self.route(sample)),
        }
    }

    /// Offers a pair that passed the gate: `Some` = train on it, `None` = held out.
    pub fn route(&mut self, sample: Sample) -> Option<Sample> {
        if !self.params.enabled {
            return Some(sample);
        }
        self.observe(sample.seq_t);
        self.expire();
        self.offered += 1;
        let periodic = self
            .offered
            .is_multiple_of(self.params.holdout_every as u64);
        let short = self.params.hold_out_when_short && self.held.len() < self.params.min_holdout;
        if !periodic && !short {
            return Some(sample);
        }
        if short {
            // The next periodic hold-out comes `holdout_every` pairs after this one.
            self.offered = 0;
            self.counts.held_out_on_demand += 1;
        }
        if self.held.len() == self.params.holdout_size {
            self.held.pop_front();
        }
        self.held.push_back(Held {
            sample,
            frozen: None,
            accepted: None,
            candidate: UNSCORED,
        });
        self.counts.held_out += 1;
        None
    }

    /// True when a check is due after learning step `step`.
    pub fn due(&self, step: u64) -> bool {
        self.params.enabled
            && step > 0
            && step.is_multiple_of(self.params.check_every.max(1) as u64)
    }

    /// Scores the candidate (the adapter's variables now), the accepted and the frozen state,
    /// decides, and leaves the adapter's variables at the state to go on training from (the
    /// candidate, or the rolled-back one with fresh optimiser moments). `step` labels the report.
    pub fn check(
        &mut self,
        adapter: &mut Adapter,
        net: &dyn TrainableDepth,
        step: u64,
    ) -> Result<GuardReport> {
        let vars = adapter.vars().to_vec();
        let mut report = GuardReport {
            step,
            decision: GuardDecision::Waiting,
            candidate: f64::NAN,
            accepted: f64::NAN,
            frozen: f64::NAN,
            holdout: self.held.len(),
            evidence: self.held.len(),
            counts: self.counts,
        };
        if self.params.evidence == Evidence::Prequential {
            return self.check_prequential(adapter, &vars, report);
        }
        self.expire();
        report.holdout = self.held.len();
        report.evidence = self.held.len();
        if self.held.len() < self.params.min_holdout.max(1) {
            if !self.accepted_is_frozen {
                // No fresh evidence is left for the accepted state: it goes back to frozen.
                report.decision = GuardDecision::RolledBackToFrozen;
                self.roll_back_to_frozen(adapter, &vars)?;
                self.counts.stale += 1;
            }
            self.counts.add(report.decision);
            report.counts = self.counts;
            return Ok(report);
        }
        self.score_missing(adapter, net, &vars)?;
        for h in self.held.iter_mut() {
            h.candidate = adapter.validate(net, &h.sample)?;
        }
        let scores: Vec<[Validation; 3]> = self
            .held
            .iter()
            .map(|h| {
                let f = h.frozen.unwrap_or(UNSCORED);
                [h.candidate, h.accepted.unwrap_or(f), f]
            })
            .collect();
        let (now, half_life) = (self.now, self.params.half_life);
        let weights: Vec<f64> = self
            .held
            .iter()
            .map(|h| match half_life > 0.0 {
                true => 0.5f64.powf(now.saturating_sub(h.sample.seq_t) as f64 / half_life),
                false => 1.0,
            })
            .collect();
        let mut judged = decide_weighted(&scores, &weights, self.accepted_is_frozen, &self.params);
        if judged.decision == GuardDecision::Waiting && !self.accepted_is_frozen {
            judged.decision = GuardDecision::RolledBackToFrozen;
            self.counts.stale += 1;
        }
        report.decision = judged.decision;
        report.holdout = judged.pairs;
        (report.candidate, report.accepted, report.frozen) = judged.means;
        match report.decision {
            GuardDecision::Accepted => {
                assign(&self.accepted, &vars)?;
                self.accepted_is_frozen = false;
                self.accepted_optimizer = Some(adapter.optimizer_state()?);
                self.held
                    .iter_mut()
                    .for_each(|h| h.accepted = Some(h.candidate));
            }
            GuardDecision::RolledBack => {
                assign(&vars, &self.accepted)?;
                adapter.reset_optimizer()?;
                self.accepted_optimizer = None;
            }
            GuardDecision::RolledBackToFrozen => self.roll_back_to_frozen(adapter, &vars)?,
            GuardDecision::Waiting | GuardDecision::Pending => {}
        }
        self.counts.add(report.decision);
        report.counts = self.counts;
        Ok(report)
    }

    /// Accepted state and training copy become the frozen network (fresh optimiser moments).
    fn roll_back_to_frozen(&mut self, adapter: &mut Adapter, vars: &[Var]) -> Result<()> {
        assign(&self.accepted, &self.frozen)?;
        assign(vars, &self.frozen)?;
        self.accepted_is_frozen = true;
        self.held.iter_mut().for_each(|h| h.accepted = h.frozen);
        adapter.reset_optimizer()?;
        self.accepted_optimizer = None;
        Ok(())
    }

    /// The optimiser state that belongs to the accepted refiners (`None` = fresh moments), for
    /// a checkpoint of the accepted state.
    pub fn accepted_optimizer(&self) -> Option<&AdamState> {
        self.accepted_optimizer.as_ref()
    }

    /// Runs `f` with the adapter's variables set to the accepted state (e.g. to snapshot what
    /// inference should use while the candidate is not judged yet), then restores the candidate.
    pub fn with_accepted<T>(&mut self, vars: &[Var], f: impl FnOnce() -> T) -> Result<T> {
        assign(&self.candidate, vars)?;
        assign(vars, &self.accepted)?;
        let out = f();
        assign(vars, &self.candidate)?;
        Ok(out)
    }

    /// Scores the frozen and accepted states on held-out pairs that lack them; restores the
    /// candidate afterwards.
    fn score_missing(
        &mut self,
        adapter: &Adapter,
        net: &dyn TrainableDepth,
        vars: &[Var],
    ) -> Result<()> {
        let need_frozen = self.held.iter().any(|h| h.frozen.is_none());
        let need_accepted =
            !self.accepted_is_frozen && self.held.iter().any(|h| h.accepted.is_none());
        if !need_frozen && !need_accepted {
            return Ok(());
        }
        assign(&self.candidate, vars)?;
        let result = (|| {
            if need_frozen {
                assign(vars, &self.frozen)?;
                for h in self.held.iter_mut().filter(|h| h.frozen.is_none()) {
                    h.frozen = Some(adapter.validate(net, &h.sample)?);
                }
            }
            if self.accepted_is_frozen {
                self.held.iter_mut().for_each(|h| h.accepted = h.frozen);
            } else if need_accepted {
                assign(vars, &self.accepted)?;
                for h in self.held.iter_mut().filter(|h| h.accepted.is_none()) {
                    h.accepted = Some(adapter.validate(net, &h.sample)?);
                }
            }
            Ok(())
        })();
        assign(vars, &self.candidate)?;
        result
    }
}

/// A paired comparison of state A with state B over the held-out pairs: the relative
/// change `a / b − 1` of the sparse depth error per pair, its mean and the standard error of
/// that mean. Pairs where either error is not finite are left out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paired {
    /// Mean relative change (negative: A is better).
    pub mean: f64,
    /// Standard error of the mean (0 with one pair).
    pub se: f64,
    /// Pairs compared.
    pub n: usize,
}

impl Paired {
    /// Compares `a` with `b`, pair by pair, every pair weighing the same.
    pub fn of(a: impl Iterator<Item = f64>, b: impl Iterator<Item = f64>) -> Self {
        Self::weighted(a.zip(b).map(|(x, y)| (x, y, 1.0)))
    }

    /// Compares `a` with `b` over `(a, b, weight)` per pair: the weighted mean of the relative
    /// changes and its standard error with Kish's effective number of pairs
    /// `(Σw)² / Σw²` (equal weights: the plain mean and standard error).
    pub fn weighted(pairs: impl Iterator<Item = (f64, f64, f64)>) -> Self {
        let (mut n, mut sw, mut sw2, mut swr, mut swr2) = (0usize, 0f64, 0f64, 0f64, 0f64);
        for (x, y, w) in pairs {
            if x.is_finite() && y.is_finite() && w > 0.0 {
                let r = (x - y) / y.max(1e-9);
                n += 1;
                sw += w;
                sw2 += w * w;
                swr += w * r;
                swr2 += w * r * r;
            }
        }
        if n == 0 {
            return Self {
                mean: f64::NAN,
                se: f64::NAN,
                n,
            };
        }
        let mean = swr / sw;
        let n_eff = sw * sw / sw2;
        let var = if n > 1 && n_eff > 1.0 + 1e-9 {
            ((swr2 / sw - mean * mean) * n_eff / (n_eff - 1.0)).max(0.0)
        } else {
            0.0
        };
        Self {
            mean,
            se: (var / n_eff).sqrt(),
            n,
        }
    }

    /// A is better than B by more than `margin` plus `k` standard errors.
    pub fn better_by(&self, margin: f64, k: f64) -> bool {
        self.mean + k * self.se < -margin
    }

    /// A is worse than B by more than `margin` plus one standard error.
    pub fn worse_by(&self, margin: f64) -> bool {
        self.mean - self.se > margin
    }
}

/// What [`decide`] concluded, with the figures it used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judged {
    /// The decision.
    pub decision: GuardDecision,
    /// Pairs whose three sparse errors are finite (the ones that judged).
    pub pairs: usize,
    /// Mean sparse depth error of candidate, accepted and frozen over those pairs.
    pub means: (f64, f64, f64),
}

/// The decision rule (module docs) on per-pair `[candidate, accepted, frozen]` scores.
/// `accepted_is_frozen`: the accepted state is the frozen network (nothing to roll back
/// to but itself). Fewer than `params.min_holdout` pairs that can judge: Waiting.
pub fn decide(
    scores: &[[Validation; 3]],
    accepted_is_frozen: bool,
    params: &GuardParams,
) -> Judged {
    let weights = vec![1.0; scores.len()];
    decide_weighted(scores, &weights, accepted_is_frozen, params)
}

/// [`decide`] with a weight per pair ([`RegressionGuard::check`]: `0.5^(age / half_life)`):
/// every paired comparison is a weighted one ([`Paired::weighted`]).
pub fn decide_weighted(
    scores: &[[Validation; 3]],
    weights: &[f64],
    accepted_is_frozen: bool,
    params: &GuardParams,
) -> Judged {
    let score = params.score;
    let (usable, w): (Vec<&[Validation; 3]>, Vec<f64>) = scores
        .iter()
        .zip(weights)
        .filter(|(s, _)| s.iter().all(|v| score.of(v).is_finite()))
        .map(|(s, w)| (s, *w))
        .unzip();
    let n = usable.len();
    let mean = |k: usize| usable.iter().map(|s| score.of(&s[k])).sum::<f64>() / n as f64;
    let mut judged = Judged {
        decision: GuardDecision::Waiting,
        pairs: n,
        means: (f64::NAN, f64::NAN, f64::NAN),
    };
    if n < params.min_holdout.max(1) {
        return judged;
    }
    judged.means = (mean(0), mean(1), mean(2));
    let by = |f: &dyn Fn(&Validation) -> f64, a: usize, b: usize| {
        Paired::weighted(usable.iter().zip(&w).map(|(s, w)| (f(&s[a]), f(&s[b]), *w)))
    };
    let err = |v: &Validation| score.of(v);
    let cand_vs_acc = by(&err, 0, 1);
    let cand_vs_frozen = by(&err, 0, 2);
    let acc_vs_frozen = by(&err, 1, 2);
    let loss = |k: usize| usable.iter().map(|s| s[k].loss).sum::<f64>() / n as f64;
    let (cand_loss, acc_loss) = (loss(0), loss(1));
    let loss_ok = cand_loss.is_finite() && cand_loss <= (1.0 + params.margin) * acc_loss;
    // The veto's paired changes (mean only: the photometric differences are small and a
    // standard-error bar on them would never let a candidate through).
    let (veto_ok, veto_frozen) = match params.photometric_veto {
        false => (true, false),
        true => {
            let photo = |v: &Validation| v.photometric;
            let c_a = by(&photo, 0, 1);
            let c_f = by(&photo, 0, 2);
            let a_f = by(&photo, 1, 2);
            let ok = c_f.mean < 0.0 && c_a.mean <= params.margin;
            // Not finite (no score): no veto against frozen, but no acceptance either.
            (ok, params.roll_back.drops_accepted(&a_f))
        }
    };
    judged.decision = if veto_ok
        && loss_ok
        && cand_vs_acc.better_by(params.margin, params.accept_standard_errors)
        && cand_vs_frozen.better_by(0.0, params.accept_standard_errors)
    {
        GuardDecision::Accepted
    } else if !accepted_is_frozen
        && (params.roll_back.drops_accepted(&acc_vs_frozen) || veto_frozen)
    {
        GuardDecision::RolledBackToFrozen
    } else if !cand_loss.is_finite()
        || cand_vs_acc.mean.is_nan()
        || params
            .roll_back
            .drops_candidate(&cand_vs_acc, params.margin)
    {
        GuardDecision::RolledBack
    } else {
        GuardDecision::Pending
    };
    judged
}

pub mod prequential;

#[cfg(test)]
mod tests;
