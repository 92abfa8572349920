//! `kill -9` of the camera: the supervisor restarts it and the sequence continues from the
//! next frame (not from zero); the run ends normally with no orphan process or shared memory.

use sol_integration_tests as it;
use sol_ipc::{topics, IpcNode};
use sol_messages::FrameHeader;
use std::time::{Duration, Instant};

#[test]
fn killed_camera_is_restarted_and_resumes_after_its_last_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg_path = it::write_config(tmp.path(), &["camera"], "");
    let cfg = sol_config::SolConfig::load(&cfg_path).unwrap();
    let run_id = it::test_run_id("cam");
    let node = IpcNode::new(&run_id, "test-probe").unwrap();
    let mut frames = node
        .subscriber::<FrameHeader, u8>(topics::FRAMES, &sol_runtime::options::data(&cfg))
        .unwrap();
    let max_frames = 90u64;
    let mut run = it::SolRun::start(
        &cfg_path,
        &run_id,
        &["--max-frames", &max_frames.to_string()],
    );

    let mut seen: Vec<(u64, u64)> = Vec::new(); // (origin, seq)
    let mut killed = false;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(25) {
        if let Some(f) = frames.recv_timeout(Duration::from_millis(100)).unwrap() {
            seen.push((f.header().origin, f.header().seq));
            if !killed && f.header().seq >= 30 {
                let pid = it::service_pid(&run_id, "camera").expect("camera running");
                it::kill9(pid);
                killed = true;
            }
            if f.header().seq + 1 >= max_frames {
                break;
            }
        }
    }
    assert!(
        killed,
        "camera never reached frame 30 (seen {} frames)",
        seen.len()
    );
    let code = run.wait(Duration::from_secs(15));
    assert_eq!(code, Some(0), "sol run should end normally");

    let first_origin = seen[0].0;
    let split = seen
        .iter()
        .position(|(o, _)| *o != first_origin)
        .expect("frames from a restarted camera (new origin)");
    let last_before = seen[split - 1].1;
    let first_after = seen[split].1;
    assert!(
        first_after + 1 >= last_before && first_after <= last_before + 3,
        "restarted camera resumed at {first_after}, last frame before the kill {last_before}"
    );
    assert!(
        seen[split..].windows(2).all(|w| w[1].1 > w[0].1),
        "sequence increases after restart"
    );
    assert_eq!(seen.last().unwrap().1, max_frames - 1);

    let report = run.report();
    assert_eq!(report["exit"]["reason"], "end_of_stream", "{report}");
    assert_eq!(report["services"]["camera"]["restarts"], 1, "{report}");
    let published = report["frames"]["published"].as_u64().unwrap();
    // A SIGKILLed instance's counters are the ones of its last stats write (every second),
    // so up to ~30 frames may be missing from the count; a restart from zero would add ~30.
    assert!(
        (max_frames - 31..=max_frames + 2).contains(&published),
        "frames published over both instances: {published} (a restart from zero would give ~{})",
        max_frames + 30
    );
    drop(frames);
    drop(node);
    it::assert_no_processes(&run_id);
    sol_ipc::cleanup::remove_run_resources(&run_id).unwrap(); // the probe's own node domain
    it::assert_no_shm(&run_id);
}
