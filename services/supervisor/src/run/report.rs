//! Merges the services' stats files into `report.json`.

use super::children::ServiceProc;
use super::realtime;
use serde_json::{json, Map, Value};
use sol_ipc::stats::LatencyHistogram;
use sol_messages::slam_histograms::{LOCKSTEP_MAPPING_WAIT, TRACKING_STAGES};
use sol_runtime::service::ServiceStats;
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
        match sol_runtime::service::read_json::<ServiceStats>(&path) {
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
    /// The CPU budget the services were started with.
    pub budget: &'a sol_config::budget::Budget,
}

/// The counters of a service over its instances: each counter summed, except those a service
/// keeps as a run-wide total (`ServiceStats::totals`), which are the largest instance's total.
fn merge_counters(instances: &[ServiceStats]) -> BTreeMap<String, u64> {
    let mut counters: BTreeMap<String, u64> = BTreeMap::new();
    let mut totals: BTreeMap<String, u64> = BTreeMap::new();
    for st in instances {
        for (k, v) in &st.counters {
            *counters.entry(k.clone()).or_insert(0) += v;
        }
        for (k, v) in &st.totals {
            let t = totals.entry(k.clone()).or_insert(0);
            *t = (*t).max(*v);
        }
    }
    counters.extend(totals);
    counters
}

/// Builds the report from the summary and the stats files.
pub fn build(s: &RunSummary<'_>, stats: &BTreeMap<String, Vec<ServiceStats>>) -> Value {
    let mut services = Map::new();
    let mut latency: BTreeMap<String, Map<String, Value>> = BTreeMap::new();
    let mut all_hists: BTreeMap<String, BTreeMap<String, LatencyHistogram>> = BTreeMap::new();
    let mut all_counters: BTreeMap<String, BTreeMap<String, u64>> = BTreeMap::new();
    let mut sent: BTreeMap<String, u64> = BTreeMap::new();
    for p in s.procs {
        let name = p.kind.name();
        let inst = stats.get(name).map(Vec::as_slice).unwrap_or(&[]);
        let counters = merge_counters(inst);
        let mut info: BTreeMap<String, String> = BTreeMap::new();
        let mut hists: BTreeMap<String, LatencyHistogram> = BTreeMap::new();
        for st in inst {
            info.extend(st.info.clone());
            for (topic, n) in &st.sent {
                *sent.entry(topic.clone()).or_insert(0) += n;
            }
            for (topic, snap) in &st.latency {
                hists
                    .entry(topic.clone())
                    .or_default()
                    .merge(&LatencyHistogram::from_snapshot(snap));
            }
        }
        for (topic, h) in &hists {
            latency
                .entry(topic.clone())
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
        all_hists.insert(name.to_string(), hists);
        all_counters.insert(name.to_string(), counters);
    }
    let cam = services.get("camera").and_then(|c| c.get("counters"));
    let counter = |k: &str| cam.and_then(|c| c.get(k)).cloned().unwrap_or(json!(0));
    let mut tracking = tracking_summary(services.get("slam").and_then(|c| c.get("counters")));
    add_map_size(
        &mut tracking,
        services.get("slam").and_then(|c| c.get("info")),
    );
    if let (Some(hists), Some(t)) = (all_hists.get("slam"), tracking.as_object_mut()) {
        add_tracking_times(t, hists);
    }
    let frame_period_ms = services
        .get("slam")
        .and_then(|c| c.pointer("/info/frame_period_ms"))
        .and_then(Value::as_str)
        .and_then(|v| v.parse::<f64>().ok());
    let mut cpu_s: Vec<(String, f64)> = Vec::new();
    for p in s.procs {
        cpu_s.push((p.kind.name().to_string(), p.cpu.total_s()));
        if p.kind == sol_messages::ServiceKind::Depth {
            cpu_s.push(("depth_learner".into(), p.learner_cpu.total_s()));
        }
    }
    let realtime = realtime::section(&realtime::RealtimeInputs {
        hists: &all_hists,
        sent: &sent,
        counters: &all_counters,
        cpu_s,
        learning_steps: s
            .learning
            .get("loss_reports")
            .and_then(Value::as_u64)
            .unwrap_or(0),
        duration_s: s.duration_s,
        frame_period_ms,
    });
    let budget = budget_json(s);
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
        // A live source (`camera.source`) has no dataset folder: the report names the source.
        "dataset": if s.config.camera.source.is_empty() {
            s.config.run.dataset_path().display().to_string()
        } else {
            s.config.camera.source.clone()
        },
        "mode": s.config.run.mode.name(),
        "max_frames": s.config.run.max_frames,
        "frame_stride": s.config.run.frame_stride,
        "frame_stride_offset": s.config.run.frame_stride_offset,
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
        "realtime": realtime,
        "budget": budget,
        "services": services,
        "latency_us": latency,
        "learning": learning,
        "depth_demand": demand_summary(
            services.get("slam").and_then(|c| c.get("counters")),
            services.get("depth").and_then(|c| c.get("counters")),
        ),
        "ipc_cleanup": { "dead_nodes_cleaned": s.cleanup.0, "files_removed": s.cleanup.1 },
        "recording": services.get("recorder").map(|r| recording_summary(r, &sent)),
    })
}

/// The `recording` section (`sol run --record`): the file, and per channel (recorder info
/// `channel.<key>` = `"<mcap topic> <schema> <- <sol topic>"`) the samples its sol topic sent
/// (all publishers), what the recorder received and wrote, and `dropped`: the samples the
/// transport replaced before the recorder took them (realtime's newest-only delivery:
/// `sent - received`) plus those its writer's queue refused. Poses of untracked frames are
/// received but not written (`untracked`), and so are calibrations that repeat the one written
/// (`repeats`).
fn recording_summary(recorder: &Value, sent: &BTreeMap<String, u64>) -> Value {
    let counter = |k: &str| {
        recorder
            .pointer(&format!("/counters/{k}"))
            .and_then(Value::as_u64)
    };
    let mut channels = Map::new();
    let info = recorder.get("info").and_then(Value::as_object);
    for (name, desc) in info.into_iter().flatten() {
        let (Some(key), Some(desc)) = (name.strip_prefix("channel."), desc.as_str()) else {
            continue;
        };
        let mut parts = desc.split(" <- ");
        let (Some(head), Some(source)) = (parts.next(), parts.next()) else {
            continue;
        };
        let topic = head.split_whitespace().next().unwrap_or(head);
        let received = counter(&format!("received_{key}")).unwrap_or(0);
        let queue_dropped = counter(&format!("dropped_{key}")).unwrap_or(0);
        let sent_n = sent.get(source).copied().unwrap_or(0);
        let mut c = json!({
            "topic": topic,
            "source": source,
            "sent": sent_n,
            "received": received,
            "recorded": counter(&format!("recorded_{key}")).unwrap_or(0),
            "dropped": sent_n.saturating_sub(received) + queue_dropped,
            "dropped_by_queue": queue_dropped,
        });
        if key == "pose" {
            c["untracked"] = json!(counter("untracked_pose").unwrap_or(0));
        }
        if key == "calibration" {
            c["repeats"] = json!(counter("repeated_calibration").unwrap_or(0));
        }
        channels.insert(key.to_string(), c);
    }
    json!({
        "file": recorder.pointer("/info/file"),
        "channels": channels,
        "dropped": channels.values().filter_map(|c| c["dropped"].as_u64()).sum::<u64>(),
        "encode_errors": counter("encode_errors").unwrap_or(0),
    })
}

/// The `budget` section: what was declared and what the kernel applied per service, the
/// learner thread's observed class, and a warning for everything refused.
fn budget_json(s: &RunSummary<'_>) -> Value {
    let b = s.budget;
    let mut services = Map::new();
    let mut warnings: Vec<String> = Vec::new();
    for p in s.procs {
        let Some(sb) = b.service(p.kind.name()) else {
            continue;
        };
        let mut v = super::budget::service_json(sb, &p.launch, p.applied.as_ref());
        warnings.extend(p.warnings.iter().cloned());
        if p.kind == sol_messages::ServiceKind::Depth && s.config.run.adapt {
            let class = super::budget::effective_learner_class(s.config, b.learner_class);
            let mut learner = json!({
                "class_declared": b.learner_class.name(),
                "class_effective": class.name(),
                "policy_applied": null,
            });
            if let Some((policy, nice)) = p.learner_observed {
                warnings.extend(super::budget::learner_warning(class, policy, nice));
                learner["policy_applied"] = json!(policy);
                learner["nice_applied"] = json!(nice);
            }
            if let Some(o) = v.as_object_mut() {
                o.insert("learner".into(), learner);
            }
        }
        services.insert(p.kind.name().to_string(), v);
    }
    json!({
        "cores": b.cores,
        "cores_from": b.cores_from,
        "busy_threads": b.busy_threads,
        "services": services,
        "warnings": warnings,
    })
}

/// The SLAM service's tracking counters summed over its instances: frames tracked and without
/// pose, losses (a tracked frame followed by a failed one), relocalisations, new maps after a
/// loss and how many of them were bridged to the old trajectory by PnP; in realtime, frames
/// held before the first map until one had its own depth (`frames_held_for_depth`) and
/// those given up after `slam.keyframe_depth_wait_frames` (`frames_held_given_up`).
/// The SLAM's time histograms into `tracking`: `time_ms` (the tracker's own time per frame),
/// `stage_ms` (how it divides) and, in lockstep runs only, `lockstep_mapping_wait_ms` (the wait
/// for local mapping after each frame, not part of `time_ms`; a realtime run has no such wait).
fn add_tracking_times(t: &mut Map<String, Value>, hists: &BTreeMap<String, LatencyHistogram>) {
    if let Some(h) = hists.get(realtime::TRACKING_TIME) {
        t.insert("time_ms".into(), realtime::ms_summary(h));
    }
    // Where the tracking time goes: one summary per stage of the tracker.
    let stages: Map<String, Value> = TRACKING_STAGES
        .iter()
        .filter_map(|(name, key)| {
            hists
                .get(*name)
                .map(|h| (key.to_string(), realtime::ms_summary(h)))
        })
        .collect();
    if !stages.is_empty() {
        t.insert("stage_ms".into(), Value::Object(stages));
    }
    if let Some(h) = hists.get(LOCKSTEP_MAPPING_WAIT) {
        t.insert("lockstep_mapping_wait_ms".into(), realtime::ms_summary(h));
    }
}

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
        "motion_checks": get("motion_checks"),
        "trajectory_breaks": get("trajectory_breaks"),
        "frames_held_for_depth": get("frames_held"),
        "frames_held_given_up": get("frames_held_given_up"),
    })
}

/// The map's size from the SLAM service's info (the last instance's, at the end of its run):
/// `map_points_final`, `map_keyframes_final`, `map_points_fused` (points merged into another
/// by duplicate fusion) and `local_map_points_p50` (median points of the local map a frame was
/// tracked against); null when the service did not write them.
fn add_map_size(tracking: &mut Value, slam_info: Option<&Value>) {
    let Some(t) = tracking.as_object_mut() else {
        return;
    };
    for key in MAP_SIZE_KEYS {
        let v = slam_info
            .and_then(|i| i.get(key))
            .and_then(Value::as_str)
            .and_then(|s| s.parse::<u64>().ok());
        t.insert(key.into(), json!(v));
    }
}

/// The map-size entries of the SLAM service's info copied into `tracking`.
const MAP_SIZE_KEYS: [&str; 4] = [
    "map_points_final",
    "map_keyframes_final",
    "map_points_fused",
    "local_map_points_p50",
];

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

/// Depth on demand (realtime): the SLAM's requests and keyframes, and how the depth service
/// served them.
/// - `requests_sent`: keyframe candidates + map starts the SLAM asked depth for;
/// - `requests_served`: inferred for a request; `requests_already_inferred`: the frame had
///   been inferred as a spare frame; `requests_dropped`: overflowed the depth service's queue;
/// - `keyframe_requests_late`: the depth came after the candidate had given up waiting;
///   `keyframe_requests_expired`: candidates given up (the tracker decided again later);
/// - `keyframes_with_depth` / `keyframes_without_depth`: keyframes made from their own frame's
///   depth map or not; `keyframes_depth_outage`: candidates made without depth because no
///   depth map at all came while they waited; `keyframe_mean_wait_frames`: frames a deferred
///   keyframe that got its depth waited;
/// - `keyframes_depth_inferred` / `keyframes_depth_missing`: keyframe events whose frame the
///   depth service had inferred (its depth, hence learnable) or not, counted by the depth service;
/// - `frames_inferred`: depth maps published, of which `frames_spare_inferred` unrequested.
fn demand_summary(slam: Option<&Value>, depth: Option<&Value>) -> Value {
    let get = |c: Option<&Value>, k: &str| {
        c.and_then(|c| c.get(k))
            .and_then(Value::as_u64)
            .unwrap_or(0)
    };
    let (kf_req, init_req) = (
        get(slam, "depth_requests_keyframe"),
        get(slam, "depth_requests_init"),
    );
    let with = get(slam, "keyframes_with_depth");
    let waited = get(slam, "keyframe_depth_waited_frames");
    let outage = get(slam, "keyframes_depth_outage");
    let completed = get(slam, "keyframes_deferred")
        .saturating_sub(get(slam, "keyframe_requests_expired"))
        .saturating_sub(outage);
    json!({
        "requests_sent": kf_req + init_req,
        "requests_keyframe": kf_req,
        "requests_init": init_req,
        "requests_received": get(depth, "depth_requests_received"),
        "requests_served": get(depth, "depth_requests_served"),
        "requests_already_inferred": get(depth, "depth_requests_already_inferred"),
        "requests_dropped": get(depth, "depth_requests_dropped"),
        "keyframe_requests_late": get(slam, "depth_requests_late"),
        "keyframe_requests_expired": get(slam, "keyframe_requests_expired"),
        "keyframes": get(slam, "keyframes"),
        "keyframes_with_depth": with,
        "keyframes_without_depth": get(slam, "keyframes_without_depth"),
        "keyframes_depth_outage": outage,
        "keyframe_mean_wait_frames": if completed > 0 {
            json!(waited as f64 / completed as f64)
        } else {
            Value::Null
        },
        "keyframes_depth_inferred": get(depth, "keyframes_depth_inferred"),
        "keyframes_depth_missing": get(depth, "keyframes_depth_missing"),
        "frames_inferred": get(depth, "depth_published"),
        "frames_spare_inferred": get(depth, "frames_spare_inferred"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_totals_replace_the_sum_of_a_killed_instances_stale_counts() {
        // The first camera was SIGKILLed after publishing 650 frames; its last stats write
        // said 640. The second published the remaining 350 and keeps the run total.
        let stats = |published, total| ServiceStats {
            counters: BTreeMap::from([
                ("frames_published".to_string(), published),
                ("frames_read".to_string(), published),
            ]),
            totals: BTreeMap::from([("frames_published".to_string(), total)]),
            ..Default::default()
        };
        let c = merge_counters(&[stats(640, 640), stats(350, 1000)]);
        assert_eq!(c["frames_published"], 1000);
        assert_eq!(c["frames_read"], 990, "counters without a total are summed");
        let old = ServiceStats {
            counters: BTreeMap::from([("frames_published".to_string(), 5)]),
            ..Default::default()
        };
        assert_eq!(merge_counters(&[old.clone(), old])["frames_published"], 10);
    }

    #[test]
    fn recording_counts_transport_and_queue_drops_per_channel() {
        let recorder = json!({
            "counters": {"received_image": 8, "recorded_image": 7, "dropped_image": 1,
                         "received_pose": 8, "recorded_pose": 6, "dropped_pose": 0,
                         "untracked_pose": 2},
            "info": {"file": "r.mcap",
                     "channel.image": "/camera/image foxglove.CompressedImage <- camera/frames",
                     "channel.pose": "/slam/pose foxglove.PoseInFrame <- slam/pose"},
        });
        let sent = BTreeMap::from([("camera/frames".to_string(), 10), ("slam/pose".into(), 8)]);
        let r = recording_summary(&recorder, &sent);
        assert_eq!(r["file"], "r.mcap");
        let img = &r["channels"]["image"];
        assert_eq!(
            (img["sent"].as_u64(), img["dropped"].as_u64()),
            (Some(10), Some(3))
        );
        assert_eq!(img["topic"], "/camera/image");
        assert_eq!(r["channels"]["pose"]["untracked"], 2);
        assert_eq!(r["dropped"], 3);
    }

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
    fn demand_summary_reads_both_services() {
        let slam = json!({
            "depth_requests_keyframe": 10,
            "depth_requests_init": 2,
            "keyframes_deferred": 10,
            "keyframe_requests_expired": 1,
            "keyframe_depth_waited_frames": 27,
            "keyframes": 9,
            "keyframes_with_depth": 9,
        });
        let depth = json!({"depth_requests_served": 11, "depth_published": 40});
        let d = demand_summary(Some(&slam), Some(&depth));
        assert_eq!(d["requests_sent"], 12);
        assert_eq!(d["requests_served"], 11);
        assert_eq!(d["keyframes_with_depth"], 9);
        assert_eq!(d["keyframes_without_depth"], 0);
        assert_eq!(d["keyframe_mean_wait_frames"], 3.0);
        assert_eq!(d["keyframes_depth_outage"], 0);
        assert_eq!(d["frames_inferred"], 40);
        // Candidates made without depth in an outage waited for nothing: not in the mean.
        let outage = json!({
            "keyframes_deferred": 12,
            "keyframe_requests_expired": 1,
            "keyframes_depth_outage": 2,
            "keyframe_depth_waited_frames": 27,
        });
        let d = demand_summary(Some(&outage), None);
        assert_eq!(d["keyframes_depth_outage"], 2);
        assert_eq!(d["keyframe_mean_wait_frames"], 3.0);
        assert!(demand_summary(None, None)["keyframe_mean_wait_frames"].is_null());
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

    /// The tracker's time and the lockstep mapping wait are separate summaries: a frame's
    /// wait never shows in `time_ms`, and a realtime run (no wait histogram) has no wait key.
    #[test]
    fn tracking_time_excludes_the_lockstep_mapping_wait() {
        let ms = |v: &[u64]| {
            let mut h = LatencyHistogram::default();
            for &x in v {
                h.record(x * 1_000_000);
            }
            h
        };
        let mut hists = BTreeMap::new();
        hists.insert(realtime::TRACKING_TIME.to_string(), ms(&[10; 100]));
        hists.insert(
            LOCKSTEP_MAPPING_WAIT.to_string(),
            ms(&[&[0; 90][..], &[30; 10]].concat()),
        );
        let mut t = Map::new();
        add_tracking_times(&mut t, &hists);
        let p99 = |k: &str| t[k]["p99"].as_f64().unwrap();
        assert!((p99("time_ms") - 10.0).abs() < 1.0, "{t:?}");
        assert!(
            (p99("lockstep_mapping_wait_ms") - 30.0).abs() < 2.0,
            "{t:?}"
        );
        assert_eq!(t["lockstep_mapping_wait_ms"]["count"], 100);
        hists.remove(LOCKSTEP_MAPPING_WAIT);
        let mut realtime_run = Map::new();
        add_tracking_times(&mut realtime_run, &hists);
        assert!(!realtime_run.contains_key("lockstep_mapping_wait_ms"));
        assert!(realtime_run.contains_key("time_ms"));
    }

    #[test]
    fn map_size_comes_from_the_slam_info() {
        let mut t = tracking_summary(None);
        let info = json!({"map_points_final": "5120", "local_map_points_p50": "1834", "x": "1"});
        add_map_size(&mut t, Some(&info));
        assert_eq!(t["map_points_final"], 5120);
        assert_eq!(t["local_map_points_p50"], 1834);
        assert!(t["map_points_fused"].is_null());
        let mut none = tracking_summary(None);
        add_map_size(&mut none, None);
        assert!(none["map_points_final"].is_null());
    }
}
