//! No orphan process and no shared memory after `sol run` ends normally, after SIGINT
//! (Ctrl-C), and after the supervisor itself crashes (SIGKILL).

use sol_integration_tests as it;
use std::time::Duration;

fn wait_for_camera(run_id: &str) {
    let t0 = std::time::Instant::now();
    while it::service_pid(run_id, "camera").is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "camera never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(700));
}

#[test]
fn normal_end_leaves_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = it::write_config(tmp.path(), &["camera"], "");
    let run_id = it::test_run_id("end");
    let mut run = it::SolRun::start(&cfg, &run_id, &["--max-frames", "20"]);
    assert_eq!(run.wait(Duration::from_secs(20)), Some(0));
    let report = run.report();
    assert_eq!(report["exit"]["reason"], "end_of_stream");
    assert_eq!(report["frames"]["published"], 20);
    it::assert_no_processes(&run_id);
    it::assert_no_shm(&run_id);
}

#[test]
fn sigint_stops_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = it::write_config(tmp.path(), &["camera"], "");
    let run_id = it::test_run_id("int");
    let mut run = it::SolRun::start(&cfg, &run_id, &[]);
    wait_for_camera(&run_id);
    run.signal(libc::SIGINT);
    assert_eq!(
        run.wait(Duration::from_secs(10)),
        Some(130),
        "exit code 128+SIGINT"
    );
    assert_eq!(run.report()["exit"]["reason"], "signal");
    it::assert_no_processes(&run_id);
    it::assert_no_shm(&run_id);
}

#[test]
fn sigterm_stops_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = it::write_config(tmp.path(), &["camera"], "");
    let run_id = it::test_run_id("term");
    let mut run = it::SolRun::start(&cfg, &run_id, &[]);
    wait_for_camera(&run_id);
    run.signal(libc::SIGTERM);
    assert_eq!(run.wait(Duration::from_secs(10)), Some(143));
    it::assert_no_processes(&run_id);
    it::assert_no_shm(&run_id);
}

#[test]
fn supervisor_crash_leaves_no_orphans_and_its_shm_is_reclaimed() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = it::write_config(tmp.path(), &["camera"], "");
    let run_id = it::test_run_id("crash");
    let mut run = it::SolRun::start(&cfg, &run_id, &[]);
    wait_for_camera(&run_id);
    run.signal(libc::SIGKILL);
    assert!(run.wait(Duration::from_secs(5)).is_some());
    // Children die with their supervisor (PR_SET_PDEATHSIG).
    it::assert_no_processes(&run_id);
    // The crashed run's segments are reclaimed by the stale-run cleanup every `sol run`
    // performs at start (here called directly, without the age guard).
    let cleaned = sol_ipc::cleanup::remove_stale_runs(Duration::ZERO);
    assert!(cleaned.contains(&run_id), "{cleaned:?}");
    it::assert_no_shm(&run_id);
}
