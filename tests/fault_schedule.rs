//! `sol run --faults`: a schedule of kills by frame number, in a lockstep RGB-D run (so the
//! frames at which faults land do not depend on machine load). Every fault is injected,
//! noticed, the service restarted, the run ends normally with a pose for every frame, and
//! `report.json` `faults` says when each was injected, detected and restarted; `sol report`
//! draws them on its fault timeline.

use sol_integration_tests as it;
use std::time::Duration;

#[test]
fn scheduled_kills_are_injected_detected_and_restarted() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg_path = it::write_config(
        tmp.path(),
        &["camera", "slam"],
        "[camera]\npublish_depth = true\n",
    );
    let run_id = it::test_run_id("faults");
    let mut run = it::SolRun::start(
        &cfg_path,
        &run_id,
        &[
            "--mode",
            "lockstep",
            "--max-frames",
            "160",
            "--faults",
            "kill:slam@frame:50, kill:camera@frame:100",
        ],
    );
    assert_eq!(
        run.wait(Duration::from_secs(180)),
        Some(0),
        "sol run ends normally"
    );
    let r = run.report();
    let faults = r["faults"].as_array().expect("faults section");
    assert_eq!(faults.len(), 2, "{r}");
    for (f, service) in faults.iter().zip(["slam", "camera"]) {
        assert_eq!(f["service"], service, "{f}");
        assert_eq!(f["action"], "kill", "{f}");
        assert!(f["injected_s"].as_f64().is_some(), "injected: {f}");
        assert!(f["camera_seq"].as_u64().is_some(), "{f}");
        // An exit is reaped on the supervisor's next turn (50 ms poll); the restart follows
        // the first backoff (100 ms). Generous bounds: only "never" is a failure here.
        let detected = f["detected_after_ms"].as_f64().expect("detected");
        let restarted = f["restarted_after_ms"].as_f64().expect("restarted");
        assert!(detected <= restarted, "{f}");
        assert!(restarted < 30_000.0, "{f}");
        assert_eq!(f["outcome"], "restarted", "{f}");
        assert_eq!(r["services"][service]["restarts"], 1, "{r}");
    }
    assert!(
        faults[0]["camera_seq"].as_u64().unwrap() >= 50,
        "frame trigger: {}",
        faults[0]
    );
    assert_eq!(
        r["tracking"]["new_maps"], 0,
        "the restarted SLAM relocalised: {r}"
    );
    it::assert_no_processes(&run_id);
    it::assert_no_shm(&run_id);

    // `sol report` on the real run folder: the trajectory against ground truth and both
    // faults on the timeline, with the frames the SLAM kill cost on the tracking lane.
    let page = std::process::Command::new(it::bin_dir().join("sol"))
        .arg("report")
        .arg(&run.out)
        .output()
        .expect("run sol report");
    assert!(page.status.success(), "{page:?}");
    let html = std::fs::read_to_string(run.out.join("report.html")).expect("report.html");
    for id in [
        "trajectory-top",
        "ate-over-time",
        "latency-stages",
        "fault-timeline",
    ] {
        assert!(
            html.contains(&format!(r#"id="{id}""#)),
            "chart {id} missing"
        );
    }
    for fault in [
        "kill:slam@frame:50: injected",
        "kill:camera@frame:100: injected",
    ] {
        assert!(html.contains(fault), "{fault} not on the timeline");
    }
}

#[test]
fn a_malformed_schedule_is_refused_before_anything_starts() {
    let out = std::process::Command::new(it::bin_dir().join("sol"))
        .args(["run", "--faults", "stall:slam@12s"])
        .output()
        .expect("run sol");
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("fault `stall:slam@12s`") && err.contains("+DURATION"),
        "{err}"
    );
}
