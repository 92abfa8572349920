//! Depth where it is needed: in a realtime run with predicted depth, every keyframe the SLAM
//! makes comes from a frame the depth service inferred, because the SLAM asked for it
//! (`slam/depth_requests`) and the keyframe waited for its own depth map.
//!
//! Free of timing luck: `slam.keyframe_depth_wait_frames` is larger than the run, so a
//! keyframe candidate waits for its depth however slow the machine is, and the assertions are
//! on counts that hold at any speed (how many keyframes there are depends on load, that every
//! one has depth does not).

use sol_integration_tests as it;
use std::time::Duration;

const FRAMES: u64 = 200;

/// A realtime run of camera, depth and SLAM whose keyframe candidates wait for their depth
/// however long it takes (`slam.keyframe_depth_wait_frames` larger than the run), with `args`;
/// returns the finished run (exit 0, no process left).
fn demand_run(tmp: &std::path::Path, name: &str, args: &[&str]) -> it::SolRun {
    let cfg = it::write_config(
        tmp,
        &["camera", "depth", "slam"],
        "[slam]\nkeyframe_depth_wait_frames = 100000\n",
    );
    let run_id = it::test_run_id(name);
    let mut run = it::SolRun::start(&cfg, &run_id, args);
    let code = run.wait(Duration::from_secs(300));
    assert_eq!(code, Some(0), "sol run exit");
    it::assert_no_processes(&run_id);
    run
}

#[test]
fn every_keyframe_of_a_realtime_run_has_its_own_depth() {
    let tmp = tempfile::tempdir().unwrap();
    let frames = FRAMES.to_string();
    let run = demand_run(tmp.path(), "demand", &["--max-frames", &frames]);
    let r = run.report();
    assert_eq!(r["mode"], "realtime", "{r}");
    let d = &r["depth_demand"];
    let n = |k: &str| d[k].as_u64().unwrap_or_else(|| panic!("{k} missing: {d}"));
    let keyframes = n("keyframes");
    assert!(keyframes >= 1, "no keyframe at all: {r}");
    // The SLAM side: each keyframe was made from its own frame's depth map.
    assert_eq!(n("keyframes_with_depth"), keyframes, "{d}");
    assert_eq!(n("keyframes_without_depth"), 0, "{d}");
    assert_eq!(n("keyframe_requests_expired"), 0, "{d}");
    assert!(n("requests_keyframe") >= 1, "{d}");
    // The depth service side: it inferred every keyframe it was told about ...
    assert_eq!(n("keyframes_depth_missing"), 0, "{d}");
    assert!(n("keyframes_depth_inferred") >= 1, "{d}");
    // ... because it served the requests (or had inferred the frame already).
    assert!(n("requests_received") <= n("requests_sent"), "{d}");
    assert!(
        n("requests_served") + n("requests_already_inferred") + n("requests_dropped")
            <= n("requests_received"),
        "{d}"
    );
    assert!(n("requests_served") >= 1, "{d}");
    assert_eq!(n("requests_dropped"), 0, "{d}");
    // The map starts from the first frame, with that frame's own depth: it was held until
    // its depth came (not tracked without depth and so left without a pose).
    let t = &r["tracking"];
    assert!(t["frames_held_for_depth"].as_u64().unwrap() >= 1, "{t}");
    assert_eq!(t["frames_held_given_up"], 0, "{t}");
    // The first frame the SLAM received (the first line of its frame log: under load a
    // realtime camera may have replaced frame 0 by a newer one before the SLAM took it, which
    // is a skip, counted in `realtime`) was held for its depth and got a pose.
    let log = std::fs::read_to_string(run.out.join("frames.csv")).unwrap();
    let first = log.lines().nth(1).expect("frames.csv has no frame");
    let mut cols = first.split(',');
    let (_seq, time, state) = (cols.next(), cols.next().unwrap(), cols.next().unwrap());
    assert_eq!(state, "ok", "first frame the SLAM tracked: {first}");
    let first_frame: f64 = time.parse().unwrap();
    let tum = std::fs::read_to_string(run.out.join("trajectory.tum")).unwrap();
    let first_pose: f64 = tum
        .lines()
        .find(|l| !l.starts_with('#'))
        .and_then(|l| l.split_whitespace().next())
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (first_pose - first_frame).abs() < 1e-4,
        "first pose at {first_pose}, first frame the SLAM received at {first_frame}"
    );
    // Frames nobody asked for are inferred with spare time only: at most every
    // `depth.spare_every_frames` (6) frames, so never more than a sixth of them plus one.
    assert!(n("frames_spare_inferred") <= FRAMES / 6 + 1, "{d}");
}

/// At a low frame rate (`--stride 10`: 3 Hz, 333 ms between frames) a keyframe candidate's
/// depth comes long before the next frame, and the keyframe is made then, between frames,
/// so local mapping has it before the next keyframe decision (ORB-SLAM's "local mapping
/// idle" condition; in lockstep it always holds). Made only at the next frame, every other
/// candidate at 10 Hz and below found mapping busy, and tracking was lost at KITTI-07's first
/// turn at `--stride 3`. The depth service must answer within a frame period for one of the
/// run's candidates: 333 ms, against ~40 ms on an idle 2-core machine.
#[test]
fn a_keyframe_is_made_as_soon_as_its_depth_comes_not_at_the_next_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let args = ["--max-frames", "24", "--stride", "10"];
    let r = demand_run(tmp.path(), "demand-between", &args).report();
    let d = &r["depth_demand"];
    let n = |k: &str| d[k].as_u64().unwrap_or_else(|| panic!("{k} missing: {d}"));
    // The first keyframe starts the map (from a held frame); the others were candidates.
    assert!(n("keyframes") >= 3, "{d}");
    assert_eq!(n("keyframes_with_depth"), n("keyframes"), "{d}");
    let slam = &r["services"]["slam"]["counters"];
    let between = slam["keyframes_completed_between_frames"]
        .as_u64()
        .unwrap_or(0);
    assert!(between >= 1, "no keyframe made between frames: {slam}");
}
