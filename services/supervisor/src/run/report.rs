//! Merges the services' stats files into `report.json`.

use super::children::ServiceProc;
use serde_json::{json, Map, Value};
use sol_ipc::service::ServiceStats;
use sol_ipc::stats::LatencyHistogram;
use std::collections::BTreeMap;
use std::path::Path;

/// All instances' stats of the run, grouped by service name.
pub fn read_stats(out_dir: &Path) -> BTreeMap<String, Vec<ServiceStats>> {
    let mut by_service: BTreeMap<String, Vec<ServiceStats>> = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(out_dir.join("stats")) else {
        return by_service;
    };
    for e in entries.flatten() {
        let path = e.path();
        if path.extension().is_none_or(|x| x != "json") {
            continue;
        }
        match sol_ipc::service::read_json::<ServiceStats>(&path) {
            Ok(Some(s)) => by_service.entry(s.service.clone()).or_default().push(s),
            Ok(None) => {}
            Err(e) => tracing::warn!(error = %e, "unreadable stats file"),
        }
    }
    by_service
}

/// Everything `report.json` needs besides the stats files.
pub struct RunSummary<'a> {
    /// Run id.
    pub run_id: &'a str,
    /// Config file given.
    pub config_file: &'a Path,
    /// Effective config.
    pub config: &'a sol_config::SolConfig,
    /// Why the run ended.
    pub exit_reason: &'a str,
    /// Details (error text).
    pub exit_detail: String,
    /// Wall time, s.
    pub duration_s: f64,
    /// Supervised services.
    pub procs: &'a [ServiceProc],
    /// `(dead nodes cleaned, files removed)` by the final cleanup.
    pub cleanup: (u64, usize),
    /// Learning summary from the stop rule.
    pub learning: Value,
}

/// Builds the report from the summary and the stats files.
pub fn build(s: &RunSummary<'_>, stats: &BTreeMap<String, Vec<ServiceStats>>) -> Value {
    let mut services = Map::new();
    let mut latency: BTreeMap<String, Map<String, Value>> = BTreeMap::new();
    for p in s.procs {
        let name = p.kind.name();
        let inst = stats.get(name).map(Vec::as_slice).unwrap_or(&[]);
        let mut counters: BTreeMap<String, u64> = BTreeMap::new();
        let mut info: BTreeMap<String, String> = BTreeMap::new();
        let mut hists: BTreeMap<String, LatencyHistogram> = BTreeMap::new();
        for st in inst {
            for (k, v) in &st.counters {
                *counters.entry(k.clone()).or_insert(0) += v;
            }
            info.extend(st.info.clone());
            for (topic, snap) in &st.latency {
                hists
                    .entry(topic.clone())
                    .or_default()
                    .merge(&LatencyHistogram::from_snapshot(snap));
            }
        }
        for (topic, h) in hists {
            latency
                .entry(topic)
                .or_default()
                .insert(name.to_string(), json!(h.summary()));
        }
        services.insert(
            name.to_string(),
            json!({
                "restarts": p.restarts,
                "instances": inst.len(),
                "exits": p.exits,
                "final": p.done.as_ref().map(|d| format!("{d:?}")),
                "counters": counters,
                "info": info,
            }),
        );
    }
    let cam = services.get("camera").and_then(|c| c.get("counters"));
    let counter = |k: &str| cam.and_then(|c| c.get(k)).cloned().unwrap_or(json!(0));
    let tracking = tracking_summary(services.get("slam").and_then(|c| c.get("counters")));
    let mut learning = s.learning.clone();
    if let Some(l) = learning.as_object_mut() {
        l.insert(
            "gate".into(),
            gate_summary(services.get("depth").and_then(|c| c.get("counters"))),
        );
    }
    json!({
        "run_id": s.run_id,
        "config_file": s.config_file.display().to_string(),
        "dataset": s.config.run.dataset_path().display().to_string(),
        "mode": s.config.run.mode.name(),
        "max_frames": s.config.run.max_frames,
        "frame_stride": s.config.run.frame_stride,
        "drop_fraction": s.config.run.drop_fraction,
        "exit": { "reason": s.exit_reason, "detail": s.exit_detail },
        "duration_s": s.duration_s,
        "frames": {
            "read": counter("frames_read"),
            "published": counter("frames_published"),
            "skipped": counter("frames_skipped"),
            "dropped": counter("frames_dropped"),
        },
        "tracking": tracking,
        "services": services,
        "latency_us": latency,
        "learning": learning,
        "ipc_cleanup": { "dead_nodes_cleaned": s.cleanup.0, "files_removed": s.cleanup.1 },
    })
}

/// The SLAM service's tracking counters summed over its instances: frames tracked and without
/// pose, losses (a tracked frame followed by a failed one), relocalisations, new maps after a
/// loss and how many of them were bridged to the old trajectory by PnP.
fn tracking_summary(slam_counters: Option<&Value>) -> Value {
    let get = |k: &str| {
        slam_counters
            .and_then(|c| c.get(k))
            .and_then(Value::as_u64)
            .unwrap_or(0)
    };
    json!({
        "frames_tracked": get("frames_tracked"),
        "frames_without_pose": get("frames_without_pose"),
        "losses": get("tracking_losses"),
        "relocalisations": get("relocalisations"),
        "new_maps": get("new_maps"),
        "bridged_maps": get("bridged_maps"),
        "trajectory_breaks": get("trajectory_breaks"),
    })
}

/// The supervision gate's counts from the depth service's counters: pairs that passed, pairs
/// handed to the learner, and refused pairs per reason (`adapt_gate_<reason>`).
fn gate_summary(depth_counters: Option<&Value>) -> Value {
    let get = |k: &str| {
        depth_counters
            .and_then(|c| c.get(k))
            .and_then(Value::as_u64)
            .unwrap_or(0)
    };
    let mut gated = Map::new();
    let mut total = 0;
    for r in sol_adapt::GateReason::ALL {
        let n = get(&format!("adapt_gate_{}", r.name()));
        total += n;
        gated.insert(r.name().into(), json!(n));
    }
    json!({
        "passed": get("adapt_gate_passed"),
        "submitted": get("adapt_pairs_submitted"),
        "gated": total,
        "gated_by_reason": gated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gate_summary_reads_the_depth_counters() {
        let c = json!({
            "adapt_gate_passed": 7,
            "adapt_pairs_submitted": 6,
            "adapt_gate_few_inliers": 2,
            "adapt_gate_recovering": 1,
        });
        let g = gate_summary(Some(&c));
        assert_eq!(g["passed"], 7);
        assert_eq!(g["submitted"], 6);
        assert_eq!(g["gated"], 3);
        assert_eq!(g["gated_by_reason"]["few_inliers"], 2);
        assert_eq!(g["gated_by_reason"]["low_parallax"], 0);
        assert_eq!(gate_summary(None)["gated"], 0);
    }

    #[test]
    fn tracking_summary_reads_the_slam_counters() {
        let c = json!({
            "frames_tracked": 100,
            "frames_without_pose": 4,
            "tracking_losses": 2,
            "relocalisations": 1,
            "new_maps": 1,
            "bridged_maps": 1,
            "trajectory_breaks": 1,
        });
        let t = tracking_summary(Some(&c));
        assert_eq!(t["frames_without_pose"], 4);
        assert_eq!(t["losses"], 2);
        assert_eq!(t["relocalisations"], 1);
        assert_eq!(t["bridged_maps"], 1);
        let empty = tracking_summary(None);
        assert_eq!(empty["losses"], 0);
        assert_eq!(empty["frames_tracked"], 0);
    }
}
