use super::*;
use crate::guard::tests::{adapter, params, sample, set, slanted, values};
use crate::guard::{Evidence, GuardParams};
use crate::test_util::Slant;
use candle_core::{Device, Tensor};

fn prequential() -> GuardParams {
    GuardParams {
        evidence: Evidence::Prequential,
        holdout_size: 8,
        ..params()
    }
}

fn guard(p: GuardParams, net: &Slant) -> RegressionGuard {
    RegressionGuard::new(p, &net.trainable_vars(), None)
        .unwrap()
        .starting_at(0)
}

/// A candidate that training made: one step (so the guard knows the candidate moved on from
/// the accepted state), then the variables set to `c`.
fn trained(net: &Slant, ad: &mut Adapter, c: [f32; 2]) {
    if !ad.ready() {
        ad.push(sample(90)).unwrap();
        ad.push(sample(91)).unwrap();
    }
    ad.step(net).unwrap().unwrap();
    set(net, c[0], c[1]);
}

/// Test-then-train on a real learning run: every pair is scored, then trained on. Each
/// pair's candidate score is bit for bit the score of the variables as they were just
/// before it joined the buffer (re-scored afterwards from a saved copy), never that of a
/// later state: the final state, which trained on all of them, scores them differently.
/// Scoring leaves the variables as they were; nothing is held out.
#[test]
fn a_pair_is_scored_on_arrival_by_states_that_have_not_trained_on_it() {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = guard(prequential(), &net);
    let mut before = Vec::new();
    for k in 0..6 {
        let s = sample(k);
        before.push(values(&net));
        let train = g.offer(s, &ad, &net).unwrap().expect("never held out");
        assert_eq!(
            values(&net),
            *before.last().unwrap(),
            "scoring restores the candidate"
        );
        ad.push(train).unwrap();
        ad.step(&net).unwrap();
    }
    let final_state = values(&net);
    let ledger: Vec<Scored> = g.evidence().copied().collect();
    assert_eq!(ledger.len(), 6);
    assert_eq!((g.counts().scored, g.counts().held_out), (6, 0));
    // Pair 0 arrived before any step: the candidate was the accepted (= frozen) state.
    assert_eq!(ledger[0].candidate, None);
    assert_eq!(ledger[0].accepted, ledger[0].frozen);
    let mut later_differs = 0;
    for (k, p) in ledger.iter().enumerate() {
        let s = sample(k as u64);
        set(&net, before[k][0], before[k][1]);
        let then = ad.validate(&net, &s).unwrap();
        assert_eq!(p.candidate.unwrap_or(p.accepted), then, "pair {k}");
        set(&net, final_state[0], final_state[1]);
        later_differs += (ad.validate(&net, &s).unwrap() != then) as usize;
        set(&net, 0.5, 0.4);
        assert_eq!(
            p.frozen,
            ad.validate(&net, &s).unwrap(),
            "frozen score, pair {k}"
        );
    }
    assert!(
        later_differs >= 5,
        "the trained state scores the pairs differently"
    );
}

/// The evidence grows with every pair (no ring, no hold-out) and a check reports its size;
/// every pair with a distinct candidate score judges it.
#[test]
fn the_evidence_grows_with_every_pair() {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = guard(prequential(), &net);
    trained(&net, &mut ad, [0.45, 0.3]);
    for k in 0..20 {
        g.offer(sample(k), &ad, &net).unwrap();
        assert_eq!(g.evidence_len(), k as usize + 1);
    }
    let r = g.check(&mut ad, &net, 2).unwrap();
    assert_eq!((r.holdout, r.evidence), (20, 20), "{r:?}");
    assert_eq!(r.counts.scored, 20);
    assert_eq!(r.counts.held_out, 0);
}

/// A better candidate (the true plane) is accepted on the pairs it scored on arrival; its
/// pairs then vouch for the accepted state with the candidate's scores. A worse candidate
/// afterwards is judged only on the pairs of its own branch and rolled back to exactly the
/// accepted values; then a changed scene on which the frozen slant is better sends the
/// accepted state back to frozen.
#[test]
fn accept_roll_back_and_back_to_frozen_on_arrival_scores() {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = guard(prequential(), &net);
    let good = [2f32.ln(), 0.0];
    trained(&net, &mut ad, good);
    for k in 0..4 {
        g.offer(sample(k), &ad, &net).unwrap();
    }
    let r = g.check(&mut ad, &net, 2).unwrap();
    assert_eq!(r.decision, GuardDecision::Accepted, "{r:?}");
    assert!(r.candidate < r.frozen, "{r:?}");
    assert!(g
        .evidence()
        .all(|p| Some(p.accepted) == p.candidate && p.branch < g.branch()));
    // A new branch: no pair of it yet, so nothing judges the candidate.
    trained(&net, &mut ad, [0.3, 0.9]);
    let r = g.check(&mut ad, &net, 4).unwrap();
    assert_eq!(
        (r.decision, r.holdout, r.evidence),
        (GuardDecision::Waiting, 0, 4)
    );
    for k in 4..6 {
        g.offer(sample(k), &ad, &net).unwrap();
    }
    let r = g.check(&mut ad, &net, 6).unwrap();
    assert_eq!(r.decision, GuardDecision::RolledBack, "{r:?}");
    assert_eq!(r.holdout, 2, "only the branch's pairs judge the candidate");
    assert_eq!(values(&net), good);
    // The scene changes: the frozen slant fits the new pairs better than the flat state.
    trained(&net, &mut ad, good);
    for k in 0..3 {
        g.offer(slanted(k, 40 + k, 0.4), &ad, &net).unwrap();
    }
    let r = g.check(&mut ad, &net, 8).unwrap();
    assert_eq!(r.decision, GuardDecision::RolledBackToFrozen, "{r:?}");
    assert_eq!(values(&net), [0.5, 0.4]);
    assert_eq!(g.counts().stale, 0);
}

/// An accepted state whose evidence has all expired goes back to frozen (stale); a check right
/// after an acceptance does not (the accepting pairs still vouch for it).
#[test]
fn an_accepted_state_without_fresh_evidence_goes_back_to_frozen() {
    let net = Slant::new(0.4);
    let mut ad = adapter(&net);
    let mut g = guard(
        GuardParams {
            max_age: 100,
            ..prequential()
        },
        &net,
    );
    trained(&net, &mut ad, [2f32.ln(), 0.0]);
    for k in 0..4 {
        g.offer(sample(k), &ad, &net).unwrap();
    }
    assert_eq!(
        g.check(&mut ad, &net, 2).unwrap().decision,
        GuardDecision::Accepted
    );
    let r = g.check(&mut ad, &net, 4).unwrap();
    assert_eq!(r.decision, GuardDecision::Waiting, "{r:?}");
    g.observe(1000);
    let r = g.check(&mut ad, &net, 6).unwrap();
    assert_eq!(r.decision, GuardDecision::RolledBackToFrozen, "{r:?}");
    assert_eq!(
        (r.evidence, g.counts().stale, g.counts().expired),
        (0, 1, 4)
    );
    assert_eq!(values(&net), [0.5, 0.4]);
}

/// The same pairs in the same order: the same ledger and the same reports (bit for bit).
#[test]
fn prequential_checks_are_deterministic() {
    let run = || {
        let net = Slant::new(0.4);
        let mut ad = adapter(&net);
        let mut g = guard(prequential(), &net);
        let mut reports = Vec::new();
        for k in 0..8 {
            let s = g.offer(sample(k), &ad, &net).unwrap().unwrap();
            ad.push(s).unwrap();
            if let Some(r) = ad.step(&net).unwrap() {
                if g.due(r.step) {
                    reports.push(g.check(&mut ad, &net, r.step).unwrap());
                }
            }
        }
        (
            reports,
            g.evidence().copied().collect::<Vec<_>>(),
            values(&net),
        )
    };
    let (a, b) = (run(), run());
    assert!(a.0.iter().any(|r| r.decision == GuardDecision::Accepted));
    // Debug strings: the reports' NaN means (waiting) compare equal there.
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
}

/// A guard restarted over refiners that are not the frozen ones scores the accepted state
/// apart from the frozen network.
#[test]
fn a_resumed_accepted_state_is_scored_apart_from_frozen() {
    let frozen = Slant::new(0.4);
    let vals = vec![frozen.trainable_vars()[0].as_tensor().copy().unwrap()];
    let net = Slant::new(0.4);
    let t = Tensor::from_vec(vec![2f32.ln(), 0.0], 2, &Device::Cpu).unwrap();
    net.trainable_vars()[0].set(&t).unwrap();
    let ad = adapter(&net);
    let mut g = RegressionGuard::new(prequential(), &net.trainable_vars(), Some(vals))
        .unwrap()
        .starting_at(0);
    g.offer(sample(0), &ad, &net).unwrap();
    let p = *g.evidence().next().unwrap();
    assert_eq!(p.candidate, None);
    assert!(p.accepted.sparse_rel < p.frozen.sparse_rel, "{p:?}");
}
