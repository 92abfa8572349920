//! The `realtime` section of `report.json`: whether the machine kept up — CPU time per
//! service, per-frame deadline misses, frames skipped per topic and consumer, learning steps per
//! second and glass-to-pose latency (camera publish → pose publish).

use serde_json::{json, Map, Value};
use sol_ipc::stats::LatencyHistogram;
use std::collections::BTreeMap;

/// Name of the SLAM's glass-to-pose histogram (camera publish → pose publish).
pub use sol_messages::slam_histograms::GLASS_TO_POSE;
/// Name of the SLAM's per-frame tracking-time histogram.
pub use sol_messages::slam_histograms::TRACKING_TIME;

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
        "learning": {
            "steps": i.learning_steps,
            "steps_per_s": per_s(i.learning_steps as f64),
            "cpu_ms_per_step": learner_ms_per_step(&i.cpu_s, i.learning_steps),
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
        assert_eq!(v["cpu_s"]["total"], 8.0);
        assert_eq!(v["cpu_cores_used"], 0.8);
        let p99 = v["glass_to_pose_ms"]["p99"].as_f64().unwrap();
        assert!((9.5..10.5).contains(&p99), "{p99}");
        assert_eq!(v["glass_to_pose_ms"]["max"], 200.0);
        let f = &v["skipped"]["camera/frames"];
        assert_eq!(f["published"], 100);
        assert_eq!(f["consumers"]["slam"]["skipped"], 20);
        assert_eq!(f["consumers"]["depth"]["skipped"], 70);
        assert!(v["skipped"].get("control/ack").is_none());
    }
}
