//! The CPU budget is applied and reported: in a realtime run with learning, the learner thread
//! of the depth service runs at `SCHED_IDLE` (or nice 19 where that is refused), the depth
//! service runs below the SLAM (higher nice), the SLAM on the CPU its affinity names, and
//! `report.json` states the budget and the realtime figures (CPU time, deadline misses, skips,
//! glass-to-pose, tracking time). No assertion depends on the machine's speed: only on what was
//! applied and that it was counted.

use sol_integration_tests as it;
use sol_runtime::procfs;
use std::time::{Duration, Instant};

const FRAMES: u64 = 60;

/// The learner thread of depth process `pid`, once it exists (`None` after `timeout`).
fn learner_thread(pid: i32, timeout: Duration) -> Option<procfs::TaskStat> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if let Some((_, st)) = procfs::tasks(pid)
            .into_iter()
            .find(|(_, s)| s.comm == "sol-adapt")
        {
            return Some(st);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

#[test]
fn learner_is_idle_class_and_the_report_states_the_budget() {
    let tmp = tempfile::tempdir().unwrap();
    // Pin the SLAM to the first CPU this test may use (always allowed).
    let cpu = sol_runtime::sched::affinity(0).unwrap()[0];
    let cfg = it::write_config(
        tmp.path(),
        &["camera", "depth", "slam"],
        &format!("[budget.affinity]\nslam = [{cpu}]\n"),
    );
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("adapt = false", "adapt = true");
    std::fs::write(&cfg, text).unwrap();
    let run_id = it::test_run_id("budget");
    let frames = FRAMES.to_string();
    let mut run = it::SolRun::start(&cfg, &run_id, &["--max-frames", &frames]);

    let t0 = Instant::now();
    let depth = loop {
        if let Some(p) = it::service_pid(&run_id, "depth") {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "no depth service");
        std::thread::sleep(Duration::from_millis(20));
    };
    let learner = learner_thread(depth, Duration::from_secs(120)).expect("learner thread");
    assert!(
        learner.policy == procfs::SCHED_IDLE_POLICY || learner.nice == 19,
        "learner neither SCHED_IDLE nor nice 19: {learner:?}"
    );
    let own = procfs::read_process(std::process::id() as i32)
        .unwrap()
        .nice;
    let depth_nice = procfs::read_process(depth).map(|s| s.nice);
    assert_eq!(
        depth_nice,
        Some((own + 5).min(19)),
        "depth nice = own + budget.nice.depth"
    );
    if let Some(slam) = it::service_pid(&run_id, "slam") {
        assert_eq!(procfs::read_process(slam).map(|s| s.nice), Some(own));
        assert_eq!(sol_runtime::sched::affinity(slam).unwrap(), vec![cpu]);
    }

    // 0, or 3 when a slow machine got no depth in time to initialise a map: both end the
    // stream normally and write the report (which pose count a run reaches depends on load).
    let code = run.wait(Duration::from_secs(300));
    assert!(matches!(code, Some(0) | Some(3)), "exit {code:?}");
    let r = run.report();
    let b = &r["budget"];
    assert!(b["cores"].as_u64().unwrap() >= 1, "{b}");
    assert_eq!(b["services"]["slam"]["threads"]["tracking"], 1, "{b}");
    assert_eq!(b["services"]["depth"]["nice_declared"], 5, "{b}");
    assert_eq!(
        b["services"]["slam"]["affinity_applied"],
        serde_json::json!([cpu]),
        "{b}"
    );
    let warnings = b["warnings"].as_array().unwrap();
    assert!(
        !warnings
            .iter()
            .any(|w| w.as_str().unwrap_or("").contains("affinity")),
        "{b}"
    );
    let learner = &b["services"]["depth"]["learner"];
    assert_eq!(learner["class_declared"], "idle", "{b}");
    let policy = learner["policy_applied"].as_str().unwrap_or("");
    assert!(
        policy == "SCHED_IDLE" || learner["nice_applied"] == 19,
        "{b}"
    );
    let rt = &r["realtime"];
    assert_eq!(rt["frames_published"], FRAMES, "{rt}");
    let within = rt["deadline"]["frames_within"].as_u64().unwrap();
    assert_eq!(
        rt["deadline"]["misses"].as_u64().unwrap(),
        FRAMES - within.min(FRAMES)
    );
    assert!(
        rt["deadline"]["frame_period_ms"].as_f64().unwrap() > 0.0,
        "{rt}"
    );
    let tracked = r["tracking"]["frames_tracked"].as_u64().unwrap();
    assert_eq!(
        rt["glass_to_pose_ms"]["count"].as_u64(),
        Some(tracked),
        "{rt}"
    );
    assert_eq!(
        r["tracking"]["time_ms"]["count"].as_u64(),
        Some(tracked),
        "{r}"
    );
    // Realtime: the tracker does not wait for local mapping, so there is no such summary.
    assert!(r["tracking"]["lockstep_mapping_wait_ms"].is_null(), "{r}");
    // Every frame's time is split into the tracker's stages; extraction always runs.
    for stage in ["extract", "prepare", "pose", "keyframe"] {
        assert_eq!(
            r["tracking"]["stage_ms"][stage]["count"].as_u64(),
            Some(tracked),
            "{stage}: {r}"
        );
    }
    assert!(
        r["tracking"]["stage_ms"]["extract"]["p50"]
            .as_f64()
            .unwrap()
            > 0.0,
        "{r}"
    );
    assert!(rt["cpu_s"]["slam"].as_f64().unwrap() > 0.0, "{rt}");
    assert!(rt["cpu_s"]["depth"].as_f64().unwrap() > 0.0, "{rt}");
    let frames = &rt["skipped"]["camera/frames"];
    assert_eq!(frames["published"], FRAMES, "{rt}");
    let slam = &frames["consumers"]["slam"];
    assert_eq!(
        slam["received"].as_u64().unwrap() + slam["skipped"].as_u64().unwrap(),
        FRAMES,
        "{rt}"
    );
    assert!(rt["learning"]["steps"].as_u64().is_some(), "{rt}");
}
