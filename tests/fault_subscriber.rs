//! `kill -9` of a subscriber mid-run: the camera keeps its pace (latest delivery never blocks
//! on a dead consumer) and a restarted subscriber's first frame is the newest one.

use sol_integration_tests as it;
use sol_ipc::{topics, IpcNode};
use sol_messages::FrameHeader;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const CHILD_RUN: &str = "SOL_IT_SUB_RUN";
const CHILD_CFG: &str = "SOL_IT_SUB_CFG";
const CHILD_LOG: &str = "SOL_IT_SUB_LOG";

/// Child role: subscribe to frames and append each received seq to a file.
fn child(run: &str) -> ! {
    use std::io::Write;
    let cfg = sol_config::SolConfig::load(std::path::Path::new(&std::env::var(CHILD_CFG).unwrap()))
        .unwrap();
    let node = IpcNode::new(run, "test-sub").unwrap();
    let mut sub = node
        .subscriber::<FrameHeader, u8>(topics::FRAMES, &sol_runtime::options::data(&cfg))
        .unwrap();
    let mut log = std::fs::File::create(std::env::var(CHILD_LOG).unwrap()).unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(30) {
        if let Some(f) = sub.recv_timeout(Duration::from_millis(100)).unwrap() {
            writeln!(log, "{}", f.header().seq).unwrap();
        }
    }
    std::process::exit(0)
}

fn spawn_child(run: &str, cfg: &std::path::Path, log: &std::path::Path) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "killed_subscriber_leaves_camera_at_pace",
            "--nocapture",
        ])
        .env(CHILD_RUN, run)
        .env(CHILD_CFG, cfg)
        .env(CHILD_LOG, log)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn seqs(log: &std::path::Path) -> Vec<u64> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.parse().ok())
        .collect()
}

/// Frames the probe receives during `window`, with their arrival times; updates `newest`.
fn arrivals_for(
    probe: &mut sol_ipc::Subscriber<FrameHeader, u8>,
    window: Duration,
    newest: &mut u64,
) -> Vec<(Instant, u64)> {
    let mut arrivals = Vec::new();
    let t = Instant::now();
    while t.elapsed() < window {
        if let Some(f) = probe.recv_timeout(Duration::from_millis(200)).unwrap() {
            arrivals.push((Instant::now(), f.header().seq));
            *newest = f.header().seq;
        }
    }
    arrivals
}

/// Longest time between two arrivals.
fn max_gap(arrivals: &[(Instant, u64)]) -> Duration {
    arrivals
        .windows(2)
        .map(|w| w[1].0 - w[0].0)
        .max()
        .unwrap_or_default()
}

#[test]
fn killed_subscriber_leaves_camera_at_pace() {
    if let Ok(run) = std::env::var(CHILD_RUN) {
        child(&run);
    }
    let tmp = tempfile::tempdir().unwrap();
    let cfg_path = it::write_config(tmp.path(), &["camera"], "");
    let cfg = sol_config::SolConfig::load(&cfg_path).unwrap();
    let run_id = it::test_run_id("sub");
    let node = IpcNode::new(&run_id, "test-probe").unwrap();
    let mut probe = node
        .subscriber::<FrameHeader, u8>(topics::FRAMES, &sol_runtime::options::data(&cfg))
        .unwrap();
    let (log1, log2) = (tmp.path().join("sub1.log"), tmp.path().join("sub2.log"));
    let mut sub1 = spawn_child(&run_id, &cfg_path, &log1);
    let mut run = it::SolRun::start(&cfg_path, &run_id, &["--max-frames", "450"]);

    // Phase 1: wait until the child subscriber has received frames, then measure the camera's
    // pace for a second with the subscriber alive: the reference the pace after the kill is
    // compared with, measured under the same machine load (a fixed frame count per second
    // failed whenever the 2 cores were busy).
    let mut newest = 0;
    let t0 = Instant::now();
    while seqs(&log1).len() < 15 {
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "child subscriber got no frames"
        );
        if let Some(f) = probe.recv_timeout(Duration::from_millis(100)).unwrap() {
            newest = f.header().seq;
        }
    }
    let before = arrivals_for(&mut probe, Duration::from_secs(1), &mut newest);
    sub1.kill().unwrap();
    sub1.wait().unwrap();

    // Phase 2: the camera keeps its pace for a second with the dead subscriber: latest
    // delivery never waits for a consumer, so the pace matches the one before the kill.
    let after = arrivals_for(&mut probe, Duration::from_secs(1), &mut newest);
    assert!(
        before.len() >= 5,
        "the camera published only {} frames in the second before the kill",
        before.len()
    );
    assert!(
        after.len() * 10 >= before.len() * 6,
        "camera slowed down after the kill: {} frames in 1 s, {} in the second before",
        after.len(),
        before.len()
    );
    let (gap_before, gap_after) = (max_gap(&before), max_gap(&after));
    assert!(
        gap_after < (gap_before * 3).max(Duration::from_millis(300)),
        "camera stalled {gap_after:?} after the kill ({gap_before:?} before)"
    );

    // Phase 3: a restarted subscriber's first frame is the newest, not an old one.
    let at_spawn = newest;
    let mut sub2 = spawn_child(&run_id, &cfg_path, &log2);
    let t2 = Instant::now();
    while seqs(&log2).is_empty() {
        assert!(
            t2.elapsed() < Duration::from_secs(10),
            "restarted subscriber got nothing"
        );
        let _ = probe.recv_timeout(Duration::from_millis(20)).unwrap();
    }
    let first = seqs(&log2)[0];
    assert!(
        first >= at_spawn,
        "restarted subscriber got old frame {first} (newest was {at_spawn})"
    );
    sub2.kill().unwrap();
    sub2.wait().unwrap();

    assert_eq!(run.wait(Duration::from_secs(30)), Some(0));
    assert_eq!(run.report()["exit"]["reason"], "end_of_stream");
    drop(probe);
    drop(node);
    it::assert_no_processes(&run_id);
    sol_ipc::cleanup::remove_run_resources(&run_id).unwrap();
    it::assert_no_shm(&run_id);
}
