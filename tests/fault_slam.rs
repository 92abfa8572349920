//! `kill -9` of the SLAM service mid-run (RGB-D mode, lockstep): the supervisor restarts it,
//! every trajectory line written before the kill is still there, unchanged, and the restarted
//! service reloads the saved map and relocalises against it, so the trajectory continues in
//! the same world frame and the whole of it fits the ground truth with one alignment.
//!
//! Lockstep, so the test does not depend on machine load: in realtime a busy machine drops
//! frames, and on 2 loaded cores the SLAM did not write 100 poses of 200 frames in 30 s.

use sol_integration_tests as it;
use std::time::{Duration, Instant};

/// One TUM trajectory line: time, position, quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy)]
struct Pose {
    t: f64,
    p: [f64; 3],
    q: [f64; 4],
}

fn parse_tum(text: &str) -> Vec<Pose> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|x| x.parse().expect("number in trajectory"))
                .collect();
            assert_eq!(v.len(), 8, "TUM line with 8 fields: {l:?}");
            Pose {
                t: v[0],
                p: [v[1], v[2], v[3]],
                q: [v[4], v[5], v[6], v[7]],
            }
        })
        .collect()
}

/// Complete lines of a file that may be mid-write.
fn complete_lines(text: &str) -> &str {
    match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    }
}

/// Angle in degrees between two unit quaternions.
fn angle_deg(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let dot = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]).abs();
    2.0 * dot.min(1.0).acos().to_degrees()
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// ATE (SE(3)-aligned RMSE, metres) of a TUM trajectory against the 7-Scenes ground truth,
/// through `sol eval traj`.
fn ate_se3(est: &std::path::Path) -> f64 {
    let eval = std::process::Command::new(it::bin_dir().join("sol"))
        .args([
            "eval", "traj", "--format", "tum", "--align", "se3", "--json", "--gt",
        ])
        .arg(it::shared_dir().join("data/7scenes-redkitchen/groundtruth.txt"))
        .arg("--est")
        .arg(est)
        .output()
        .expect("run sol eval traj");
    assert!(eval.status.success(), "sol eval traj failed: {eval:?}");
    let eval: serde_json::Value = serde_json::from_slice(&eval.stdout).expect("eval JSON");
    eval["ate_rmse_m"].as_f64().expect("ate_rmse_m")
}

/// Longest wait for a step of the run; only a hung run reaches it.
const HANG_CAP_S: u64 = 180;

#[test]
fn killed_slam_keeps_its_trajectory_and_continues_from_its_last_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg_path = it::write_config(
        tmp.path(),
        &["camera", "slam"],
        "[camera]\npublish_depth = true\n",
    );
    let run_id = it::test_run_id("slam");
    let max_frames = 200u64;
    let mut run = it::SolRun::start(
        &cfg_path,
        &run_id,
        &[
            "--mode",
            "lockstep",
            "--max-frames",
            &max_frames.to_string(),
        ],
    );
    let traj = run.out.join("trajectory.tum");

    // Kill once ~100 poses are written: the camera is then ~0.5 m and ~17° away from the
    // first frame, so a restart from the origin would be plain to see.
    let mut before = String::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(HANG_CAP_S) {
        let text = std::fs::read_to_string(&traj).unwrap_or_default();
        if parse_tum(complete_lines(&text)).len() >= 100 {
            before = complete_lines(&text).to_string();
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(!before.is_empty(), "the SLAM never wrote 100 poses");
    let pid = it::service_pid(&run_id, "slam").expect("slam running");
    it::kill9(pid);
    // What the killed instance wrote (its restart comes 100 ms later at the earliest).
    std::thread::sleep(Duration::from_millis(20));
    let at_kill = parse_tum(complete_lines(
        &std::fs::read_to_string(&traj).unwrap_or_default(),
    ))
    .len();

    let code = run.wait(Duration::from_secs(HANG_CAP_S));
    assert_eq!(code, Some(0), "sol run should end normally");
    let report = run.report();
    assert_eq!(report["services"]["slam"]["restarts"], 1, "{report}");

    let after_text = std::fs::read_to_string(&traj).expect("trajectory after the run");
    // Nothing written before the kill is lost or rewritten (the kill may have landed after
    // a few more lines were flushed: those come after the prefix).
    assert!(
        after_text.starts_with(before.as_str()),
        "the trajectory written before the kill is not a prefix of the final trajectory"
    );
    let poses = parse_tum(&after_text);
    let n_before = parse_tum(&before).len();
    assert!(
        poses.len() >= n_before + 30,
        "the restarted SLAM wrote only {} poses after the {n_before} before the kill",
        poses.len() - n_before
    );
    assert!(
        poses.windows(2).all(|w| w[1].t > w[0].t),
        "timestamps strictly increase (no frame written twice after the restart)"
    );

    // The restart: the last pose of the killed instance and the first of the new one. In
    // lockstep no frame is skipped, so the camera moved one frame between the two.
    let gap_at = at_kill - 1;
    let (last, next) = (poses[gap_at], poses[gap_at + 1]);
    let first = poses[0];
    let jump = dist(&last.p, &next.p);
    let turn = angle_deg(&last.q, &next.q);
    let from_origin = dist(&last.p, &first.p);
    eprintln!(
        "restart after pose {gap_at}: gap {:.2} s, jump {jump:.3} m / {turn:.1}°, camera {from_origin:.3} m from the first pose",
        next.t - last.t
    );
    assert!(
        from_origin > 0.2,
        "test premise: the camera moved {from_origin:.3} m before the kill"
    );
    assert!(
        jump < 0.5 * from_origin && turn < 8.0,
        "after the restart the trajectory jumps {jump:.3} m / {turn:.1}° (camera was \
         {from_origin:.3} m from the first pose): it did not continue from its last pose"
    );

    // The restarted SLAM reloaded the map its predecessor saved (`slam.map_save_every_keyframes`)
    // and relocalised against it: the trajectory continues in the same world frame, so the
    // whole run fits the ground truth with one alignment. (In lockstep the camera moves one
    // frame during the restart, so a new map at the last pose costs little here — measured
    // 2.77 cm whole-run without the saved map, 2.38 cm with it; in realtime frames are missed
    // while the service restarts, and that offset was 6–12 cm. The counters are what this
    // test pins down.)
    let whole = ate_se3(&traj);
    eprintln!("whole-run ATE(SE3) {:.2} cm", whole * 100.0);
    let counters = &report["services"]["slam"]["counters"];
    let restored = counters["map_restored_keyframes"].as_u64().unwrap_or(0);
    assert!(restored >= 3, "no saved map restored: {counters}");
    assert_eq!(
        counters["new_maps"].as_u64().unwrap_or(0),
        0,
        "the restarted instance started a new map instead of using the saved one: {counters}"
    );
    assert!(
        counters["relocalisations"].as_u64().unwrap_or(0) >= 1,
        "the restarted instance did not relocalise against the saved map: {counters}"
    );
    assert!(
        whole < 0.05,
        "whole-run ATE(SE3) {whole:.3} m across the restart"
    );

    // Each side scored alone is as good too.
    let lines: Vec<&str> = after_text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .collect();
    for (name, part) in [
        ("before", &lines[..=gap_at]),
        ("after", &lines[gap_at + 1..]),
    ] {
        let path = tmp.path().join(format!("{name}.tum"));
        std::fs::write(&path, part.join("\n") + "\n").unwrap();
        let ate = ate_se3(&path);
        eprintln!(
            "ATE(SE3) {name} the restart: {:.2} cm over {} poses",
            ate * 100.0,
            part.len()
        );
        // A fault test, not an accuracy test.
        assert!(ate < 0.08, "ATE(SE3) {name} the restart {ate:.3} m");
    }

    it::assert_no_processes(&run_id);
    it::assert_no_shm(&run_id);
}
