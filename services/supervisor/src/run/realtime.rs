//! The `realtime` section of `report.json`: whether the machine kept up — CPU time per
//! service, per-frame deadline misses, frames skipped per topic and consumer, learning steps per
//! second, glass-to-pose latency (camera publish → pose publish) and the end-to-end latency
//! paths ([`latency_paths`]).

use serde_json::{json, Map, Value};
use sol_ipc::stats::LatencyHistogram;
use std::collections::BTreeMap;

/// Name of the SLAM's glass-to-pose histogram (camera publish → pose publish).
pub use sol_messages::slam_histograms::GLASS_TO_POSE;
/// Name of the SLAM's per-frame tracking-time histogram.
pub use sol_messages::slam_histograms::TRACKING_TIME;

/// Upper edges of the latency histograms of `latency_paths`, ms: log-spaced 1-2-5 from
/// 0.1 ms to 10 s (`counts` has one more entry, for values above 10 s).
pub const PATH_BUCKETS_MS: [f64; 16] = [
    0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0,
    10000.0,
];

/// The end-to-end latency paths: `(key in report.json, service, histogram name)`.
const PATHS: [(&str, &str, &str); 3] = [
    (
        "publish_to_depth",
        "depth",
        sol_messages::depth_histograms::FRAME_TO_DEPTH,
    ),
    ("publish_to_pose", "slam", GLASS_TO_POSE),
    (
        "keyframe_to_refined_inference",
        "depth",
        sol_messages::depth_histograms::KEYFRAME_TO_REFINED,
    ),
];

/// One latency path: [`ms_summary`] plus a histogram on [`PATH_BUCKETS_MS`].
pub fn path_summary(h: &LatencyHistogram) -> Value {
    let edges: Vec<u64> = PATH_BUCKETS_MS.iter().map(|ms| (ms * 1e6) as u64).collect();
    let mut v = ms_summary(h);
    v["histogram"] = json!({
        "le_ms": PATH_BUCKETS_MS,
        "counts": h.counts_by_edges(&edges),
    });
    v
}

/// The `latency_paths` object: per frame, camera publish → depth published
/// (`publish_to_depth`), camera publish → pose published (`publish_to_pose`, the glass-to-pose
/// histogram), and keyframe event → first inference with refiners learned from it
/// (`keyframe_to_refined_inference`); an empty path has count 0.
pub fn latency_paths(hists: &BTreeMap<String, BTreeMap<String, LatencyHistogram>>) -> Value {
    let empty = LatencyHistogram::new();
    let mut out = Map::new();
    for (key, svc, name) in PATHS {
        let h = hists.get(svc).and_then(|m| m.get(name)).unwrap_or(&empty);
        out.insert(key.to_string(), path_summary(h));
    }
    Value::Object(out)
}

/// What the section is computed from (all instances of every service merged).
pub struct RealtimeInputs<'a> {
    /// Merged histograms per service, then per topic / histogram name.
    pub hists: &'a BTreeMap<String, BTreeMap<String, LatencyHistogram>>,
    /// Samples sent per topic, all publishers.
    pub sent: &'a BTreeMap<String, u64>,
    /// Summed counters per service.
    pub counters: &'a BTreeMap<String, BTreeMap<String, u64>>,
    /// `(service, cpu_s)`, plus `depth_learner` for the learner threads.
    pub cpu_s: Vec<(String, f64)>,
    /// Learning steps reported (loss reports).
    pub learning_steps: u64,
    /// Wall time of the run, s.
    pub duration_s: f64,
    /// Nominal frame period, ms (dataset rate × stride), when known.
    pub frame_period_ms: Option<f64>,
}

/// Percentiles of a histogram in milliseconds.
pub fn ms_summary(h: &LatencyHistogram) -> Value {
    let ms = |ns: u64| (ns as f64 / 1e6 * 1000.0).round() / 1000.0;
    json!({
        "count": h.count(),
        "p50": ms(h.quantile_ns(0.5)),
        "p90": ms(h.quantile_ns(0.9)),
        "p99": ms(h.quantile_ns(0.99)),
        "max": ms(h.max_ns()),
    })
}

fn counter(c: &BTreeMap<String, BTreeMap<String, u64>>, svc: &str, key: &str) -> u64 {
    c.get(svc).and_then(|m| m.get(key)).copied().unwrap_or(0)
}

/// Topics that carry control traffic, not data: left out of the skip table.
fn is_data_topic(topic: &str) -> bool {
    topic.contains('/') && !topic.starts_with("control")
}

/// Per data topic: samples published, and per consumer samples received and skipped
/// (published − received; a consumer that was down for a while skipped those too).
pub fn skipped(
    hists: &BTreeMap<String, BTreeMap<String, LatencyHistogram>>,
    sent: &BTreeMap<String, u64>,
) -> Value {
    let mut out = Map::new();
    for (topic, &published) in sent.iter().filter(|(t, _)| is_data_topic(t)) {
        let mut consumers = Map::new();
        for (svc, h) in hists {
            if let Some(th) = h.get(topic) {
                consumers.insert(
                    svc.clone(),
                    json!({
                        "received": th.count(),
                        "skipped": published.saturating_sub(th.count()),
                    }),
                );
            }
        }
        out.insert(
            topic.clone(),
            json!({ "published": published, "consumers": consumers }),
        );
    }
    Value::Object(out)
}

/// CPU time of the learner threads (`depth_learner`) per learning step, ms: everything the
/// learner does (samples, steps, the regression guard's checks) over the steps it made; `None`
/// without steps or without the learner's CPU time.
fn learner_ms_per_step(cpu_s: &[(String, f64)], steps: u64) -> Option<f64> {
    let (_, s) = cpu_s.iter().find(|(n, _)| n == "depth_learner")?;
    (steps > 0).then(|| (s * 1e3 / steps as f64 * 10.0).round() / 10.0)
}

/// The learner's time per phase of its loop (`sol_adapt::phases`, from the depth service's
/// `learner_<phase>_{cpu,runqueue,wall}_us` counters, up to its last step): per phase, CPU
/// seconds of the learner's threads, seconds they waited runnable for a CPU, wall seconds,
/// and CPU ms per learning step; `null` before the first step.
fn learner_phases(c: &BTreeMap<String, BTreeMap<String, u64>>, steps: u64) -> Value {
    let s = |us: u64| (us as f64 / 1e4).round() / 100.0;
    let mut out = Map::new();
    for p in sol_adapt::phases::Phase::ALL {
        let get = |what: &str| counter(c, "depth", &format!("learner_{}_{what}_us", p.name()));
        let cpu = get("cpu");
        out.insert(
            p.name().into(),
            json!({
                "cpu_s": s(cpu),
                "runqueue_s": s(get("runqueue")),
                "wall_s": s(get("wall")),
                "cpu_ms_per_step": (steps > 0)
                    .then(|| (cpu as f64 / 1e3 / steps as f64 * 10.0).round() / 10.0),
            }),
        );
    }
    match steps > 0 {
        true => Value::Object(out),
        false => Value::Null,
    }
}

/// Builds the section.
pub fn section(i: &RealtimeInputs<'_>) -> Value {
    let published = counter(i.counters, "camera", "frames_published");
    let tracked = counter(i.counters, "slam", "frames_tracked");
    let poses = tracked.saturating_sub(counter(i.counters, "slam", "frames_without_pose"));
    let within = counter(i.counters, "slam", "frames_within_deadline");
    let misses = published.saturating_sub(within);
    let pct = |n: u64| {
        if published == 0 {
            0.0
        } else {
            (n as f64 / published as f64 * 1000.0).round() / 10.0
        }
    };
    let empty = LatencyHistogram::new();
    let slam = i.hists.get("slam");
    let glass = slam.and_then(|h| h.get(GLASS_TO_POSE)).unwrap_or(&empty);
    let mut cpu = Map::new();
    let mut total = 0.0;
    for (svc, s) in &i.cpu_s {
        cpu.insert(svc.clone(), json!((s * 100.0).round() / 100.0));
        if !svc.ends_with("_learner") {
            total += s;
        }
    }
    cpu.insert("total".into(), json!((total * 100.0).round() / 100.0));
    let per_s = |n: f64| {
        if i.duration_s > 0.0 {
            (n / i.duration_s * 1000.0).round() / 1000.0
        } else {
            0.0
        }
    };
    json!({
        "frames_published": published,
        "poses": poses,
        "poses_pct": pct(poses),
        "deadline": {
            "frame_period_ms": i.frame_period_ms,
            "frames_within": within,
            "misses": misses,
            "miss_pct": pct(misses),
        },
        "glass_to_pose_ms": ms_summary(glass),
        "latency_paths": latency_paths(i.hists),
        "learning": {
            "steps": i.learning_steps,
            "steps_per_s": per_s(i.learning_steps as f64),
            "cpu_ms_per_step": learner_ms_per_step(&i.cpu_s, i.learning_steps),
            "phases": learner_phases(i.counters, i.learning_steps),
        },
        "cpu_s": cpu,
        "cpu_cores_used": per_s(total),
        "skipped": skipped(i.hists, i.sent),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hist(values_ms: &[u64]) -> LatencyHistogram {
        let mut h = LatencyHistogram::new();
        for v in values_ms {
            h.record(v * 1_000_000);
        }
        h
    }

    #[test]
    fn section_counts_misses_skips_and_rates() {
        let mut hists = BTreeMap::new();
        let mut slam = BTreeMap::new();
        slam.insert(GLASS_TO_POSE.to_string(), hist(&[10; 99]));
        slam.get_mut(GLASS_TO_POSE).unwrap().merge(&hist(&[200]));
        slam.insert("camera/frames".to_string(), hist(&[1; 80]));
        hists.insert("slam".to_string(), slam);
        let mut depth = BTreeMap::new();
        depth.insert("camera/frames".to_string(), hist(&[1; 30]));
        hists.insert("depth".to_string(), depth);
        let sent = BTreeMap::from([
            ("camera/frames".to_string(), 100u64),
            ("control/ack".to_string(), 5),
        ]);
        let counters = BTreeMap::from([
            (
                "camera".to_string(),
                BTreeMap::from([("frames_published".to_string(), 100u64)]),
            ),
            (
                "slam".to_string(),
                BTreeMap::from([
                    ("frames_tracked".to_string(), 80u64),
                    ("frames_without_pose".to_string(), 2),
                    ("frames_within_deadline".to_string(), 75),
                ]),
            ),
            (
                "depth".to_string(),
                BTreeMap::from([
                    ("learner_step_cpu_us".to_string(), 800_000u64),
                    ("learner_step_runqueue_us".to_string(), 250_000),
                    ("learner_step_wall_us".to_string(), 1_100_000),
                    ("learner_guard_cpu_us".to_string(), 200_000),
                ]),
            ),
        ]);
        let v = section(&RealtimeInputs {
            hists: &hists,
            sent: &sent,
            counters: &counters,
            cpu_s: vec![
                ("slam".into(), 3.0),
                ("depth".into(), 5.0),
                ("depth_learner".into(), 1.0),
            ],
            learning_steps: 20,
            duration_s: 10.0,
            frame_period_ms: Some(33.333),
        });
        assert_eq!(v["poses"], 78);
        assert_eq!(v["poses_pct"], 78.0);
        assert_eq!(v["deadline"]["misses"], 25);
        assert_eq!(v["deadline"]["miss_pct"], 25.0);
        assert_eq!(v["learning"]["steps_per_s"], 2.0);
        // 1 s of learner CPU over 20 steps.
        assert_eq!(v["learning"]["cpu_ms_per_step"], 50.0);
        // Of which 40 ms in the steps themselves and 10 ms in the guard's checks.
        let ph = &v["learning"]["phases"];
        assert_eq!(ph["step"]["cpu_ms_per_step"], 40.0);
        assert_eq!(ph["step"]["cpu_s"], 0.8);
        assert_eq!(ph["step"]["runqueue_s"], 0.25);
        assert_eq!(ph["step"]["wall_s"], 1.1);
        assert_eq!(ph["guard"]["cpu_ms_per_step"], 10.0);
        assert_eq!(ph["sample"]["cpu_s"], 0.0);
        assert_eq!(v["cpu_s"]["total"], 8.0);
        assert_eq!(v["cpu_cores_used"], 0.8);
        let p99 = v["glass_to_pose_ms"]["p99"].as_f64().unwrap();
        assert!((9.5..10.5).contains(&p99), "{p99}");
        assert_eq!(v["glass_to_pose_ms"]["max"], 200.0);
        // The same histogram is the publish → pose path, bucketed: 99 values ≤ 10 ms, one
        // ≤ 200 ms; the depth paths are empty.
        let p = &v["latency_paths"]["publish_to_pose"];
        assert_eq!(p["count"], 100);
        let counts: Vec<u64> = p["histogram"]["counts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap())
            .collect();
        assert_eq!(counts.len(), PATH_BUCKETS_MS.len() + 1);
        let at = |ms: f64| PATH_BUCKETS_MS.iter().position(|&e| e == ms).unwrap();
        assert_eq!(counts[at(10.0)], 99);
        assert_eq!(counts[at(200.0)], 1);
        assert_eq!(counts.iter().sum::<u64>(), 100);
        assert_eq!(v["latency_paths"]["publish_to_depth"]["count"], 0);
        assert_eq!(
            v["latency_paths"]["keyframe_to_refined_inference"]["count"],
            0
        );
        let f = &v["skipped"]["camera/frames"];
        assert_eq!(f["published"], 100);
        assert_eq!(f["consumers"]["slam"]["skipped"], 20);
        assert_eq!(f["consumers"]["depth"]["skipped"], 70);
        assert!(v["skipped"].get("control/ack").is_none());
    }
}
