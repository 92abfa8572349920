//! Gated supervision: only keyframe pairs whose tracking quality passes become learning jobs.
//!
//! A wrong relative pose teaches the depth network wrong depth, and a robot cannot check
//! ground truth to notice; so the learner refuses pairs the SLAM itself tracked weakly.
//! [`SupervisionGate::judge`] applies the checks in a fixed order and names the first that
//! fails ([`GateReason`]); [`GateCounts`] tallies used and gated pairs per reason.
//!
//! What is judged comes from the keyframe event: the keyframe's pose quality (state, inliers,
//! reprojection RMSE), the neighbour's when the caller remembers it from the neighbour's own
//! keyframe event (the event does not carry it), the pair's matched map points for the
//! parallax, and the newest keyframe whose pose came from a recovery (pairs across it are
//! refused). A relocalisation on a frame that never became a keyframe is not visible in the
//! keyframe events and so not judged.
//!
//! The last check does not trust the tracker's word: the pair's relative pose must explain
//! the pair's own matches ([`consistency`]: median Sampson distance at most
//! `max_epipolar_px`). Poisoning the pose (poison bench, issue 11 item 5) leaves every
//! tracking-quality field as it was; only this check sees it.

pub mod consistency;

use nalgebra::{Isometry3, Point3, Vector3};
use sol_geometry::camera::PinholeCamera;

/// How far a pose can be trusted, as the learner needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PoseTrust {
    /// Tracked normally.
    #[default]
    Tracked,
    /// Tracked, but the pose came from a recovery (relocalisation, bridged new map).
    Recovering,
    /// No valid pose (not initialised, lost).
    NoPose,
}

/// Tracking quality of one frame's pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseQuality {
    /// Where the pose stands.
    pub trust: PoseTrust,
    /// Inliers of its final pose optimisation.
    pub inliers: u32,
    /// Reprojection RMSE of those inliers, level-0 pixels.
    pub reproj_rmse_px: f64,
}

/// Thresholds of the gate (see `sol_config::adapt::GateConfig` for the defaults' origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateParams {
    /// False: every pair passes.
    pub enabled: bool,
    /// Fewest inliers.
    pub min_inliers: u32,
    /// Largest inlier reprojection RMSE (px); 0 = not checked.
    pub max_reproj_rmse_px: f64,
    /// Smallest median parallax of the matched points (degrees).
    pub min_median_parallax_deg: f64,
    /// Refuse recovered poses and pairs across a recovery.
    pub reject_recovering: bool,
    /// Largest median Sampson distance (pixels of the judging camera) of the pair's matches
    /// under its relative pose; 0 = not checked.
    pub max_epipolar_px: f64,
}

impl Default for GateParams {
    fn default() -> Self {
        Self::from(&sol_config::adapt::GateConfig::default())
    }
}

impl From<&sol_config::adapt::GateConfig> for GateParams {
    fn from(c: &sol_config::adapt::GateConfig) -> Self {
        Self {
            enabled: c.enabled,
            min_inliers: c.min_inliers,
            max_reproj_rmse_px: c.max_reproj_rmse_px,
            min_median_parallax_deg: c.min_median_parallax_deg,
            reject_recovering: c.reject_recovering,
            max_epipolar_px: c.max_epipolar_px,
        }
    }
}

/// Why a pair was refused, in the order the checks run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum GateReason {
    /// The keyframe or the neighbour has no valid pose.
    NoPose,
    /// A pose of the pair came from a recovery.
    Recovering,
    /// The neighbour precedes the newest recovered keyframe: the pair spans a recovery.
    AcrossRecovery,
    /// Too few inliers.
    FewInliers,
    /// Inlier reprojection RMSE too high (or not finite).
    HighReprojection,
    /// Median parallax of the matched points too small (or no usable match).
    LowParallax,
    /// The relative pose does not explain the pair's matches (median epipolar residual too
    /// high, or too few matches to tell).
    InconsistentPose,
}

impl GateReason {
    /// Every reason, in check order.
    pub const ALL: [GateReason; 7] = [
        Self::NoPose,
        Self::Recovering,
        Self::AcrossRecovery,
        Self::FewInliers,
        Self::HighReprojection,
        Self::LowParallax,
        Self::InconsistentPose,
    ];

    /// Stable snake-case name (counter keys, `report.json`).
    pub fn name(self) -> &'static str {
        match self {
            Self::NoPose => "no_pose",
            Self::Recovering => "recovering",
            Self::AcrossRecovery => "across_recovery",
            Self::FewInliers => "few_inliers",
            Self::HighReprojection => "high_reprojection",
            Self::LowParallax => "low_parallax",
            Self::InconsistentPose => "inconsistent_pose",
        }
    }
}

/// One matched map point of the pair, as the gate needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateMatch {
    /// Keyframe pixel u (image resolution of `camera`).
    pub u_kf: f32,
    /// Keyframe pixel v.
    pub v_kf: f32,
    /// Map-point depth in the keyframe camera (0 = unknown: skipped by the parallax check).
    pub depth_kf: f32,
    /// Neighbour pixel u (same camera).
    pub u_nb: f32,
    /// Neighbour pixel v.
    pub v_nb: f32,
}

/// The pair as the gate sees it.
#[derive(Debug, Clone, Copy)]
pub struct PairEvidence<'a> {
    /// Keyframe sequence number.
    pub seq_t: u64,
    /// Neighbour sequence number.
    pub seq_s: u64,
    /// Keyframe pose quality.
    pub keyframe: PoseQuality,
    /// Neighbour pose quality, when known.
    pub neighbour: Option<PoseQuality>,
    /// Camera of the match pixels.
    pub camera: &'a PinholeCamera,
    /// Neighbour camera → keyframe camera.
    pub t_t_from_s: &'a Isometry3<f64>,
    /// Matched map points.
    pub matches: &'a [GateMatch],
}

/// Used and gated pair counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GateCounts {
    /// Pairs that passed.
    pub used: u64,
    /// Refused pairs per reason, indexed like [`GateReason::ALL`].
    pub gated: [u64; 7],
}

impl GateCounts {
    /// Counts one verdict.
    pub fn add(&mut self, verdict: Result<(), GateReason>) {
        match verdict {
            Ok(()) => self.used += 1,
            Err(r) => {
                if let Some(i) = GateReason::ALL.iter().position(|&x| x == r) {
                    self.gated[i] += 1;
                }
            }
        }
    }

    /// Refused pairs of one reason.
    pub fn gated(&self, reason: GateReason) -> u64 {
        GateReason::ALL
            .iter()
            .position(|&x| x == reason)
            .map_or(0, |i| self.gated[i])
    }

    /// Refused pairs, all reasons.
    pub fn gated_total(&self) -> u64 {
        self.gated.iter().sum()
    }
}

/// The gate, with the memory it needs across events (the newest recovered keyframe).
#[derive(Debug, Clone)]
pub struct SupervisionGate {
    params: GateParams,
    last_recovery_seq: Option<u64>,
    counts: GateCounts,
    angles: Vec<f64>,
    last_epipolar_px: Option<f64>,
}

impl SupervisionGate {
    /// A gate with these thresholds.
    pub fn new(params: GateParams) -> Self {
        Self {
            params,
            last_recovery_seq: None,
            counts: GateCounts::default(),
            angles: Vec::new(),
            last_epipolar_px: None,
        }
    }

    /// Counts so far.
    pub fn counts(&self) -> GateCounts {
        self.counts
    }

    /// Median epipolar residual (px) of the last pair the consistency check measured (`None`:
    /// not measured, e.g. an earlier check failed, the check is off, or too few matches).
    pub fn last_epipolar_px(&self) -> Option<f64> {
        self.last_epipolar_px
    }

    /// Judges one pair (and counts the verdict): `Ok` = learn from it, `Err` = the first failed
    /// check. A recovered keyframe is remembered even when the gate is disabled or the pair
    /// fails for another reason, so later pairs across it are refused.
    pub fn judge(&mut self, pair: &PairEvidence<'_>) -> Result<(), GateReason> {
        let verdict = self.check(pair);
        if pair.keyframe.trust == PoseTrust::Recovering {
            self.last_recovery_seq = Some(self.last_recovery_seq.unwrap_or(0).max(pair.seq_t));
        }
        self.counts.add(verdict);
        verdict
    }

    fn check(&mut self, pair: &PairEvidence<'_>) -> Result<(), GateReason> {
        let p = self.params;
        self.last_epipolar_px = None;
        if !p.enabled {
            return Ok(());
        }
        let poses = std::iter::once(pair.keyframe).chain(pair.neighbour);
        let trusts: Vec<PoseTrust> = poses.clone().map(|q| q.trust).collect();
        if trusts.contains(&PoseTrust::NoPose) {
            return Err(GateReason::NoPose);
        }
        if p.reject_recovering {
            if trusts.contains(&PoseTrust::Recovering) {
                return Err(GateReason::Recovering);
            }
            let (lo, hi) = (pair.seq_s.min(pair.seq_t), pair.seq_s.max(pair.seq_t));
            if self.last_recovery_seq.is_some_and(|r| lo < r && r <= hi) {
                return Err(GateReason::AcrossRecovery);
            }
        }
        if poses.clone().any(|q| q.inliers < p.min_inliers) {
            return Err(GateReason::FewInliers);
        }
        let bad_fit = |q: PoseQuality| {
            !(q.reproj_rmse_px.is_finite() && q.reproj_rmse_px <= p.max_reproj_rmse_px)
        };
        if p.max_reproj_rmse_px > 0.0 && poses.clone().any(bad_fit) {
            return Err(GateReason::HighReprojection);
        }
        if p.min_median_parallax_deg > 0.0 {
            let m = median_parallax_deg(pair, &mut self.angles);
            if !m.is_some_and(|m| m >= p.min_median_parallax_deg) {
                return Err(GateReason::LowParallax);
            }
        }
        if p.max_epipolar_px > 0.0 {
            let corr = pair.matches.iter().map(|m| consistency::Correspondence {
                u_kf: m.u_kf,
                v_kf: m.v_kf,
                u_nb: m.u_nb,
                v_nb: m.v_nb,
            });
            let r = consistency::epipolar_residual_px(
                pair.camera,
                pair.t_t_from_s,
                corr,
                &mut self.angles,
            );
            self.last_epipolar_px = r;
            if !r.is_some_and(|r| r <= p.max_epipolar_px) {
                return Err(GateReason::InconsistentPose);
            }
        }
        Ok(())
    }
}

/// Median angle (degrees) at the matched map points between the rays from the keyframe's and
/// the neighbour's camera centres; `None` without a match with depth. `scratch` is reused.
pub fn median_parallax_deg(pair: &PairEvidence<'_>, scratch: &mut Vec<f64>) -> Option<f64> {
    let centre_s: Vector3<f64> = pair.t_t_from_s.translation.vector;
    scratch.clear();
    for m in pair.matches {
        if !(m.depth_kf.is_finite() && m.depth_kf > 0.0) {
            continue;
        }
        let p: Point3<f64> = pair
            .camera
            .unproject(m.u_kf as f64, m.v_kf as f64, m.depth_kf as f64);
        let (a, b) = (p.coords, p.coords - centre_s);
        let (na, nb) = (a.norm(), b.norm());
        if na > 0.0 && nb > 0.0 {
            let c = (a.dot(&b) / (na * nb)).clamp(-1.0, 1.0);
            scratch.push(c.acos().to_degrees());
        }
    }
    if scratch.is_empty() {
        return None;
    }
    let mid = scratch.len() / 2;
    let (_, m, _) = scratch.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}

#[cfg(test)]
mod tests;
