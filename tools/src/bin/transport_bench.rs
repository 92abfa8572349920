//! transport_bench: 640×480 RGB frames camera → subscriber in lockstep across two processes,
//! over sol-ipc (iceoryx2 zero-copy, event-blocking receive, ack per frame) and, measured in the
//! same run, over a Unix-domain socket carrying the same bytes (copy baseline).
//!
//! `cargo run --release -p sol-tools --bin transport_bench -- [--frames 10000]`
//!
//! Latency = CLOCK_MONOTONIC at receive − CLOCK_MONOTONIC at publish (for the socket: before
//! the first byte is written, after the last byte is read). Lockstep: the next frame is sent
//! only after the subscriber acknowledged the previous one, so every frame must arrive (lost
//! frames are counted from sequence gaps and the total).

use anyhow::{bail, Context};
use clap::Parser;
use sol_ipc::stats::{LatencyHistogram, LatencySummary};
use sol_ipc::{clock, DeliveryMode, IpcNode, TopicOptions};
use sol_messages::{FrameHeader, PixelFormat, ServiceKind};
use sol_runtime::lockstep::{Acker, GateResult, LockstepGate};
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const W: u32 = 640;
const H: u32 = 480;
const LEN: usize = (W * H * 3) as usize;
const TOPIC: &str = "bench/frames";

#[derive(Parser)]
struct Args {
    /// Frames per transport.
    #[arg(long, default_value_t = 10_000)]
    frames: u64,
    /// Internal: run as the iceoryx2 subscriber of run id ID.
    #[arg(long, hide = true)]
    child_iox: Option<String>,
    /// Internal: run as the socket reader connecting to PATH.
    #[arg(long, hide = true)]
    child_uds: Option<String>,
}

/// What a child reports on stdout (one JSON line).
#[derive(serde::Serialize, serde::Deserialize)]
struct ChildResult {
    received: u64,
    lost: u64,
    latency: sol_ipc::stats::HistogramSnapshot,
}

fn opts() -> TopicOptions {
    TopicOptions::new(DeliveryMode::Lossless { buffer: 2 }).with_max_slice_len(LEN)
}

fn frame_header(seq: u64) -> FrameHeader {
    FrameHeader {
        seq,
        width: W,
        height: H,
        stride: W * 3,
        format: PixelFormat::Rgb8,
        capture_ns: clock::monotonic_ns(),
        ..Default::default()
    }
}

fn child_iox(run: &str, frames: u64) -> anyhow::Result<ChildResult> {
    let node = IpcNode::new(run, "bench-sub")?;
    let mut sub = node.subscriber::<FrameHeader, u8>(TOPIC, &opts())?;
    let mut acker = Acker::new(&node, ServiceKind::Slam)?;
    println!("READY");
    let (mut received, mut lost, mut next) = (0u64, 0u64, 0u64);
    let t0 = Instant::now();
    while received < frames && t0.elapsed() < Duration::from_secs(300) {
        let Some(f) = sub.recv_timeout(Duration::from_secs(5))? else {
            continue;
        };
        let seq = f.header().seq;
        lost += seq.saturating_sub(next);
        next = seq + 1;
        received += 1;
        // Touch the payload in place (first and last pixel) to prove it is readable.
        let p = f.payload();
        if p.len() != LEN || p[0] != (seq as u8) || p[LEN - 1] != (seq as u8) {
            bail!("frame {seq}: wrong payload");
        }
        drop(f);
        acker.ack(seq)?;
    }
    Ok(ChildResult {
        received,
        lost: lost + frames.saturating_sub(received),
        latency: sub.latency().snapshot(),
    })
}

fn child_uds(path: &str, frames: u64) -> anyhow::Result<ChildResult> {
    let mut s = UnixStream::connect(path)?;
    let mut buf = vec![0u8; LEN];
    let mut hdr = [0u8; 16];
    let mut h = LatencyHistogram::new();
    let (mut received, mut lost, mut next) = (0u64, 0u64, 0u64);
    while received < frames {
        s.read_exact(&mut hdr)?;
        s.read_exact(&mut buf)?;
        let now = clock::monotonic_ns();
        let seq = u64::from_le_bytes(hdr[..8].try_into()?);
        let sent = u64::from_le_bytes(hdr[8..].try_into()?);
        h.record(now.saturating_sub(sent));
        lost += seq.saturating_sub(next);
        next = seq + 1;
        received += 1;
        if buf[0] != seq as u8 || buf[LEN - 1] != seq as u8 {
            bail!("frame {seq}: wrong payload");
        }
        s.write_all(&[1])?;
    }
    Ok(ChildResult {
        received,
        lost,
        latency: h.snapshot(),
    })
}

fn spawn_child(flag: &str, value: &str, frames: u64) -> anyhow::Result<std::process::Child> {
    Command::new(std::env::current_exe()?)
        .args([flag, value, "--frames", &frames.to_string()])
        .stdout(Stdio::piped())
        .spawn()
        .context("spawn child")
}

fn child_result(child: std::process::Child) -> anyhow::Result<ChildResult> {
    let out = child.wait_with_output()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().context("child printed nothing")?;
    Ok(serde_json::from_str(line)?)
}

fn bench_iox(frames: u64) -> anyhow::Result<(ChildResult, f64)> {
    let run = format!("bench{}", std::process::id());
    let node = IpcNode::new(&run, "bench-pub")?;
    let publisher = node.publisher::<FrameHeader, u8>(TOPIC, &opts())?;
    let mut gate = LockstepGate::new(&node, vec![ServiceKind::Slam])?;
    let mut child = spawn_child("--child-iox", &run, frames)?;
    let stdout = child.stdout.take().context("child stdout")?;
    let mut lines = BufReader::new(stdout).lines();
    if lines.next().transpose()?.as_deref() != Some("READY") {
        bail!("iceoryx2 child did not start");
    }
    publisher.wait_for_subscribers(1, Duration::from_secs(10))?;
    let image = vec![0u8; LEN];
    let t0 = Instant::now();
    for seq in 0..frames {
        let mut loan = publisher.loan(LEN)?;
        *loan.header_mut() = frame_header(seq);
        // The camera's copy of a decoded image into shared memory (not part of the latency).
        loan.write_from_slice(&image);
        let p = loan.payload_filled(0);
        p[0] = seq as u8;
        p[LEN - 1] = seq as u8;
        loan.send()?;
        match gate.wait(seq, Duration::from_secs(10))? {
            GateResult::Complete => {}
            other => bail!("frame {seq}: {other:?}"),
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let status = child.wait()?;
    if !status.success() {
        bail!("iceoryx2 child failed: {status}");
    }
    let result: ChildResult =
        serde_json::from_str(rest.last().context("child printed no result")?)?;
    drop(gate);
    drop(publisher);
    drop(node);
    sol_ipc::cleanup::remove_run_resources(&run)?;
    Ok((result, secs))
}

fn bench_uds(frames: u64) -> anyhow::Result<(ChildResult, f64)> {
    let path = std::env::temp_dir().join(format!("sol-bench-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path)?;
    let child = spawn_child("--child-uds", &path.display().to_string(), frames)?;
    let (mut s, _) = listener.accept()?;
    let mut image = vec![0u8; LEN];
    let mut ack = [0u8; 1];
    let t0 = Instant::now();
    for seq in 0..frames {
        image[0] = seq as u8;
        image[LEN - 1] = seq as u8;
        let mut hdr = [0u8; 16];
        hdr[..8].copy_from_slice(&seq.to_le_bytes());
        hdr[8..].copy_from_slice(&clock::monotonic_ns().to_le_bytes());
        s.write_all(&hdr)?;
        s.write_all(&image)?;
        s.read_exact(&mut ack)?;
    }
    let secs = t0.elapsed().as_secs_f64();
    let r = child_result(child)?;
    let _ = std::fs::remove_file(&path);
    Ok((r, secs))
}

fn row(name: &str, r: &ChildResult, secs: f64, s: &LatencySummary) {
    println!(
        "{name:<22} {:>8} {:>5} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>8.0}",
        r.received,
        r.lost,
        s.p50_us,
        s.p90_us,
        s.p99_us,
        s.max_us,
        r.received as f64 / secs
    );
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if let Some(run) = &args.child_iox {
        let r = child_iox(run, args.frames)?;
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    if let Some(path) = &args.child_uds {
        let r = child_uds(path, args.frames)?;
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    let (iox, iox_s) = bench_iox(args.frames)?;
    let (uds, uds_s) = bench_uds(args.frames)?;
    let si = LatencyHistogram::from_snapshot(&iox.latency).summary();
    let su = LatencyHistogram::from_snapshot(&uds.latency).summary();
    println!(
        "{} frames of {W}x{H} RGB ({LEN} B), lockstep, two processes",
        args.frames
    );
    println!(
        "{:<22} {:>8} {:>5} {:>9} {:>9} {:>9} {:>9} {:>8}",
        "transport", "received", "lost", "p50 us", "p90 us", "p99 us", "max us", "frames/s"
    );
    row("sol-ipc (iceoryx2)", &iox, iox_s, &si);
    row("unix socket (copy)", &uds, uds_s, &su);
    println!(
        "ratio socket/sol-ipc: p50 {:.1}x, p99 {:.1}x",
        su.p50_us / si.p50_us.max(1e-9),
        su.p99_us / si.p99_us.max(1e-9)
    );
    let pass = iox.lost == 0 && si.p50_us < 50.0 && si.p99_us < 500.0;
    println!(
        "floors (0 lost, p50 < 50 us, p99 < 500 us): {}",
        if pass { "PASS" } else { "FAIL" }
    );
    if !pass {
        std::process::exit(1);
    }
    Ok(())
}
