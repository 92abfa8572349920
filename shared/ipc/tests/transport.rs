//! In-process (and one child-process) tests of the transport and of each iceoryx2 pitfall.

use sol_ipc::{cleanup, DeliveryMode, IpcNode, TopicOptions};
use sol_messages::{FrameHeader, Header, PixelFormat};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A test run id whose iceoryx2 files are removed when it drops.
fn run_id(tag: &str) -> cleanup::RemoveOnDrop {
    cleanup::RemoveOnDrop(format!("t{tag}{}", std::process::id()))
}

fn frame(seq: u64) -> FrameHeader {
    FrameHeader {
        seq,
        width: 8,
        height: 2,
        stride: 8,
        format: PixelFormat::Gray8,
        ..Default::default()
    }
}

fn send(p: &sol_ipc::Publisher<FrameHeader, u8>, seq: u64) {
    let mut loan = p.loan(16).unwrap();
    *loan.header_mut() = frame(seq);
    loan.write_from_fn(|i| (seq as u8).wrapping_add(i as u8));
    loan.send().unwrap();
}

#[test]
fn latest_mode_delivers_newest_and_payload_in_place() {
    let run = run_id("latest");
    let opts = TopicOptions::new(DeliveryMode::Latest).with_max_slice_len(16);
    let a = IpcNode::new(&run, "pub").unwrap();
    let b = IpcNode::new(&run, "sub").unwrap();
    let p = a.publisher::<FrameHeader, u8>("frames", &opts).unwrap();
    let mut s = b.subscriber::<FrameHeader, u8>("frames", &opts).unwrap();
    for seq in 0..10 {
        send(&p, seq);
    }
    let r = s.recv_timeout(Duration::from_millis(200)).unwrap().unwrap();
    assert_eq!(r.header().seq, 9, "latest mode must give the newest sample");
    assert_eq!(r.payload()[3], 12);
    assert_eq!(r.header().origin(), p.origin());
    assert!(r.header().publish_ns() > 0);
    drop(r);
    assert!(
        s.try_recv().unwrap().is_none(),
        "buffer 1: older samples were overwritten"
    );
    assert_eq!(s.latency().count(), 1);
}

/// Keyframe events in a realtime run: where the data topics keep only the newest sample, a
/// burst of events published while the consumer is busy is delivered whole, in order.
#[test]
fn event_topic_keeps_a_burst_that_latest_data_topics_drop() {
    let run = run_id("events");
    let data = TopicOptions::new(DeliveryMode::Latest);
    let opts = TopicOptions::events(data).with_max_slice_len(16);
    let a = IpcNode::new(&run, "pub").unwrap();
    let b = IpcNode::new(&run, "sub").unwrap();
    let p = a.publisher::<FrameHeader, u8>("keyframes", &opts).unwrap();
    let mut s = b.subscriber::<FrameHeader, u8>("keyframes", &opts).unwrap();
    for seq in 0..5 {
        send(&p, seq);
    }
    let mut got = Vec::new();
    while let Some(r) = s.try_recv().unwrap() {
        got.push(r.header().seq);
    }
    assert_eq!(got, vec![0, 1, 2, 3, 4]);
    // Lockstep runs keep their lossless data mode for events too.
    let lossless = TopicOptions::new(DeliveryMode::Lossless { buffer: 4 });
    assert_eq!(TopicOptions::events(lossless).mode, lossless.mode);
}

#[test]
fn recv_timeout_blocks_on_event_and_wakes_on_send() {
    let run = run_id("wake");
    let opts = TopicOptions::new(DeliveryMode::Lossless { buffer: 4 }).with_max_slice_len(16);
    let b = IpcNode::new(&run, "sub").unwrap();
    let mut s = b.subscriber::<FrameHeader, u8>("frames", &opts).unwrap();
    let t0 = Instant::now();
    assert!(s
        .recv_timeout(Duration::from_millis(100))
        .unwrap()
        .is_none());
    assert!(
        t0.elapsed() >= Duration::from_millis(95),
        "timeout honoured"
    );
    let run2 = run.0.clone();
    let h = std::thread::spawn(move || {
        let a = IpcNode::new(&run2, "pub").unwrap();
        let p = a.publisher::<FrameHeader, u8>("frames", &opts).unwrap();
        p.wait_for_subscribers(1, Duration::from_secs(2)).unwrap();
        std::thread::sleep(Duration::from_millis(150));
        send(&p, 42);
        std::thread::sleep(Duration::from_millis(100));
    });
    let t0 = Instant::now();
    let r = s.recv_timeout(Duration::from_secs(5)).unwrap().unwrap();
    let waited = t0.elapsed();
    assert_eq!(r.header().seq, 42);
    assert!(waited >= Duration::from_millis(100), "{waited:?}");
    assert!(
        waited < Duration::from_secs(2),
        "woken by the event, not the timeout: {waited:?}"
    );
    assert!(r.latency_ns < 50_000_000);
    drop(r);
    h.join().unwrap();
}

#[test]
fn late_subscriber_gets_history_only_after_update_connections() {
    let run = run_id("late");
    let opts = TopicOptions::new(DeliveryMode::Latest).with_max_slice_len(16);
    let a = IpcNode::new(&run, "pub").unwrap();
    let p = a.publisher::<FrameHeader, u8>("frames", &opts).unwrap();
    send(&p, 7);
    let b = IpcNode::new(&run, "sub").unwrap();
    let mut s = b.subscriber::<FrameHeader, u8>("frames", &opts).unwrap();
    // The pitfall: the subscriber exists, but the publisher has not connected to it yet.
    assert!(s.try_recv().unwrap().is_none());
    p.update_connections().unwrap();
    let r = s.recv_timeout(Duration::from_millis(200)).unwrap().unwrap();
    assert_eq!(
        r.header().seq,
        7,
        "history (newest sample) delivered after update_connections"
    );
}

#[test]
fn restarted_publisher_is_detected_by_origin() {
    let run = run_id("origin");
    let opts = TopicOptions::new(DeliveryMode::Lossless { buffer: 8 }).with_max_slice_len(16);
    let b = IpcNode::new(&run, "sub").unwrap();
    let mut s = b.subscriber::<FrameHeader, u8>("frames", &opts).unwrap();
    for round in 0..2 {
        let a = IpcNode::new(&run, &format!("pub{round}")).unwrap();
        let p = a.publisher::<FrameHeader, u8>("frames", &opts).unwrap();
        p.wait_for_subscribers(1, Duration::from_secs(2)).unwrap();
        for seq in 0..3 {
            send(&p, seq);
        }
        let mut obs = Vec::new();
        while let Some(r) = s.recv_timeout(Duration::from_millis(200)).unwrap() {
            obs.push((r.header().seq, r.observation));
            if obs.len() == 3 {
                break;
            }
        }
        assert_eq!(obs.len(), 3);
        assert_eq!(obs[0].0, 0);
        assert_eq!(obs[0].1.restarted, round == 1, "round {round}: {obs:?}");
        assert!(!obs[1].1.restarted && !obs[2].1.restarted);
    }
    assert_eq!(s.tracker().restarts(), 1);
}

#[test]
fn runs_are_isolated_by_run_id() {
    let opts = TopicOptions::new(DeliveryMode::Latest).with_max_slice_len(16);
    let (run_a, run_b) = (run_id("isoA"), run_id("isoB"));
    let a = IpcNode::new(&run_a, "pub").unwrap();
    let b = IpcNode::new(&run_b, "sub").unwrap();
    let p = a.publisher::<FrameHeader, u8>("frames", &opts).unwrap();
    let mut s = b.subscriber::<FrameHeader, u8>("frames", &opts).unwrap();
    send(&p, 1);
    p.update_connections().unwrap();
    assert!(s
        .recv_timeout(Duration::from_millis(100))
        .unwrap()
        .is_none());
    assert_eq!(p.subscriber_count(), 0);
}

#[test]
fn resources_are_gone_after_nodes_drop() {
    let run = run_id("clean");
    {
        let opts = TopicOptions::new(DeliveryMode::Latest).with_max_slice_len(16);
        let a = IpcNode::new(&run, "pub").unwrap();
        let p = a.publisher::<FrameHeader, u8>("frames", &opts).unwrap();
        let mut s = a.subscriber::<FrameHeader, u8>("frames", &opts).unwrap();
        send(&p, 1);
        assert!(s
            .recv_timeout(Duration::from_millis(100))
            .unwrap()
            .is_some());
        assert!(
            !cleanup::list_run_files(&run).is_empty(),
            "resources carry the run prefix"
        );
    }
    // iceoryx2 keeps one persistent per-domain segment (node counter) by design; everything
    // else goes with the ports. The supervisor removes the rest at the end of a run.
    let left = cleanup::list_run_files(&run);
    assert!(
        left.iter()
            .all(|p| p.to_string_lossy().ends_with(".global_mgmt")),
        "leftovers: {left:?}"
    );
    cleanup::remove_run_resources(&run).unwrap();
    assert!(cleanup::list_run_files(&run).is_empty());
}

const CHILD_ENV: &str = "SOL_IPC_TEST_CHILD_RUN";

/// Child role: a lossless subscriber that reads one sample (so it is connected) and then
/// never reads again (spawned by the test below; exits by itself after 60 s at the latest).
fn child_subscriber(run: &str) -> ! {
    let opts = TopicOptions::new(DeliveryMode::Lossless { buffer: 2 }).with_max_slice_len(16);
    let n = IpcNode::new(run, "stuck-sub").unwrap();
    let mut s = n.subscriber::<FrameHeader, u8>("frames", &opts).unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        if std::env::var("SOL_IPC_TEST_DEBUG").is_ok() {
            eprintln!("child waiting {:?}", t0.elapsed());
        }
        if let Some(r) = s.recv_timeout(Duration::from_millis(100)).unwrap() {
            // libtest may capture the child's stdout: report through a file instead.
            let path = std::env::var("SOL_IPC_TEST_CHILD_FILE").unwrap();
            std::fs::write(path, format!("GOT {}", r.header().seq)).unwrap();
            break;
        }
    }
    std::thread::sleep(Duration::from_secs(60).saturating_sub(t0.elapsed()));
    std::process::exit(0)
}

/// Kills the child on drop, so a failing test leaves no process behind.
struct ChildGuard(std::process::Child);
impl Drop for ChildGuard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn lossless_publisher_is_not_blocked_forever_by_killed_subscriber() {
    if let Ok(run) = std::env::var(CHILD_ENV) {
        child_subscriber(&run);
    }
    let run = run_id("dead");
    let report = std::env::temp_dir().join(format!("{}.child", run.0));
    let _ = std::fs::remove_file(&report);
    let mut child = ChildGuard(
        Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "lossless_publisher_is_not_blocked_forever_by_killed_subscriber",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_ENV, &run.0)
            .env("SOL_IPC_TEST_CHILD_FILE", &report)
            .stdout(Stdio::null())
            .stderr(if std::env::var("SOL_IPC_TEST_DEBUG").is_ok() {
                Stdio::inherit()
            } else {
                Stdio::null()
            })
            .spawn()
            .unwrap(),
    );
    let (tx, rx) = std::sync::mpsc::channel();
    let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
    let run2 = run.0.clone();
    let sender = std::thread::spawn(move || {
        let opts = TopicOptions::new(DeliveryMode::Lossless { buffer: 2 }).with_max_slice_len(16);
        let a = IpcNode::new(&run2, "pub").unwrap();
        let p = a.publisher::<FrameHeader, u8>("frames", &opts).unwrap();
        p.wait_for_subscribers(1, Duration::from_secs(20)).unwrap();
        let mut loan = p.loan(16).unwrap();
        *loan.header_mut() = frame(0);
        loan.write_from_fn(|i| i as u8);
        let n = loan.send().unwrap();
        if std::env::var("SOL_IPC_TEST_DEBUG").is_ok() {
            eprintln!(
                "parent sent 0 to {n} receivers, {} subscribers",
                p.subscriber_count()
            );
        }
        go_rx.recv().unwrap();
        for seq in 1..20 {
            send(&p, seq);
            tx.send(seq).unwrap();
        }
    });
    let t0 = Instant::now();
    let got = loop {
        if let Ok(text) = std::fs::read_to_string(&report) {
            break text;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "child never read a sample"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let _ = std::fs::remove_file(&report);
    assert_eq!(got, "GOT 0", "child connected and read one sample");
    go_tx.send(()).unwrap();
    let mut last = 0;
    while let Ok(seq) = rx.recv_timeout(Duration::from_millis(500)) {
        last = seq;
    }
    assert!(
        last < 19,
        "lossless send must wait while the subscriber is alive and its buffer full"
    );
    child.0.kill().unwrap(); // SIGKILL with a full buffer
    child.0.wait().unwrap();
    let t0 = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_secs(5)) {
            Ok(19) => break,
            Ok(_) => {}
            Err(_) => {
                panic!("publisher still blocked after the subscriber died (stalled at {last})")
            }
        }
    }
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    sender.join().unwrap();
    sol_ipc::cleanup::remove_run_resources(&run).unwrap();
    assert!(cleanup::list_run_files(&run).is_empty());
}
