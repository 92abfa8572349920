//! `kill -9` of the depth service while it learns (7-Scenes, realtime, full system): the
//! supervisor restarts it, the restarted service reloads the refiners it checkpointed and its
//! learning continues from the checkpointed step (not from step 1), so what was learned
//! survives the crash.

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

#[test]
fn killed_depth_service_keeps_what_it_learned() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let cfg_path = tmp.path().join("config.toml");
    std::fs::write(
        &cfg_path,
        format!(
            "[run]\nshared_dir = {:?}\ndataset = \"data/7scenes-redkitchen\"\nout_dir = {:?}\n\
             services = [\"camera\", \"depth\", \"slam\"]\nadapt = true\n",
            it::shared_dir().display().to_string(),
            out.display().to_string(),
        ),
    )
    .unwrap();
    let run_id = it::test_run_id("depth");
    let mut run = it::SolRun::start(&cfg_path, &run_id, &["--max-frames", "1000"]);

    // Kill once the first periodic checkpoint (step 10) is on disk.
    let t0 = Instant::now();
    let mut saved = None;
    while t0.elapsed() < Duration::from_secs(40) {
        if let Some(s) = checkpoint_step(&out) {
            saved = Some(s);
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let saved = saved.expect("no refiner checkpoint within 40 s");
    assert!(saved >= 10, "first checkpoint at step {saved}");
    let pid = it::service_pid(&run_id, "depth").expect("depth service running");
    it::kill9(pid);

    let code = run.wait(Duration::from_secs(60));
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
