//! The heartbeat thread of the service runtime over the real transport.

use sol_ipc::{cleanup, DeliveryMode, IpcNode, TopicOptions};
use sol_messages::FrameHeader;
use sol_runtime::heartbeat::{self, HeartbeatThread};
use std::time::Duration;

/// A test run id whose iceoryx2 files are removed when it drops.
fn run_id(tag: &str) -> cleanup::RemoveOnDrop {
    cleanup::RemoveOnDrop(format!("t{tag}{}", std::process::id()))
}

/// Publishes one 16-byte frame numbered `seq`.
fn send(p: &sol_ipc::Publisher<FrameHeader, u8>, seq: u64) {
    let mut loan = p.loan(16).unwrap();
    loan.header_mut().seq = seq;
    loan.payload_filled(0);
    loan.send().unwrap();
}

#[test]
fn heartbeats_go_on_while_the_main_thread_is_busy_and_stop_with_the_thread() {
    use sol_messages::{Heartbeat, ServiceKind};
    let run = run_id("hb");
    let node = IpcNode::new(&run, "supervisor").unwrap();
    let mut hbs = node
        .msg_subscriber::<Heartbeat>(sol_ipc::topics::HEARTBEAT, &TopicOptions::control())
        .unwrap();
    heartbeat::set_last_seq(41);
    heartbeat::mark_progress();
    let thread =
        HeartbeatThread::start(&run, ServiceKind::Tool, Duration::from_millis(100)).unwrap();
    // The "main loop" is busy for a second: heartbeats must not wait for it.
    std::thread::sleep(Duration::from_millis(1_000));
    let mut got = Vec::new();
    while let Some(h) = hbs.try_recv().unwrap() {
        got.push(h);
    }
    assert!(got.len() >= 7, "{} heartbeats in 1 s at 100 ms", got.len());
    for h in &got {
        assert_eq!(
            (h.service, h.pid, h.last_seq),
            (ServiceKind::Tool, std::process::id(), 41)
        );
        assert!(h.progress >= 1);
    }
    let worst_gap = got
        .windows(2)
        .map(|w| w[1].time_ns - w[0].time_ns)
        .max()
        .unwrap();
    assert!(worst_gap < 400_000_000, "gap {worst_gap} ns");
    // A publish held back by a full lossless subscriber counts as progress (a wait for that
    // consumer, not a hang).
    let opts = TopicOptions {
        max_block: Some(Duration::from_millis(200)),
        ..TopicOptions::new(DeliveryMode::Lossless { buffer: 1 }).with_max_slice_len(16)
    };
    let p = node.publisher::<FrameHeader, u8>("frames", &opts).unwrap();
    let _full = node.subscriber::<FrameHeader, u8>("frames", &opts).unwrap();
    p.update_connections().unwrap();
    let before = heartbeat::progress();
    for seq in 0..3 {
        send(&p, seq);
    }
    assert!(heartbeat::progress() > before, "backpressure retries count");
    drop(thread);
    while hbs.try_recv().unwrap().is_some() {}
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        hbs.try_recv().unwrap().is_none(),
        "no heartbeat after the thread stopped"
    );
}
