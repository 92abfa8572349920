//! `kill -9` of the depth service while it learns (7-Scenes, full system): the supervisor
//! restarts it, the restarted service reloads the refiners it checkpointed and its learning
//! continues from the checkpointed step (not from step 1), so what was learned survives the
//! crash.
//!
//! The run is learner-paced lockstep (`adapt.lockstep_wait_for_learning`): frames advance only
//! as fast as the learner, so the first checkpoint (step 10) arrives after the same frames on
//! an idle and on a loaded machine. A realtime run reaches step 10 only when the machine has
//! spare CPU (on 2 busy cores it did not within 40 s), which made this test depend on load.

use sol_integration_tests as it;
use std::time::{Duration, Instant};

/// Learning step of the newest refiner checkpoint (`state/depth.json`), if any.
fn checkpoint_step(out: &std::path::Path) -> Option<u64> {
    let text = std::fs::read_to_string(out.join("state/depth.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["step"].as_u64()
}

/// The step column of `loss.csv`, in file order.
fn loss_steps(out: &std::path::Path) -> Vec<u64> {
    std::fs::read_to_string(out.join("loss.csv"))
        .unwrap_or_default()
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next()?.parse().ok())
        .collect()
}

/// Frames of the run. Learning starts at the keyframe of frame 61 and the first checkpoint
/// (step 12) follows the keyframe of frame 108. The restarted learner's sample buffer and frame
/// buffer start empty (only the refiners and the step count are checkpointed): a pair counts
/// only once both its frames came after the restart, and it steps once it holds a batch of 4.
/// With keyframes every 10–12 frames that is about frame 160, so 165 frames left no margin
/// (the guard's session-17 default moved the keyframes: 0 steps after the restart); 220 give
/// three keyframes of steps (12 steps, ~23 s). The restarted regression guard would first
/// hold out two pairs of its own (`adapt.guard.hold_out_when_short`), which needs ~6
/// keyframes more; the test turns that off (it is about the checkpoint, not the guard, whose
/// hold-outs `shared/adapt` tests).
const MAX_FRAMES: &str = "220";
/// Longest wait for a step of the run; only a hung run reaches it.
const HANG_CAP_S: u64 = 300;

#[test]
fn killed_depth_service_keeps_what_it_learned() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let cfg_path = tmp.path().join("config.toml");
    std::fs::write(
        &cfg_path,
        format!(
            "[run]\nshared_dir = {:?}\ndataset = \"data/7scenes-redkitchen\"\nout_dir = {:?}\n\
             services = [\"camera\", \"depth\", \"slam\"]\nadapt = true\n\
             [adapt]\nlockstep_wait_for_learning = true\n\
             [adapt.guard]\nhold_out_when_short = false\n",
            it::shared_dir().display().to_string(),
            out.display().to_string(),
        ),
    )
    .unwrap();
    let run_id = it::test_run_id("depth");
    let mut run = it::SolRun::start(
        &cfg_path,
        &run_id,
        &["--mode", "lockstep", "--max-frames", MAX_FRAMES],
    );

    // Kill once the first periodic checkpoint (step 10) is on disk. The run cannot end before
    // it (learner-paced), so the cap below only guards against a hung run.
    let t0 = Instant::now();
    let mut saved = None;
    while t0.elapsed() < Duration::from_secs(HANG_CAP_S) {
        if let Some(s) = checkpoint_step(&out) {
            saved = Some(s);
            break;
        }
        if let Ok(Some(status)) = run.child.try_wait() {
            panic!(
                "the run ended ({status}) before the first refiner checkpoint: {}",
                run.report()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let saved = saved.expect("no refiner checkpoint: the learner-paced run hung");
    assert!(saved >= 10, "first checkpoint at step {saved}");
    let pid = it::service_pid(&run_id, "depth").expect("depth service running");
    it::kill9(pid);

    let code = run.wait(Duration::from_secs(HANG_CAP_S));
    assert_eq!(code, Some(0), "sol run should end normally");
    let report = run.report();
    assert_eq!(report["services"]["depth"]["restarts"], 1, "{report}");

    // The restarted learner numbers its steps after the checkpoint: the step column drops
    // back once (steps taken after the checkpoint but before the kill are redone) to
    // `saved + 1`, never to 1.
    let steps = loss_steps(&out);
    let back = steps
        .windows(2)
        .position(|w| w[1] <= w[0])
        .map(|i| steps[i + 1]);
    let after: Vec<u64> = match back {
        Some(first) => {
            assert_eq!(
                first,
                saved + 1,
                "after the restart learning resumed at step {first}, checkpoint held {saved} (steps {steps:?})"
            );
            steps[steps.iter().rposition(|&s| s == first).unwrap()..].to_vec()
        }
        // The kill landed right after the checkpoint: the steps simply continue.
        None => steps.iter().copied().filter(|&s| s > saved).collect(),
    };
    eprintln!(
        "checkpoint at step {saved}; {} steps after the restart, last {:?}",
        after.len(),
        steps.last()
    );
    assert!(
        after.len() >= 2 && after.windows(2).all(|w| w[1] == w[0] + 1),
        "learning continued after the restart with consecutive steps: {after:?}"
    );
    assert!(
        checkpoint_step(&out).unwrap() >= saved,
        "the final checkpoint is not older than the one before the kill"
    );

    it::assert_no_processes(&run_id);
    it::assert_no_shm(&run_id);
}
