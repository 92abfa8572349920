//! The stall watchdog in whole runs (`sol run --faults … stall:…`), lockstep so the frame at
//! which a fault lands does not depend on machine load: a stall past `run.stall_restart_ms`
//! is detected within a second and the service restarted; a shorter one is detected and the
//! service resumes with its state; runs without faults — under a CPU hog, and learner-paced
//! with frames held back for whole learning steps on purpose — report no stall at all.

use sol_integration_tests as it;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A lockstep RGB-D run of camera + SLAM (`extra_run`: more `[run]` keys).
fn rgbd_run(tag: &str, extra_run: &str, args: &[&str]) -> (tempfile::TempDir, it::SolRun) {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = it::write_config(
        tmp.path(),
        &["camera", "slam"],
        &format!("{extra_run}\n[camera]\npublish_depth = true\n"),
    );
    let run_id = it::test_run_id(tag);
    let mut all = vec!["--mode", "lockstep"];
    all.extend_from_slice(args);
    let run = it::SolRun::start(&cfg, &run_id, &all);
    (tmp, run)
}

fn finish(run: &mut it::SolRun) -> serde_json::Value {
    assert_eq!(
        run.wait(Duration::from_secs(120)),
        Some(0),
        "sol run ends normally"
    );
    let r = run.report();
    it::assert_no_processes(&run.run_id);
    it::assert_no_shm(&run.run_id);
    r
}

#[test]
fn a_stall_past_the_restart_threshold_is_detected_within_a_second_and_restarted() {
    // Defaults: detected after 600 ms of silence, killed after 1200 ms.
    let (_tmp, mut run) = rgbd_run(
        "wd-long",
        "",
        &["--max-frames", "90", "--faults", "stall:slam@frame:30+6s"],
    );
    let r = finish(&mut run);
    let f = &r["faults"][0];
    let detected = f["detected_after_ms"].as_f64().expect("detected");
    let restarted = f["restarted_after_ms"].as_f64().expect("restarted");
    // 600 ms from the last heartbeat (≤ 200 ms before the SIGSTOP) + the 50 ms poll.
    assert!(detected <= 1_000.0, "stall visible within 1 s: {f}");
    // Killed at 1200 ms from the last heartbeat, restarted after the first backoff (100 ms):
    // long before the 6 s stall would have ended.
    assert!(restarted > detected && restarted < 3_000.0, "{f}");
    assert_eq!(f["outcome"], "restarted", "{f}");
    assert_eq!(f["resumed_after_ms"], serde_json::Value::Null, "{f}");
    assert_eq!(r["services"]["slam"]["restarts"], 1, "{r}");
    let w = &r["watchdog"];
    assert_eq!(w["detections"], 1, "only the stall: {w}");
    assert_eq!(w["restarts"], 1, "{w}");
    let e = &w["events"][0];
    assert_eq!(
        (&e["service"], &e["kind"], &e["outcome"]),
        (&"slam".into(), &"silent".into(), &"restarted".into()),
        "{e}"
    );
    // Every frame still got its pose (the camera re-published the one the stall held).
    assert_eq!(r["tracking"]["frames_without_pose"], 0, "{r}");
}

#[test]
fn a_stall_shorter_than_the_restart_threshold_is_reported_and_resumes() {
    // 1.5 s stall between detection (600 ms) and restart (3 s), margins of ~1 s both sides;
    // a later kill of the same service is that kill's restart, not the stall's.
    let (_tmp, mut run) = rgbd_run(
        "wd-short",
        "stall_detect_ms = 600\nstall_restart_ms = 3000",
        &[
            "--max-frames",
            "90",
            "--faults",
            "stall:slam@frame:30+1500ms, kill:slam@frame:60",
        ],
    );
    let r = finish(&mut run);
    assert_eq!(r["faults"][1]["outcome"], "restarted", "{}", r["faults"]);
    let f = &r["faults"][0];
    let detected = f["detected_after_ms"].as_f64().expect("detected");
    let resumed = f["resumed_after_ms"].as_f64().expect("resumed");
    assert!(detected <= 1_000.0 && detected < resumed, "{f}");
    assert_eq!(f["outcome"], "detected, resumed without restart", "{f}");
    assert_eq!(f["restarted_after_ms"], serde_json::Value::Null, "{f}");
    assert_eq!(r["services"]["slam"]["restarts"], 1, "the kill's only: {r}");
    let w = &r["watchdog"];
    assert_eq!(w["detections"], 1, "{w}");
    assert_eq!(w["restarts"], 0, "{w}");
    let e = &w["events"][0];
    assert_eq!(e["outcome"], "resumed", "{e}");
    assert!(e["lasted_ms"].as_f64().unwrap() >= 1_400.0, "{e}");
}

/// Busy threads in this process until dropped.
struct CpuHog(Arc<AtomicBool>, Vec<std::thread::JoinHandle<u64>>);

impl CpuHog {
    fn start(threads: usize) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let handles = (0..threads)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                    x
                })
            })
            .collect();
        Self(stop, handles)
    }
}

impl Drop for CpuHog {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
        for h in self.1.drain(..) {
            let _ = h.join();
        }
    }
}

#[test]
fn a_run_without_faults_under_a_cpu_hog_reports_no_stall() {
    // As many spinning threads as the machine has cores, for the whole run.
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let _hog = CpuHog::start(cores);
    let (_tmp, mut run) = rgbd_run("wd-hog", "", &["--max-frames", "150"]);
    let r = finish(&mut run);
    let w = &r["watchdog"];
    assert_eq!(w["detections"], 0, "{w}");
    for s in ["camera", "slam"] {
        assert_eq!(r["services"][s]["restarts"], 0, "{r}");
        let silence = w["services"][s]["max_silence_ms"].as_f64().unwrap();
        assert!(silence > 0.0 && silence < 600.0, "{w}");
    }
}

#[test]
fn learner_paced_frames_held_back_for_learning_are_not_stalls() {
    // The depth service holds every keyframe's frame until its learning steps are done (whole
    // seconds on 2 cores); a stricter watchdog than the default still sees no stall. Batches
    // of one pair, no gate and no hold-out, so learning starts at the second keyframe. 12
    // steps per keyframe, 4x the hold of 3: those held a frame only 690 ms on an idle 2-core
    // machine once the learning step got cheaper, and the test failed there. The hold has to
    // outlast stall_restart_ms for its "no stall" to mean anything. Detection at 700 ms (not
    // 400): at load 9-11 (three builds beside the test) the SLAM's loop paused 404-417 ms
    // without a runnable thread in 3 of 6 runs, with this session's and with the previous
    // binary, well before any learning hold; what the test is about is the holds.
    let tmp = tempfile::tempdir().unwrap();
    let cfg = it::write_config(
        tmp.path(),
        &["camera", "depth", "slam"],
        "stall_detect_ms = 700\nstall_restart_ms = 800\n\
         [ipc]\nlockstep_resend_ms = 150000\n[slam]\nlockstep_depth_timeout_ms = 150000\n\
         [adapt]\nlockstep_wait_for_learning = true\nsteps_per_keyframe = 12\n\
         [adapt.gate]\nenabled = false\n[adapt.guard]\nenabled = false\n\
         [adapt.optim]\nbatch_size = 1\n",
    );
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("adapt = false", "adapt = true");
    std::fs::write(&cfg, text).unwrap();
    let run_id = it::test_run_id("wd-paced");
    let mut run = it::SolRun::start(&cfg, &run_id, &["--mode", "lockstep", "--max-frames", "40"]);
    let r = finish(&mut run);
    assert!(
        r["learning"]["loss_reports"].as_u64().unwrap() >= 3,
        "learning steps ran: {}",
        r["learning"]
    );
    let held = r["realtime"]["glass_to_pose_ms"]["max"].as_f64().unwrap();
    assert!(
        held > 800.0,
        "a frame was held past the restart threshold: {held} ms"
    );
    let w = &r["watchdog"];
    assert_eq!(w["detections"], 0, "{w}");
    for s in ["camera", "depth", "slam"] {
        assert_eq!(r["services"][s]["restarts"], 0, "{r}");
    }
}
