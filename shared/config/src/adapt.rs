//! `[adapt]` section of the run configuration: online adaptation of the depth network.
//!
//! Every constant of the paper (Method C–E and Implementation Details) has its documented
//! default here. Consumed by `sol-adapt` (SDD, DCE, losses, learning loop) and by the
//! supervisor (the stop-learning rule).

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Settings of the `[adapt]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptConfig {
    /// Master switch; `sol run --no-adapt` sets it to false (the paper's "w/o OL" rows).
    pub enabled: bool,
    /// Sparse depth densification (paper §III-C).
    pub sdd: SddConfig,
    /// Dynamic consistency enhancement (paper §III-D).
    pub dce: DceConfig,
    /// Loss weights (paper §III-E).
    pub loss: LossConfig,
    /// Optimiser and schedule (paper §IV-A).
    pub optim: OptimConfig,
    /// Stop-learning rule (paper §IV-A, "SL strategy").
    pub stop: StopConfig,
    /// Ablation switches (paper Table "Ablation study").
    pub ablation: AblationConfig,
    /// Which keyframe pairs may supervise the learner (tracking-quality gate; not in the paper).
    pub gate: GateConfig,
    /// Regression guard: publish learned refiners only when they beat the last accepted ones
    /// on held-out keyframe pairs (not in the paper).
    pub guard: GuardConfig,
    /// Learning steps run for each keyframe the learner accepts (the batch always holds the
    /// newest pair plus older buffered ones). Applies when learning is paced per keyframe
    /// (`lockstep_wait_for_learning`, or `replay_when_idle = false`); a free-running learner
    /// with replay takes one step per new keyframe and replays in between.
    pub steps_per_keyframe: u32,
    /// Between keyframes, the learner keeps stepping on its buffered pairs (experience replay)
    /// with whatever CPU time it gets, instead of idling; a queued keyframe is taken before the
    /// next replay step. Ignored while `lockstep_wait_for_learning` is active (learning is then
    /// paced per keyframe).
    pub replay_when_idle: bool,
    /// In `--mode lockstep` only: after handing a keyframe to the learner, the depth service
    /// waits until its `steps_per_keyframe` steps are done (and their weights swapped in)
    /// before the next frame, so the camera is paced by the learner too. This simulates a
    /// learner as fast as the paper's GPU (learning finishes within the keyframe's frame
    /// time). Never active in realtime mode, where inference must not wait for learning.
    pub lockstep_wait_for_learning: bool,
}

/// Longest time a learner-paced depth service waits for one keyframe's learning steps before
/// it goes on (a stalled learner must never hang the run). The SLAM service's lockstep wait
/// for a frame's depth must outlast it, or a frame after a keyframe is tracked without depth
/// whenever learning is slow, and the run depends on machine load.
pub const LEARNER_PACED_WAIT_MS: u64 = 120_000;

/// Default of `adapt.gate.max_epipolar_px`: the tracker's own inlier radius at level 0,
/// √5.991 = 2.45 px (χ², 2 dof, 95 %). The *median* match of a pair must lie within it, so a
/// pose whose error displaces most of its matches by more than the tracker would accept for
/// one inlier is refused. Figures on both dev sequences: `GateConfig::max_epipolar_px`.
pub const MAX_EPIPOLAR_PX: f64 = 2.45;

impl AdaptConfig {
    /// Whether a run in `mode` is learner-paced: lockstep with
    /// [`lockstep_wait_for_learning`](Self::lockstep_wait_for_learning) and adaptation on.
    pub fn learner_paced(&self, lockstep: bool, adapt: bool) -> bool {
        lockstep && adapt && self.enabled && self.lockstep_wait_for_learning
    }

    /// The initial learning rate of the learner: [`OptimConfig::lr`] when it paces the run
    /// (`learner_paced`), else [`OptimConfig::lr_free_running`]. One definition for every
    /// caller that starts a learner.
    pub fn initial_lr(&self, learner_paced: bool) -> f64 {
        if learner_paced {
            self.optim.lr
        } else {
            self.optim.lr_free_running
        }
    }
}

impl Default for AdaptConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            steps_per_keyframe: 4,
            replay_when_idle: true,
            lockstep_wait_for_learning: false,
            sdd: SddConfig::default(),
            dce: DceConfig::default(),
            loss: LossConfig::default(),
            optim: OptimConfig::default(),
            stop: StopConfig::default(),
            ablation: AblationConfig::default(),
            gate: GateConfig::default(),
            guard: GuardConfig::default(),
        }
    }
}

/// The tracking-quality gate applied before a keyframe pair becomes a learning job. Its
/// defaults are the SLAM's own acceptance thresholds (not tuned on any sequence): a pair the
/// SLAM itself would call weakly tracked never supervises the depth network.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GateConfig {
    /// Master switch of the gate (false: every keyframe pair is learned from, as before).
    pub enabled: bool,
    /// Fewest inliers of the keyframe's pose (and of the neighbour's, when its quality is
    /// known). Default 30 = the tracker's `min_local_map_inliers` (ORB-SLAM's: below it a frame
    /// counts as lost).
    pub min_inliers: u32,
    /// Largest reprojection RMSE (level-0 px) of those inliers; 0 = off (default). The
    /// tracker's inliers pass a χ² test scaled by their pyramid level (2.45 px at level 0,
    /// × 1.2 per level), so their RMSE in level-0 pixels has no fixed bound. 2.45 px (the
    /// level-0 radius) was tried and refused 11 of the 15 keyframes of the first 165 frames of
    /// 7-Scenes redkitchen (pseudo-depth SLAM, `tests/fault_depth.rs`); a measured threshold
    /// still needs confirming on KITTI-07, so the check is off until then.
    pub max_reproj_rmse_px: f64,
    /// Smallest median parallax (degrees) of the pair's matched map points, seen from the two
    /// camera centres. Default 1.0 = `adapt.sdd.min_parallax_deg`'s default: below it most of
    /// the pair's points are rejected by SDD's triangulation anyway and the relative pose is
    /// mostly rotation, whose error the photometric loss cannot tell from depth.
    pub min_median_parallax_deg: f64,
    /// Refuse pairs whose keyframe (or known neighbour) pose came from a recovery
    /// (relocalisation or a bridged new map), and pairs whose neighbour precedes the newest
    /// recovered keyframe (a pair across a recovery).
    pub reject_recovering: bool,
    /// Largest median Sampson distance (level-0 px) of the pair's matches under the pair's
    /// relative pose; 0 = off. The pose must explain the matches SDD triangulates with it,
    /// whatever the tracker's quality fields say (`sol_adapt::gate::consistency`); a pair
    /// with fewer than 8 matches cannot be judged and is refused too. Default
    /// [`MAX_EPIPOLAR_PX`] (2.45 px, the tracker's level-0 inlier radius; not tuned).
    /// Measured, learner-paced lockstep (`config/ablation/7scenes-full.toml`,
    /// `config/kitti07-learner-paced.toml`, debug log of the depth service): honest pairs
    /// judged on 7-Scenes redkitchen (300 frames): 20, median residual 0.43-0.74 px, none
    /// refused (AbsRel 0.1726 with the check, 0.1726 without); on KITTI-07 (160 frames): 22,
    /// 0.35-1.05 px, none refused (ATE Sim(3) 0.309 m with, 0.298 m without: run-to-run
    /// spread, the check refused nothing). The poison bench's pairs (pose rotated by 5°, `tools/poison_bench.sh`): 10.7-32.5 px,
    /// all 20 refused.
    pub max_epipolar_px: f64,
}

impl Default for GateConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            min_inliers: 30,
            max_reproj_rmse_px: 0.0,
            min_median_parallax_deg: 1.0,
            reject_recovering: true,
            max_epipolar_px: MAX_EPIPOLAR_PX,
        }
    }
}

/// The regression guard: a validation set of recent keyframe pairs that are never trained on
/// scores the candidate refiners, the last accepted ones and the frozen network, pair by pair,
/// by their depth error at the pairs' triangulated SLAM points and by the self-supervised loss
/// (no ground truth; `sol_adapt::guard`). `holdout_every`, `holdout_size`, `min_holdout`,
/// `check_every` and `margin` were chosen before measuring, not tuned.
///
/// Fresh evidence (`max_age_frames` 60, `half_life_frames` 20, `photometric_veto`): chosen
/// on 7-Scenes redkitchen (`tools/poison_bench.sh 300`; not swept, one setting tried after
/// the window alone), confirmed on KITTI-07. Measured against main's rule (no expiry, equal
/// weights, no veto), load 7-10, 2 cores shared:
/// * poison bench (adapt_offline, 300 frames, 5° on 20 events from the 40th): poisoned
///   window +18.19 % -> +0.00 % AbsRel against the frozen network, from its start to the
///   end +3.62 % -> +2.84 % (the floor is +2 %: not met, see `sol_adapt::guard`);
/// * 7-Scenes learner-paced 300 frames (`config/ablation/7scenes-full.toml --max-frames
///   300 --save-depth`, `sol eval depth`): AbsRel 0.1694 -> 0.1676, frozen 0.1733;
/// * KITTI-07 learner-paced (`config/kitti07-learner-paced.toml`, `sol eval traj --align
///   sim3`), both rules run in the same session: ATE 0.301 m (3 accepted) -> 0.288 m (3
///   accepted, 1.054x), `--no-adapt` 0.273 m: better than main's rule, still above the
///   1.05x floor (the guard has no trajectory signal; both acceptances were right by its
///   scores).
/// * 7-Scenes learner-paced at `--stride 3` (the whole sequence, 334 frames): AbsRel 0.1972
///   (6 accepted) -> 0.2080 (2 accepted), `--no-adapt` 0.2087; ATE Sim(3) 4.40 cm -> 5.42 cm,
///   `--no-adapt` 5.17 cm. Within the floor (1.00x / 1.05x) but the gain is gone: the live
///   system's keyframes come every ~12 dataset frames and every 5th used pair is held out,
///   so a 60-frame window rarely holds `min_holdout` = 2 fresh pairs (53 of 61 checks
///   waiting; 13 of 17 in the 300-frame stride-1 run). The bench's offline loop makes
///   keyframes more often, which is where 60 was chosen.
///
/// A 3x longer memory (`max_age_frames` 180, `half_life_frames` 60, veto on) was measured
/// the same way and is not the default: 7-Scenes 300 frames AbsRel 0.1686; stride 3 0.2009
/// and ATE 3.88 cm (the gain back); KITTI-07 ATE 0.290 m; but the poison bench's window
/// +22.78 % and to the end +10.39 % (the stale state served the window again). Evidence
/// that is both fresh and plentiful needs more held-out pairs per frame (or an age counted
/// in held-out pairs rather than frames); not done.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GuardConfig {
    /// Master switch (false: every step's weights are published, as the paper does).
    pub enabled: bool,
    /// Every this-many-th pair that passes the gate is held out for validation instead of
    /// being trained on (default 5: 20 % of the pairs).
    pub holdout_every: u32,
    /// Validation pairs kept (newest replace oldest; default 8).
    pub holdout_size: u32,
    /// Fewest validation pairs (with enough triangulated points) before any candidate can be
    /// accepted (default 2): until then inference keeps the frozen network.
    pub min_holdout: u32,
    /// Learning steps between two validations (default 4 = `steps_per_keyframe`'s default, so
    /// a learner-paced run validates once per keyframe).
    pub check_every: u32,
    /// Relative margin: the candidate is accepted only if its sparse depth error is below the
    /// last accepted refiners' by `margin` plus `accept_standard_errors` standard errors over
    /// the pairs, and its
    /// self-supervised loss is at most `(1 + margin)` × theirs (default 0.01).
    pub margin: f64,
    /// Held-out pairs whose keyframe is more than this many frames older than the newest
    /// keyframe expire (0 = never). Fewer than `min_holdout` fresh pairs left: the accepted
    /// refiners go back to the frozen network.
    pub max_age_frames: u64,
    /// The per-pair validation score that decides.
    pub score: GuardScoreConfig,
    /// The photometric error (SSIM + L1, depth median-scaled) can veto: no acceptance unless
    /// it too says the candidate beats frozen, and back to frozen when it says frozen is
    /// better than the accepted refiners on the fresh pairs.
    pub photometric_veto: bool,
    /// Frames after which a held-out pair weighs half as much in every comparison, so the
    /// newest evidence counts most (0 = equal weights).
    pub half_life_frames: f64,
    /// Also hold out a pair whenever fewer than `min_holdout` fresh pairs are held (default
    /// true), so a learner that sees few usable pairs (realtime) still gets fresh evidence.
    ///
    /// Chosen for the realtime main job (7-Scenes, 30 Hz, 2 cores), where without it every
    /// check waited and nothing was ever published; measured on and off with the same build,
    /// session 12 (learner-paced runs are deterministic: a rerun gave identical figures):
    /// * realtime main job, load 1.3-2.5: off 43 steps, 10 of 10 checks waiting, 0 accepted;
    ///   on 32-45 steps, 1-3 accepted per run; `--save-depth` AbsRel 0.2035 (on) against
    ///   0.2061 `--no-adapt`; `--stride 3` 334/334 poses, 3 accepted;
    /// * poison bench (`tools/poison_bench.sh 300`): poisoned window +0.00 % -> +1.04 %, from
    ///   its start to the end +2.84 % -> -1.21 % against frozen (floor +2 %: met only with it);
    /// * 7-Scenes learner-paced 300 frames: AbsRel 0.1676 -> 0.1695 (frozen 0.1733), ATE
    ///   2.49 -> 3.18 cm (frozen 3.06);
    /// * 7-Scenes learner-paced `--stride 3`: AbsRel 0.2080 -> 0.2048 (frozen 0.2087), ATE
    ///   5.42 -> 9.97 cm (frozen 5.17: the error is in the last eighth, while inference served
    ///   the frozen network; the SLAM's map had been built on switching depth);
    /// * KITTI-07 learner-paced: ATE 0.288 -> 0.291 m (frozen 0.273).
    ///
    /// On because it is the only setting under which the live system's learning ever reaches
    /// inference and the poison floor holds; the stride-3 trajectory is the open cost.
    pub hold_out_when_short: bool,
    /// Where the evidence comes from (`sol_adapt::guard`): `holdout` (every
    /// `holdout_every`-th pair, and on demand, is kept out of training in a ring of
    /// `holdout_size`; `holdout_every`, `holdout_size` and `hold_out_when_short` apply only
    /// to it) or `prequential` (test-then-train, `sol_adapt::guard::prequential`: every pair
    /// is scored by the candidate, the accepted and the frozen state when it arrives, before
    /// any step has trained on it, then trained on; no pair is lost, learning starts at the
    /// first batch, and the evidence is every fresh pair).
    ///
    /// Default `prequential`, measured against `holdout` in session 14 (learner-paced runs are
    /// deterministic; `holdout` rows by main's binary at 0d0ccde, whose rule is unchanged;
    /// load 10-17 on 2 shared cores):
    /// * 7-Scenes 1000 frames (`sol run config/ablation/7scenes-full.toml --save-depth`,
    ///   `sol eval depth` / `sol eval traj --align sim3`): AbsRel 0.2056 -> 0.2038 (frozen
    ///   0.2082: 0.987x -> 0.979x), ATE 5.20 -> 5.21 cm (frozen 5.48); first step at keyframe
    ///   108 -> 82, 295 -> 300 steps (stop rule fired), 26 pairs held out -> 0 of 64/63 used;
    /// * KITTI-07 (`config/kitti07-learner-paced.toml`): ATE 0.322 -> 0.329 m (frozen 0.273;
    ///   1.18x -> 1.21x, both above the 1.05x floor), 105 -> 135 steps;
    /// * poison bench (`adapt_offline --frames 300 --baseline --poison-from 40 --poison-count
    ///   20 --poison-deg 5`, the guard row of `tools/poison_bench.sh 300`): AbsRel against
    ///   frozen in the poisoned window +1.06 % -> -10.62 %, from its start to the end -1.21 %
    ///   -> -3.21 % (floor +2 %); the gate refused all 20 corrupted pairs in both. With the
    ///   poison let through to training (`--no-gate`, `adapt.sdd.max_reproj_px = 0`): window
    ///   +0.65 % -> -11.23 %, to the end -2.44 % -> -7.41 %;
    /// * 7-Scenes `--stride 3` over offsets 0 / 1 / 2 (`tools/offsets_bench.sh
    ///   config/ablation/7scenes-full.toml 3`; the held-out rows by main's binary with the
    ///   same config): ATE 6.05 / 7.01 / 15.83 -> 5.31 / 4.29 / 10.46 cm (frozen 5.17 / 16.73 /
    ///   5.78; median ratio 1.21x -> 0.92x), AbsRel 0.2037 / 0.2047 / 0.2050 -> 0.2069 /
    ///   0.1837 / 0.2045 (frozen 0.2087 / 0.2076 / 0.2082; median 0.983x -> 0.982x).
    ///
    /// Against `holdout`, KITTI-07's trajectory (by 2 %) and offset 0's AbsRel (0.2037 against
    /// 0.2069) prefer it; the 7-Scenes 1000-frame AbsRel, both poison rows and the median
    /// stride-3 trajectory prefer `prequential`.
    pub evidence: GuardEvidenceConfig,
    /// When a candidate (or the accepted state) is given up (`sol_adapt::guard::RollBack`):
    /// `when_worse` (default: only on evidence of harm, worse by more than one standard error,
    /// beyond the margin for a candidate; otherwise the candidate stays pending and trains on,
    /// unpublished) or `unless_better` (the rule before: a candidate whose mean is not better
    /// than the accepted state's goes back to it at once, an accepted state whose mean is
    /// worse than frozen goes back to frozen).
    ///
    /// Default `when_worse` with `accept_standard_errors` 0, by measurement (session 17, both
    /// keys together; learner-paced lockstep, deterministic, the old rule's rows bit for bit
    /// those of session 15's README). Chosen on 7-Scenes 1000 frames, confirmed on KITTI-07,
    /// on 7-Scenes at `--stride 3` (three offsets: other motion) and on the poison bench;
    /// old rule → new rule, frozen network in brackets:
    /// * 7-Scenes (`sol run config/ablation/7scenes-full.toml --save-depth`, `sol eval
    ///   depth`, `sol eval traj --align sim3`): AbsRel 0.2024 → **0.1766** (0.2082: 0.972× →
    ///   0.848×), ATE 4.28 → 3.97 cm (5.48); accepted 6 → 10, rolled back 9 → 1, to frozen
    ///   4 → 1 of 73 / 75 checks;
    /// * KITTI-07 (`sol run config/kitti07-learner-paced.toml --max-frames 400`, `--format
    ///   kitti`): ATE 31.55 → 31.39 cm (32.66: 0.966× → 0.961×);
    /// * 7-Scenes `--stride 3 --stride-offset 0 / 1 / 2`, the first config: AbsRel 0.2066 /
    ///   0.2072 / 0.1703 → 0.1722 / 0.1807 / 0.1784 (0.2087 / 0.2076 / 0.2082), ATE 9.60 /
    ///   5.37 / 3.53 → 4.09 / 4.50 / 3.54 cm (5.17 / 16.73 / 5.78): better than frozen at
    ///   every offset in both (the old rule's offset 0 was 1.86× frozen);
    /// * poison bench (`adapt_offline --frames 600 --baseline --poison-from 40
    ///   --poison-count 20 --poison-deg 5`, the guard row of `tools/poison_bench.sh`): AbsRel
    ///   against frozen in the poisoned window −10.64 % → −1.15 %, from its start to the end
    ///   −1.55 % → +0.59 % (floor +2 %; the gate refused all 20 corrupted pairs in both);
    ///   with the poison let through to training (`--no-gate`, `adapt.sdd.max_reproj_px =
    ///   0`): window −11.25 % → +0.19 %, to the end −4.81 % → −2.69 % (without the guard
    ///   −9.78 % / −11.72 %: on this bench the 5° poison does not make AbsRel worse than
    ///   frozen even unguarded, so it shows no regression either rule would have caught).
    ///
    /// Each key alone was worse: `when_worse` with 1 standard error kept most candidates
    /// pending (7-Scenes AbsRel 0.2057, KITTI-07 ATE 34.17 cm); acceptance on the mean with
    /// `unless_better` rolled the learning back on noise (7-Scenes AbsRel 0.2044, ATE 9.63 cm).
    /// Without the guard (`enabled = false`, the paper's behaviour), same commands: 7-Scenes
    /// AbsRel 0.1717, ATE 4.05 cm; KITTI-07 ATE 33.68 cm (1.031× frozen: worse); stride 3
    /// AbsRel 0.1736 / 0.1746 / 0.1735, ATE 3.69 / 4.31 / 4.45 cm. The new rule gives up a
    /// little of the unguarded depth gain on 7-Scenes and keeps KITTI-07 better than frozen.
    pub roll_back: GuardRollBackConfig,
    /// Standard errors the candidate's mean gain over the accepted state must exceed the
    /// margin by to be accepted (`mean + k·se < −margin`); default 0 (the mean alone, with
    /// `roll_back = "when_worse"`: see there), 1 = the rule before.
    pub accept_standard_errors: f64,
}

/// When the regression guard gives a state up (`sol_adapt::guard::RollBack`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum GuardRollBackConfig {
    /// Whenever the mean does not say it is better.
    UnlessBetter,
    /// Only when it is worse by more than one standard error.
    WhenWorse,
}

/// The regression guard's source of evidence (`sol_adapt::guard::Evidence`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum GuardEvidenceConfig {
    /// A ring of held-out pairs, never trained on.
    Holdout,
    /// Every pair is scored when it arrives, then trained on (test-then-train).
    Prequential,
}

/// The regression guard's deciding score (`sol_adapt::guard::GuardScore`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum GuardScoreConfig {
    /// Scale-invariant relative depth error at the pair's triangulated points.
    Sparse,
    /// The self-supervised training loss.
    Loss,
    /// Unweighted photometric error (SSIM + L1) with the depth median-scaled to the SDD depth.
    Photometric,
}

impl Default for GuardConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            holdout_every: 5,
            holdout_size: 8,
            min_holdout: 2,
            check_every: 4,
            margin: 0.01,
            max_age_frames: 60,
            score: GuardScoreConfig::Sparse,
            photometric_veto: true,
            half_life_frames: 20.0,
            hold_out_when_short: true,
            evidence: GuardEvidenceConfig::Prequential,
            roll_back: GuardRollBackConfig::WhenWorse,
            accept_standard_errors: 0.0,
        }
    }
}

/// Sparse depth densification parameters.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SddConfig {
    /// The image is divided into `grid`×`grid` cells (paper: d = 20).
    pub grid: u32,
    /// Empty cells take the mean of this many nearest same-class sparse points (paper: 5).
    pub k_nearest: u32,
    /// Triangulated points with a ray angle below this (degrees) are rejected (low parallax).
    pub min_parallax_deg: f64,
    /// Triangulated points nearer than this (SLAM units) are rejected.
    pub min_depth: f64,
    /// Triangulated points reprojecting farther than this from either matched pixel (network
    /// resolution, pixels) are rejected; 0 = off. Not a paper constant: outlier rejection.
    pub max_reproj_px: f64,
    /// Triangulated points deeper than `median · r` or nearer than `median / r` of the pair's
    /// points are rejected; 0 = off. Not a paper constant: one near-zero depth otherwise
    /// dominates L_d = |1/D − 1/D_d| (observed live: L_d ≈ 490 on one batch).
    pub max_depth_ratio: f64,
}

impl Default for SddConfig {
    fn default() -> Self {
        Self {
            grid: 20,
            k_nearest: 5,
            min_parallax_deg: 1.0,
            min_depth: 1e-3,
            max_reproj_px: 2.0,
            max_depth_ratio: 4.0,
        }
    }
}

/// Dynamic consistency enhancement parameters.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DceConfig {
    /// IoU threshold τ_s for the semantic consistency mask M_sc (paper: 0.85).
    pub iou_threshold: f64,
    /// Fraction of valid pixels with the lowest W_s masked by M_gc (paper: 0.2).
    pub gc_lowest_fraction: f64,
}

impl Default for DceConfig {
    fn default() -> Self {
        Self {
            iou_threshold: 0.85,
            gc_lowest_fraction: 0.2,
        }
    }
}

/// Loss weights: L = W_s·L_p + λ1·L_s + M·(λ2·L_g + λ3·L_d).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// SSIM / L1 balance α of the photometric loss (paper: 0.85).
    pub alpha: f64,
    /// λ1, edge-aware smoothness (paper: 0.1).
    pub lambda_smooth: f64,
    /// λ2, geometry consistency (paper: 0.1).
    pub lambda_geometric: f64,
    /// λ3, densified-depth consistency (paper: 0.1).
    pub lambda_depth: f64,
    /// Align the network depth to the SLAM scale per sample (detached median ratio) before
    /// the loss. Default false: the network depth is supervised in SLAM units directly (the
    /// paper's L_d), which also keeps the network's scale tied to the SLAM map; with
    /// alignment the loss is scale-invariant and the network's scale drifts freely.
    pub align_scale: bool,
    /// Back-propagate into the source frames' depth too (the geometry term's second path), as
    /// the paper's loss does. Default true. False predicts the source depth detached, which
    /// halves the network backward on the CPU; measured on 7-Scenes (learner-paced lockstep,
    /// single runs): AbsRel 0.1698 with the gradient vs 0.1774 without.
    pub source_depth_grad: bool,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            alpha: 0.85,
            lambda_smooth: 0.1,
            lambda_geometric: 0.1,
            lambda_depth: 0.1,
            align_scale: false,
            source_depth_grad: true,
        }
    }
}

/// Adam optimiser and learning-rate schedule.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct OptimConfig {
    /// Adam β1 (paper: 0.9).
    pub beta1: f64,
    /// Adam β2 (paper: 0.99).
    pub beta2: f64,
    /// Initial learning rate of a learner that paces the run (paper: 1e-4):
    /// `lockstep_wait_for_learning`, where each keyframe's `steps_per_keyframe` steps finish
    /// before the next frame (the paper's GPU learner; the ablation and learner-paced configs).
    /// A free-running learner starts from [`Self::lr_free_running`] instead
    /// ([`AdaptConfig::initial_lr`]).
    pub lr: f64,
    /// Initial learning rate of a free-running learner (realtime, and lockstep without
    /// `lockstep_wait_for_learning`): it learns on spare CPU and takes about one step per new
    /// keyframe pair plus replay (40–70 steps on 1000 7-Scenes frames on 2 cores), where a
    /// learner-paced run takes `steps_per_keyframe` (5) per pair (~300 steps).
    ///
    /// Default 2e-4, by measurement: chosen on 7-Scenes in real time, confirmed on 7-Scenes at
    /// stride 3 (different motion) and KITTI-07, four rounds each alternating with 1e-4 and
    /// `--no-adapt` (session 18, load ≤ 2.9, nothing else running; `sol run config/7scenes.toml
    /// --save-depth [--stride 3]`, `sol run config/kitti07.toml`, AbsRel on the frames both runs
    /// saved via `sol eval depth --baseline`): 7-Scenes AbsRel ratio to `--no-adapt` 0.953 (mean of
    /// four, 0.920–1.001) against 0.980 (0.963–0.995) at 1e-4, ATE Sim(3) 4.57 cm (4.28–5.01)
    /// against 6.52 (4.09–12.29; `--no-adapt` 6.26); stride 3 0.853 (0.822–0.868) against 0.911
    /// (0.883–0.952), ATE 4.15 against 4.35 cm (`--no-adapt` 6.54); KITTI-07 ATE Sim(3) 35.69 cm
    /// (35.11–36.24) against 35.62 (35.19–35.86) at 1e-4 and 35.55 with `--no-adapt` (1.004×). Few
    /// steps per pair is the regime where the rate matters: learner-paced with one step per
    /// keyframe (~60 steps, deterministic) 2e-4 gives 7-Scenes AbsRel 0.1719 against 0.1977 at 1e-4
    /// (frozen 0.2082) and stride 3 offsets 0/1/2 0.1733 / 0.1829 / 0.1710 against 0.1811 / 0.1757
    /// / 0.1884; at the learner-paced 5 steps per pair, 2e-4 is worse (7-Scenes 0.2014 against
    /// 0.1766, ATE 4.65 against 3.97 cm), which is why `lr` stays the paper's. 4e-4 in real time:
    /// AbsRel ratio 0.893 / 0.927 on 7-Scenes and 0.875 / 0.870 at stride 3 (two rounds; 1e-4 in
    /// the same rounds 0.963 / 0.974 and 0.918 / 0.952) but ATE Sim(3) 1.12× that of 1e-4 on
    /// 7-Scenes and 1.21× at stride 3.
    pub lr_free_running: f64,
    /// Multiplicative decay of the learning rate (paper: 0.1) ...
    ///
    /// The paper's schedule stays the default, by measurement against a constant rate
    /// (`lr_decay = 1.0`), which the issue suspected of suiting a live robot better (learning
    /// barely moves after ~200 steps). Learner-paced lockstep, deterministic (`sol run
    /// config/ablation/7scenes-full.toml --save-depth [--no-adapt]`, the same plus
    /// `[adapt.optim] lr_decay = 1.0`; `config/kitti07-learner-paced.toml --max-frames 400`,
    /// the whole 160 frames; session 15): 7-Scenes 1000 frames AbsRel 0.2024 (paper) / 0.1953
    /// (constant) / 0.2082 (frozen), ATE Sim(3) 4.28 / 5.15 / 5.48 cm; KITTI-07 ATE 0.316 /
    /// 0.324 / 0.327 m; 7-Scenes `--stride 3` offsets 0 / 1 / 2 ATE 9.60 / 5.37 / 3.53 (paper),
    /// 11.74 / 8.03 / 4.49 (constant), 5.17 / 16.73 / 5.78 cm (frozen), AbsRel 0.2066 / 0.2070 /
    /// 0.1703, 0.2041 / 0.2046 / 0.1800, 0.2087 / 0.2076 / 0.2082. A constant rate gives better
    /// depth on 7-Scenes but a worse trajectory in every setting (stride-3 median ATE 8.03 against
    /// 5.37 cm, 1.39x frozen's median), so it is not the default.
    pub lr_decay: f64,
    /// ... applied every this many steps (paper: 100).
    pub lr_decay_every: u32,
    /// Samples (keyframe pairs) per learning step (paper: 4).
    pub batch_size: u32,
    /// Keyframe pairs kept in the sample buffer (newest replace oldest).
    pub buffer_size: u32,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.99,
            lr: 1e-4,
            lr_free_running: 2e-4,
            lr_decay: 0.1,
            lr_decay_every: 100,
            batch_size: 4,
            buffer_size: 16,
        }
    }
}

/// Stop-learning rule: after `min_steps`, stop when the population variance of the last
/// `window` EMA values of the total loss is below `tau`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct StopConfig {
    /// N: no stop before this many learning steps (paper: 300).
    pub min_steps: u32,
    /// L: number of consecutive EMA values whose variance is tested (paper: 50).
    pub window: u32,
    /// τ: variance threshold (paper: 0.1).
    pub tau: f64,
    /// s: EMA smoothing, weight of the previous EMA value (paper: 0.6).
    pub ema_smoothing: f64,
}

impl Default for StopConfig {
    fn default() -> Self {
        Self {
            min_steps: 300,
            window: 50,
            tau: 0.1,
            ema_smoothing: 0.6,
        }
    }
}

/// Ablation switches; all `true`/`false` defaults give the full method.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct AblationConfig {
    /// Use SDD (the L_d term); false = "w/o SDD".
    pub sdd: bool,
    /// Use DCE (W_s, M_sc and M_gc); false = "w/o DCE" (all weights 1).
    pub dce: bool,
    /// Use the semantic consistency mask M_sc; false = "w/o M_sc".
    pub msc: bool,
    /// Use the geometric consistency mask M_gc; false = "w/o M_gc".
    pub mgc: bool,
    /// Supervise L_d with the sparse triangulated map instead of the densified one ("with SDM").
    pub sparse_only: bool,
}

impl Default for AblationConfig {
    fn default() -> Self {
        Self {
            sdd: true,
            dce: true,
            msc: true,
            mgc: true,
            sparse_only: false,
        }
    }
}

impl AdaptConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        use crate::invalid;
        let unit = |key: &str, v: f64, open_low: bool| {
            let ok = v.is_finite() && v <= 1.0 && if open_low { v > 0.0 } else { v >= 0.0 };
            if ok {
                Ok(())
            } else {
                Err(invalid(origin, key, v, "must lie in [0, 1] (or (0, 1])"))
            }
        };
        let pos_int = |key: &str, v: u32| {
            if v > 0 {
                Ok(())
            } else {
                Err(invalid(origin, key, v, "must be positive"))
            }
        };
        let nonneg = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(invalid(origin, key, v, "must be finite and non-negative"))
            }
        };
        pos_int("adapt.sdd.grid", self.sdd.grid)?;
        pos_int("adapt.sdd.k_nearest", self.sdd.k_nearest)?;
        nonneg("adapt.sdd.min_parallax_deg", self.sdd.min_parallax_deg)?;
        nonneg("adapt.sdd.min_depth", self.sdd.min_depth)?;
        nonneg("adapt.sdd.max_reproj_px", self.sdd.max_reproj_px)?;
        nonneg("adapt.sdd.max_depth_ratio", self.sdd.max_depth_ratio)?;
        unit("adapt.dce.iou_threshold", self.dce.iou_threshold, false)?;
        unit(
            "adapt.dce.gc_lowest_fraction",
            self.dce.gc_lowest_fraction,
            false,
        )?;
        unit("adapt.loss.alpha", self.loss.alpha, false)?;
        nonneg("adapt.loss.lambda_smooth", self.loss.lambda_smooth)?;
        nonneg("adapt.loss.lambda_geometric", self.loss.lambda_geometric)?;
        nonneg("adapt.loss.lambda_depth", self.loss.lambda_depth)?;
        unit("adapt.optim.beta1", self.optim.beta1, false)?;
        unit("adapt.optim.beta2", self.optim.beta2, false)?;
        for (key, lr) in [
            ("adapt.optim.lr", self.optim.lr),
            ("adapt.optim.lr_free_running", self.optim.lr_free_running),
        ] {
            if !(lr.is_finite() && lr > 0.0) {
                return Err(invalid(origin, key, lr, "must be positive"));
            }
        }
        unit("adapt.optim.lr_decay", self.optim.lr_decay, true)?;
        pos_int("adapt.optim.lr_decay_every", self.optim.lr_decay_every)?;
        pos_int("adapt.optim.batch_size", self.optim.batch_size)?;
        pos_int("adapt.optim.buffer_size", self.optim.buffer_size)?;
        pos_int("adapt.stop.window", self.stop.window)?;
        pos_int("adapt.steps_per_keyframe", self.steps_per_keyframe)?;
        nonneg("adapt.stop.tau", self.stop.tau)?;
        nonneg(
            "adapt.gate.max_reproj_rmse_px",
            self.gate.max_reproj_rmse_px,
        )?;
        nonneg("adapt.gate.max_epipolar_px", self.gate.max_epipolar_px)?;
        let p = self.gate.min_median_parallax_deg;
        if !(p.is_finite() && (0.0..90.0).contains(&p)) {
            return Err(invalid(
                origin,
                "adapt.gate.min_median_parallax_deg",
                p,
                "must lie in [0, 90)",
            ));
        }
        let g = &self.guard;
        if g.holdout_every < 2 {
            return Err(invalid(
                origin,
                "adapt.guard.holdout_every",
                g.holdout_every,
                "must be at least 2 (1 would hold out every pair and leave none to train on)",
            ));
        }
        pos_int("adapt.guard.holdout_size", g.holdout_size)?;
        pos_int("adapt.guard.check_every", g.check_every)?;
        if g.min_holdout == 0 || g.min_holdout > g.holdout_size {
            return Err(invalid(
                origin,
                "adapt.guard.min_holdout",
                g.min_holdout,
                "must lie in [1, holdout_size]",
            ));
        }
        if !(g.margin.is_finite() && (0.0..1.0).contains(&g.margin)) {
            return Err(invalid(
                origin,
                "adapt.guard.margin",
                g.margin,
                "must lie in [0, 1)",
            ));
        }
        if !(g.accept_standard_errors.is_finite()
            && (0.0..=10.0).contains(&g.accept_standard_errors))
        {
            return Err(invalid(
                origin,
                "adapt.guard.accept_standard_errors",
                g.accept_standard_errors,
                "must lie in [0, 10]",
            ));
        }
        if !(g.half_life_frames.is_finite() && g.half_life_frames >= 0.0) {
            return Err(invalid(
                origin,
                "adapt.guard.half_life_frames",
                g.half_life_frames,
                "must be finite and >= 0 (0 = equal weights)",
            ));
        }
        let s = self.stop.ema_smoothing;
        if !(s.is_finite() && (0.0..1.0).contains(&s)) {
            return Err(invalid(
                origin,
                "adapt.stop.ema_smoothing",
                s,
                "must lie in [0, 1)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learner_paced_needs_lockstep_adaptation_and_the_switch() {
        let mut c = AdaptConfig::default();
        assert!(!c.learner_paced(true, true));
        c.lockstep_wait_for_learning = true;
        assert!(c.learner_paced(true, true));
        assert!(!c.learner_paced(false, true), "never in realtime mode");
        assert!(!c.learner_paced(true, false), "not with --no-adapt");
    }

    #[test]
    fn defaults_are_the_papers_constants() {
        let c = AdaptConfig::default();
        assert_eq!((c.sdd.grid, c.sdd.k_nearest), (20, 5));
        assert_eq!((c.dce.iou_threshold, c.dce.gc_lowest_fraction), (0.85, 0.2));
        assert_eq!(c.loss.alpha, 0.85);
        assert_eq!(
            (c.optim.beta1, c.optim.beta2, c.optim.lr),
            (0.9, 0.99, 1e-4)
        );
        assert_eq!((c.optim.lr_decay, c.optim.lr_decay_every), (0.1, 100));
        // The paper's rate where the learner paces the run, twice it where it runs free.
        assert_eq!((c.initial_lr(true), c.initial_lr(false)), (1e-4, 2e-4));
        assert_eq!(c.optim.batch_size, 4);
        assert_eq!((c.stop.min_steps, c.stop.window), (300, 50));
        assert_eq!((c.stop.tau, c.stop.ema_smoothing), (0.1, 0.6));
        c.validate(Path::new("d.toml")).unwrap();
    }

    #[test]
    fn gate_and_guard_defaults_validate_and_bad_values_name_their_key() {
        let ok = AdaptConfig::default();
        assert!(ok.gate.enabled && ok.guard.enabled);
        assert_eq!(ok.gate.min_inliers, 30);
        let bad = |f: &dyn Fn(&mut AdaptConfig), key: &str| {
            let mut c = AdaptConfig::default();
            f(&mut c);
            let e = c.validate(Path::new("x.toml")).unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        };
        bad(
            &|c| c.gate.max_reproj_rmse_px = -1.0,
            "adapt.gate.max_reproj_rmse_px",
        );
        bad(
            &|c| c.gate.min_median_parallax_deg = 95.0,
            "adapt.gate.min_median_parallax_deg",
        );
        bad(&|c| c.guard.holdout_every = 1, "adapt.guard.holdout_every");
        bad(&|c| c.guard.min_holdout = 9, "adapt.guard.min_holdout");
        bad(&|c| c.guard.check_every = 0, "adapt.guard.check_every");
        bad(&|c| c.guard.margin = 1.0, "adapt.guard.margin");
        bad(
            &|c| c.guard.accept_standard_errors = -1.0,
            "adapt.guard.accept_standard_errors",
        );
        bad(
            &|c| c.guard.half_life_frames = -1.0,
            "adapt.guard.half_life_frames",
        );
        let t: AdaptConfig =
            toml::from_str("[gate]\nmin_inliers = 50\n[guard]\nenabled = false\n").unwrap();
        assert_eq!(t.gate.min_inliers, 50);
        assert!(!t.guard.enabled);
        assert_eq!(ok.guard.evidence, GuardEvidenceConfig::Prequential);
        let h: AdaptConfig = toml::from_str("[guard]\nevidence = \"holdout\"\n").unwrap();
        assert_eq!(h.guard.evidence, GuardEvidenceConfig::Holdout);
        assert!(toml::from_str::<AdaptConfig>("[guard]\nevidence = \"ring\"\n").is_err());
    }

    #[test]
    fn out_of_range_value_names_key() {
        let mut c = AdaptConfig::default();
        c.stop.ema_smoothing = 1.5;
        let e = c.validate(Path::new("x.toml")).unwrap_err().to_string();
        assert!(e.contains("adapt.stop.ema_smoothing"), "{e}");
        for bad in [0.0, -1e-4, f64::NAN] {
            let mut c = AdaptConfig::default();
            c.optim.lr_free_running = bad;
            let e = c.validate(Path::new("x.toml")).unwrap_err().to_string();
            assert!(e.contains("adapt.optim.lr_free_running"), "{bad}: {e}");
        }
    }
}
