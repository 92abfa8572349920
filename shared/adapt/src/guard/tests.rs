use super::*;
use crate::adapter::AdapterParams;
use crate::sample::{PairInputs, SampleBuilder, SampleOptions};
use crate::test_util::{plane_matches, render, Slant, H, W};
use candle_core::Device;
use nalgebra::{Isometry3, Translation3};
use sol_geometry::camera::PinholeCamera;

pub(super) fn cam() -> PinholeCamera {
    PinholeCamera::new(30.0, 30.0, 15.5, 11.5, W as u32, H as u32).unwrap()
}

/// A keyframe pair on the plane Z = 2 (keyframe at x = tx, neighbour at the origin).
pub(super) fn sample(k: u64) -> Sample {
    let cam = cam();
    let tx = 0.15 + 0.02 * k as f64;
    let ones = vec![1f32; H * W];
    let (rgb_t, rgb_s) = (render(&cam, tx), render(&cam, 0.0));
    let matches = plane_matches(&cam, tx);
    let t = Isometry3::from_parts(Translation3::new(-tx, 0.0, 0.0), Default::default());
    let mut b = SampleBuilder::new(SampleOptions::default()).unwrap();
    b.build(&PairInputs {
        seq_t: k + 1,
        seq_s: 0,
        camera: &cam,
        rgb_t: &rgb_t,
        rgb_s: &rgb_s,
        depth_t: &ones,
        depth_s: &ones,
        classes_t: None,
        instances_t: None,
        instances_s: None,
        matches: &matches,
        t_t_from_s: &t,
    })
    .unwrap()
}

pub(super) fn adapter(net: &Slant) -> Adapter {
    let params = AdapterParams {
        lr: 2e-2,
        lr_decay_every: 1000,
        batch_size: 2,
        buffer_size: 2,
        ..Default::default()
    };
    Adapter::new(
        params,
        [30.0, 30.0, 15.5, 11.5],
        W,
        H,
        net.trainable_vars(),
        &Device::Cpu,
    )
    .unwrap()
}

pub(super) fn params() -> GuardParams {
    GuardParams {
        enabled: true,
        holdout_every: 2,
        holdout_size: 3,
        min_holdout: 2,
        check_every: 2,
        margin: 0.01,
        max_age: 0,
        score: GuardScore::Sparse,
        photometric_veto: false,
        half_life: 0.0,
        hold_out_when_short: false,
        evidence: Evidence::Holdout,
        roll_back: RollBack::UnlessBetter,
        accept_standard_errors: 1.0,
    }
}

pub(super) fn set(net: &Slant, c0: f32, c1: f32) {
    let t = Tensor::from_vec(vec![c0, c1], 2, &Device::Cpu).unwrap();
    net.trainable_vars()[0].set(&t).unwrap();
}

pub(super) fn values(net: &Slant) -> Vec<f32> {
    net.trainable_vars()[0].as_tensor().to_vec1().unwrap()
}

/// Held out: every 2nd pair, into a ring of 3; the others come back to be trained on.
#[test]
fn every_kth_pair_is_held_out_in_a_ring() {
    let net = Slant::new(0.4);
    let mut g = RegressionGuard::new(params(), &net.trainable_vars(), None).unwrap();
    let routed: Vec<bool> = (0..8).map(|k| g.route(sample(k)).is_some()).collect();
    assert_eq!(routed, [true, false, true, false, true, false, true, false]);
    assert_eq!(g.holdout_len(), 3);
    assert_eq!(g.counts().held_out, 4);
    assert!(g.due(2) && g.due(4) && !g.due(3) && !g.due(0));
    let off = GuardParams {
        enabled: false,
        ..params()
    };
    let mut g = RegressionGuard::new(off, &net.trainable_vars(), None).unwrap();
    assert!((0..4).all(|k| g.route(sample(k)).is_some()));
    assert!(!g.due(2));
}

/// On demand: while fewer than `min_holdout` fresh pairs are held, every pair is held out;
/// then only every `holdout_every`-th (counted from the last one held out on demand). When
/// the held pairs expire (a jump of 200 frames past `max_age`), the next pairs are held out
/// again. Without the rule the first four pairs would all be trained on.
#[test]
fn pairs_are_held_out_on_demand_when_fresh_evidence_is_short() {
    let net = Slant::new(0.4);
    let on = GuardParams {
        holdout_every: 5,
        holdout_size: 8,
        max_age: 100,
        hold_out_when_short: true,
        ..params()
    };
    let seqs = [1u64, 2, 3, 4, 5, 6, 7, 8, 300, 301, 302];
    let route = |p: GuardParams| {
        let mut g = RegressionGuard::new(p, &net.trainable_vars(), None).unwrap();
        let routed: Vec<bool> = seqs
            .iter()
            .map(|&seq| {
                let mut s = sample(0);
                s.seq_t = seq;
                g.route(s).is_some()
            })
            .collect();
        (routed, g.counts())
    };
    let (routed, counts) = route(on);
    let (t, f) = (true, false);
    assert_eq!(routed, [f, f, t, t, t, t, f, t, f, f, t]);
    assert_eq!(counts.held_out, 5);
    assert_eq!(counts.held_out_on_demand, 4);
    assert_eq!(
        counts.expired, 3,
        "the three pairs of frames 1-7 expire at frame 300"
    );
    let (routed, counts) = route(GuardParams {
        hold_out_when_short: false,
        ..on
    });
    assert_eq!(routed, [t, t, t, t, f, t, t, t, t, f, t]);
    assert_eq!(counts.held_out_on_demand, 0);
}

/// Too few held-out pairs: waiting, the candidate is left as it is.
#[test]
fn nothing_is_judged_before_enough_pairs_are_held_out() {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = RegressionGuard::new(params(), &net.trainable_vars(), None).unwrap();
    assert!(g.route(sample(0)).is_some());
    assert!(g.route(sample(1)).is_none());
    set(&net, 1.0, 1.0);
    let r = g.check(&mut ad, &net, 2).unwrap();
    assert_eq!(r.decision, GuardDecision::Waiting);
    assert!(r.candidate.is_nan());
    assert_eq!(values(&net), [1.0, 1.0]);
    // The accepted state (the initial one) is what a snapshot taken meanwhile sees.
    let seen = g
        .with_accepted(&net.trainable_vars(), || values(&net))
        .unwrap();
    assert_eq!(seen, [0.5, 0.4]);
    assert_eq!(values(&net), [1.0, 1.0], "candidate restored");
}

/// The true plane (ln 2, 0) beats the frozen slant: accepted. A worse candidate afterwards is
/// rolled back to exactly the accepted values.
#[test]
fn a_better_candidate_is_accepted_and_a_worse_one_rolled_back() {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = RegressionGuard::new(params(), &net.trainable_vars(), None).unwrap();
    for k in 0..4 {
        g.route(sample(k));
    }
    let good = [2f32.ln(), 0.0];
    set(&net, good[0], good[1]);
    let r = g.check(&mut ad, &net, 2).unwrap();
    assert_eq!(r.decision, GuardDecision::Accepted, "{r:?}");
    assert!(r.candidate < r.frozen && r.accepted == r.frozen, "{r:?}");
    assert_eq!(values(&net), good);
    set(&net, 0.3, 0.9);
    let r = g.check(&mut ad, &net, 4).unwrap();
    assert_eq!(r.decision, GuardDecision::RolledBack, "{r:?}");
    assert!(r.candidate > r.accepted, "{r:?}");
    assert_eq!(
        values(&net),
        good,
        "training copy back at the accepted state"
    );
    let c = g.counts();
    assert_eq!(
        (c.accepted, c.rolled_back, c.rolled_back_to_frozen),
        (1, 1, 0)
    );
}

/// Accepted state worse than the frozen network (e.g. a restarted learner that reloaded bad
/// refiners): back to the frozen values.
#[test]
fn the_frozen_network_wins_when_it_scores_best() {
    let frozen = Slant::new(0.4);
    let frozen_vals = vec![frozen.trainable_vars()[0].as_tensor().copy().unwrap()];
    let net = Slant::new(0.4);
    set(&net, 0.2, 1.2);
    let mut ad = adapter(&net);
    let mut g = RegressionGuard::new(params(), &net.trainable_vars(), Some(frozen_vals)).unwrap();
    for k in 0..4 {
        g.route(sample(k));
    }
    set(&net, 0.2, 1.3);
    let r = g.check(&mut ad, &net, 2).unwrap();
    assert_eq!(r.decision, GuardDecision::RolledBackToFrozen, "{r:?}");
    assert!(r.frozen < r.accepted, "{r:?}");
    assert_eq!(values(&net), [0.5, 0.4]);
    // The frozen state is now the accepted one: a candidate must beat it to be published.
    let r = g.check(&mut ad, &net, 4).unwrap();
    assert_eq!(
        r.decision,
        GuardDecision::RolledBack,
        "equal is not better: {r:?}"
    );
    assert_eq!(r.accepted, r.frozen);
}

/// The same candidate, the same pairs: the same report (bit for bit).
#[test]
fn checks_are_deterministic() {
    let run = || {
        let net = Slant::new(0.4);
        let mut ad = adapter(&net);
        let mut g = RegressionGuard::new(params(), &net.trainable_vars(), None).unwrap();
        for k in 0..6 {
            g.route(sample(k));
        }
        set(&net, 0.6, 0.2);
        g.check(&mut ad, &net, 2).unwrap()
    };
    assert_eq!(run(), run());
}

/// After a rollback the optimiser starts afresh: the next step moves the variables exactly as
/// a new optimiser from the same values does (Adam's first step: about lr per coordinate).
#[test]
fn a_rollback_resets_the_optimiser_moments() {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = RegressionGuard::new(params(), &net.trainable_vars(), None).unwrap();
    for k in 0..4 {
        if let Some(s) = g.route(sample(k)) {
            ad.push(s).unwrap();
        }
    }
    for _ in 0..3 {
        ad.step(&net).unwrap().unwrap();
    }
    set(&net, 0.3, 0.9);
    assert_eq!(
        g.check(&mut ad, &net, 4).unwrap().decision,
        GuardDecision::RolledBack
    );
    ad.step(&net).unwrap().unwrap();
    let after_reset = values(&net);
    let fresh_net = Slant::new(0.4);
    let mut fresh = adapter(&fresh_net);
    for k in [0, 2] {
        fresh.push(sample(k)).unwrap();
    }
    fresh.step(&fresh_net).unwrap().unwrap();
    let from_fresh = values(&fresh_net);
    for (a, b) in after_reset.iter().zip(&from_fresh) {
        assert!((a - b).abs() < 1e-6, "{after_reset:?} vs {from_fresh:?}");
    }
}

/// A recent pair of a scene that changed: its triangulated points follow the slant
/// `depth = 2·exp(slope·x)` (x from −1 to 1 across the image), so the flat state that was
/// right on the old pairs is worse there than the frozen slant (0.4) when `slope` is nearer
/// 0.4 than 0.
pub(super) fn slanted(k: u64, seq_t: u64, slope: f32) -> Sample {
    let mut s = sample(k);
    s.seq_t = seq_t;
    for q in s.sparse.iter_mut() {
        let x = 2.0 * (q.index as usize % W) as f32 / (W - 1) as f32 - 1.0;
        q.depth = 2.0 * (slope * x).exp();
    }
    s
}

fn windowed(max_age: u64) -> GuardParams {
    GuardParams {
        holdout_size: 8,
        max_age,
        ..params()
    }
}

/// Accepts the flat (true) plane on four held-out pairs of keyframes 2-8, then holds out two
/// pairs of keyframes 1001 and 1003 of a changed scene on which the frozen slant is better.
/// Returns the decision of the check after that.
fn stale_then_recent(max_age: u64) -> (GuardReport, RegressionGuard, Vec<f32>) {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = RegressionGuard::new(windowed(max_age), &net.trainable_vars(), None).unwrap();
    for k in 0..8 {
        g.route(sample(k));
    }
    let good = [2f32.ln(), 0.0];
    set(&net, good[0], good[1]);
    let r = g.check(&mut ad, &net, 2).unwrap();
    assert_eq!(r.decision, GuardDecision::Accepted, "{r:?}");
    for k in 0..4 {
        g.route(slanted(k, 1000 + k, 0.25));
    }
    let r = g.check(&mut ad, &net, 4).unwrap();
    (r, g, values(&net))
}

/// A state better on old pairs but worse on the recent ones: with all pairs counted the old
/// evidence keeps it published; with a window of 100 frames the old pairs expire and the
/// recent ones send it back to the frozen network.
#[test]
fn stale_evidence_expires_and_recent_evidence_rolls_back_to_frozen() {
    let (r, g, vals) = stale_then_recent(0);
    assert_ne!(r.decision, GuardDecision::RolledBackToFrozen, "{r:?}");
    assert_eq!(r.holdout, 6);
    assert_eq!(vals, [2f32.ln(), 0.0], "old evidence keeps the state");
    assert_eq!(g.counts().expired, 0);
    let (r, g, vals) = stale_then_recent(100);
    assert_eq!(r.decision, GuardDecision::RolledBackToFrozen, "{r:?}");
    assert_eq!(r.holdout, 2, "only the recent pairs judge");
    assert!(r.frozen < r.accepted, "{r:?}");
    assert_eq!(vals, [0.5, 0.4], "back at the frozen values");
    assert_eq!(g.counts().expired, 4);
    assert_eq!(
        g.counts().stale,
        0,
        "judged on fresh evidence, not for lack of it"
    );
}

/// No fresh pair left (a long gated stretch: the newest keyframe is far ahead of every
/// held-out pair): the accepted state cannot be vouched for and goes back to frozen.
#[test]
fn an_accepted_state_without_fresh_evidence_goes_back_to_frozen() {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = RegressionGuard::new(windowed(100), &net.trainable_vars(), None).unwrap();
    for k in 0..4 {
        g.route(sample(k));
    }
    set(&net, 2f32.ln(), 0.0);
    assert_eq!(
        g.check(&mut ad, &net, 2).unwrap().decision,
        GuardDecision::Accepted
    );
    g.observe(50);
    let r = g.check(&mut ad, &net, 4).unwrap();
    assert_ne!(
        r.decision,
        GuardDecision::RolledBackToFrozen,
        "50 frames later the evidence is still fresh: {r:?}"
    );
    assert_eq!(r.holdout, 2);
    g.observe(200);
    let r = g.check(&mut ad, &net, 6).unwrap();
    assert_eq!(r.decision, GuardDecision::RolledBackToFrozen, "{r:?}");
    assert_eq!((r.holdout, g.holdout_len()), (0, 0));
    assert_eq!(values(&net), [0.5, 0.4]);
    let seen = g
        .with_accepted(&net.trainable_vars(), || values(&net))
        .unwrap();
    assert_eq!(seen, [0.5, 0.4], "inference gets the frozen network");
    let c = g.counts();
    assert_eq!((c.stale, c.expired, c.rolled_back_to_frozen), (1, 2, 1));
    // Frozen again, nothing fresh: waiting, not another rollback.
    assert_eq!(
        g.check(&mut ad, &net, 8).unwrap().decision,
        GuardDecision::Waiting
    );
}

/// The frozen and accepted scores the guard keeps per pair are the ones a fresh validation
/// of those states gives (bit for bit), also for pairs held out after the acceptance.
#[test]
fn cached_scores_equal_recomputed_ones() {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = RegressionGuard::new(windowed(0), &net.trainable_vars(), None).unwrap();
    for k in 0..4 {
        g.route(sample(k));
    }
    let good = [2f32.ln(), 0.05];
    set(&net, good[0], good[1]);
    assert_eq!(
        g.check(&mut ad, &net, 2).unwrap().decision,
        GuardDecision::Accepted
    );
    for k in 4..8 {
        g.route(sample(k));
    }
    let candidate = [0.6, 0.2];
    set(&net, candidate[0], candidate[1]);
    g.check(&mut ad, &net, 4).unwrap();
    let cached: Vec<(Sample, [Validation; 3])> =
        g.held_scores().map(|(s, v)| (s.clone(), v)).collect();
    assert_eq!(cached.len(), 4);
    for (state, k) in [(candidate, 0), (good, 1), ([0.5, 0.4], 2)] {
        set(&net, state[0], state[1]);
        for (s, v) in &cached {
            assert_eq!(
                ad.validate(&net, s).unwrap(),
                v[k],
                "state {k}, pair {}",
                s.seq_t
            );
        }
    }
}

fn v(loss: f64, sparse_rel: f64) -> Validation {
    Validation {
        loss,
        sparse_rel,
        photometric: f64::NAN,
    }
}

/// `[candidate, accepted, frozen]` sparse errors per pair, every loss 1.
fn pairs(errs: &[[f64; 3]]) -> Vec<[Validation; 3]> {
    errs.iter()
        .map(|e| [v(1.0, e[0]), v(1.0, e[1]), v(1.0, e[2])])
        .collect()
}

fn rule(errs: &[[f64; 3]], accepted_is_frozen: bool) -> GuardDecision {
    decide(&pairs(errs), accepted_is_frozen, &params()).decision
}

#[test]
fn decision_rule() {
    use GuardDecision::*;
    // 10 % better on both pairs: accepted.
    assert_eq!(rule(&[[0.18, 0.2, 0.2], [0.27, 0.3, 0.3]], true), Accepted);
    // Better on the mean, but one pair says worse: the standard error keeps it pending.
    assert_eq!(rule(&[[0.12, 0.2, 0.2], [0.31, 0.3, 0.3]], true), Pending);
    // Better, but within the margin: pending (training goes on), not rolled back.
    assert_eq!(
        rule(&[[0.199, 0.2, 0.2], [0.2985, 0.3, 0.3]], true),
        Pending
    );
    // Worse than the accepted state: rolled back.
    assert_eq!(
        rule(&[[0.22, 0.2, 0.2], [0.33, 0.3, 0.3]], true),
        RolledBack
    );
    // Equal is not better, and any increase counts as worse: rolled back.
    assert_eq!(rule(&[[0.2, 0.2, 0.2], [0.3, 0.3, 0.3]], true), RolledBack);
    assert_eq!(
        rule(&[[0.201, 0.2, 0.2], [0.3006, 0.3, 0.3]], true),
        RolledBack
    );
    // The accepted state has become worse than the frozen network on the current pairs.
    assert_eq!(
        rule(&[[0.19, 0.2, 0.19], [0.29, 0.3, 0.29]], false),
        RolledBackToFrozen
    );
    // Better than the accepted state but not than the frozen network: not accepted.
    assert_eq!(rule(&[[0.15, 0.2, 0.1], [0.25, 0.3, 0.2]], true), Pending);
    // A better sparse error with a self-supervised loss 5 % worse than the accepted state's
    // is not accepted.
    let mut worse_loss = pairs(&[[0.18, 0.2, 0.2], [0.27, 0.3, 0.3]]);
    worse_loss.iter_mut().for_each(|p| p[0].loss = 1.05);
    assert_eq!(decide(&worse_loss, true, &params()).decision, Pending);
    // A non-finite candidate loss is rolled back.
    let mut nan = pairs(&[[0.18, 0.2, 0.2], [0.27, 0.3, 0.3]]);
    nan.iter_mut().for_each(|p| p[0].loss = f64::INFINITY);
    assert_eq!(decide(&nan, true, &params()).decision, RolledBack);
    // Pairs without enough points do not judge: one usable pair < min_holdout (2).
    let j = decide(
        &pairs(&[[0.18, 0.2, 0.2], [f64::INFINITY, 0.3, 0.3]]),
        true,
        &params(),
    );
    assert_eq!((j.decision, j.pairs), (Waiting, 1));
    for d in [Waiting, Accepted, RolledBack, RolledBackToFrozen, Pending] {
        assert_eq!(GuardDecision::from_code(d.code()), Some(d));
    }
    assert_eq!(GuardDecision::from_code(0), None);
}

/// `RollBack::WhenWorse`: a state is given up only on evidence of harm. Each case with the
/// decision of both rules: what `UnlessBetter` rolls back on noise stays pending, clear harm
/// still rolls back, and acceptance is the same.
#[test]
fn when_worse_rolls_back_only_on_evidence_of_harm() {
    use GuardDecision::*;
    let ww = GuardParams {
        roll_back: RollBack::WhenWorse,
        ..params()
    };
    // (pairs [candidate, accepted, frozen], accepted is frozen, UnlessBetter, WhenWorse)
    type Case = (&'static [[f64; 3]], bool, GuardDecision, GuardDecision);
    let cases: [Case; 7] = [
        // 10 % better on both pairs.
        (
            &[[0.18, 0.2, 0.2], [0.27, 0.3, 0.3]],
            true,
            Accepted,
            Accepted,
        ),
        // Equal, or 0.3 % worse (within the margin).
        (
            &[[0.2, 0.2, 0.2], [0.3, 0.3, 0.3]],
            true,
            RolledBack,
            Pending,
        ),
        (
            &[[0.201, 0.2, 0.2], [0.3006, 0.3, 0.3]],
            true,
            RolledBack,
            Pending,
        ),
        // 10 % worse on the mean, but the pairs disagree (+30 %, −10 %).
        (
            &[[0.26, 0.2, 0.2], [0.27, 0.3, 0.3]],
            true,
            RolledBack,
            Pending,
        ),
        // 10 % worse on both pairs.
        (
            &[[0.22, 0.2, 0.2], [0.33, 0.3, 0.3]],
            true,
            RolledBack,
            RolledBack,
        ),
        // The accepted state 5 % worse than frozen on both pairs...
        (
            &[[0.21, 0.21, 0.2], [0.315, 0.315, 0.3]],
            false,
            RolledBackToFrozen,
            RolledBackToFrozen,
        ),
        // ...or on one, 3 % better on the other.
        (
            &[[0.21, 0.21, 0.2], [0.291, 0.291, 0.3]],
            false,
            RolledBackToFrozen,
            Pending,
        ),
    ];
    for (errs, accepted_is_frozen, unless_better, when_worse) in cases {
        assert_eq!(rule(errs, accepted_is_frozen), unless_better, "{errs:?}");
        let got = decide(&pairs(errs), accepted_is_frozen, &ww).decision;
        assert_eq!(got, when_worse, "{errs:?}");
    }
}

/// `accept_standard_errors` 0: the mean gain alone (beyond the margin) accepts; the case the
/// standard error keeps pending in [`decision_rule`] is accepted, one within the margin is not.
#[test]
fn acceptance_on_the_mean_alone() {
    use GuardDecision::*;
    let mean_only = GuardParams {
        accept_standard_errors: 0.0,
        ..params()
    };
    let split = [[0.12, 0.2, 0.2], [0.31, 0.3, 0.3]];
    assert_eq!(rule(&split, true), Pending);
    assert_eq!(decide(&pairs(&split), true, &mean_only).decision, Accepted);
    let within = [[0.199, 0.2, 0.2], [0.2985, 0.3, 0.3]];
    assert_eq!(decide(&pairs(&within), true, &mean_only).decision, Pending);
}

/// The photometric veto: a candidate the sparse error calls better is not accepted while the
/// photometric error says it is not better than frozen, and an accepted state goes back to
/// frozen as soon as the photometric error says frozen is better, whatever the sparse error says.
#[test]
fn the_photometric_error_vetoes() {
    use GuardDecision::*;
    let veto = GuardParams {
        photometric_veto: true,
        ..params()
    };
    let with_photo = |errs: &[[f64; 3]], photo: [f64; 3]| {
        let mut p = pairs(errs);
        for s in p.iter_mut() {
            for (k, v) in s.iter_mut().enumerate() {
                v.photometric = photo[k];
            }
        }
        p
    };
    let sparse_better = [[0.18, 0.2, 0.2], [0.27, 0.3, 0.3]];
    let agree = with_photo(&sparse_better, [0.19, 0.2, 0.2]);
    assert_eq!(decide(&agree, true, &veto).decision, Accepted);
    let disagree = with_photo(&sparse_better, [0.201, 0.2, 0.2]);
    assert_eq!(decide(&disagree, true, &veto).decision, Pending);
    assert_eq!(
        decide(&disagree, true, &params()).decision,
        Accepted,
        "no veto"
    );
    // Accepted state better than frozen in sparse error, worse in photometric error.
    let stale = with_photo(&[[0.2, 0.18, 0.2], [0.3, 0.27, 0.3]], [0.2, 0.21, 0.2]);
    assert_eq!(decide(&stale, false, &veto).decision, RolledBackToFrozen);
    assert_eq!(decide(&stale, false, &params()).decision, RolledBack);
}

#[test]
fn paired_comparison() {
    let p = Paired::of([0.9, 1.8].into_iter(), [1.0, 2.0].into_iter());
    assert_eq!(p.n, 2);
    assert!((p.mean + 0.1).abs() < 1e-12 && p.se < 1e-12, "{p:?}");
    assert!(p.better_by(0.05, 1.0) && !p.better_by(0.1, 0.0) && !p.worse_by(0.0));
    let p = Paired::of(
        [0.8, 1.2, f64::NAN].into_iter(),
        [1.0, 1.0, 1.0].into_iter(),
    );
    assert_eq!(p.n, 2, "a non-finite pair is left out");
    assert!(p.mean.abs() < 1e-12 && (p.se - 0.2).abs() < 1e-12, "{p:?}");
    // Even: within a standard error either way, whatever the bar.
    assert!(!p.better_by(0.0, 1.0) && !p.worse_by(0.0) && p.better_by(-0.1, 0.0));
    let w = Paired::weighted([(0.8, 1.0, 1.0), (1.2, 1.0, 1.0)].into_iter());
    assert!((w.mean - p.mean).abs() < 1e-12 && (w.se - p.se).abs() < 1e-12);
}

/// Weights that halve with age: three old pairs that favour the accepted state are
/// outweighed by the newest one that favours the frozen network (equal weights keep it).
#[test]
fn recent_pairs_weigh_more() {
    use GuardDecision::*;
    let errs = [
        [0.2, 0.19, 0.2],
        [0.2, 0.19, 0.2],
        [0.2, 0.19, 0.2],
        [0.22, 0.22, 0.2],
    ];
    let p = pairs(&errs);
    assert_eq!(decide(&p, false, &params()).decision, RolledBack);
    // Ages 60, 50, 40, 0 frames with a half-life of 20 frames.
    let w: Vec<f64> = [60.0, 50.0, 40.0, 0.0]
        .iter()
        .map(|a: &f64| 0.5f64.powf(a / 20.0))
        .collect();
    assert_eq!(
        decide_weighted(&p, &w, false, &params()).decision,
        RolledBackToFrozen
    );
}

/// The sparse error is the median-scaled AbsRel at the points: a map off by a constant factor
/// scores 0, a map wrong at one point in four scores that point's relative error / 4.
#[test]
fn sparse_error_is_scale_invariant() {
    use crate::sample::{sparse_rel_error, SparseDepth};
    let pts: Vec<SparseDepth> = (0..4)
        .map(|i| SparseDepth {
            index: i,
            depth: 1.0 + i as f32,
        })
        .collect();
    let mut scratch = Vec::new();
    let scaled = [3.0f32, 6.0, 9.0, 12.0];
    assert_eq!(sparse_rel_error(&scaled, &pts, 4, &mut scratch), Some(0.0));
    let one_off = [1.0f32, 2.0, 3.0, 8.0];
    let e = sparse_rel_error(&one_off, &pts, 4, &mut scratch).unwrap();
    assert!((e - 1.0 / 4.0).abs() < 1e-9, "{e}");
    assert_eq!(sparse_rel_error(&one_off, &pts, 5, &mut scratch), None);
    let bad = [f32::NAN, 0.0, -1.0, 4.0];
    assert_eq!(sparse_rel_error(&bad, &pts, 2, &mut scratch), None);
}
