//! The camera service as a child process: lockstep pacing with acknowledgements, skip-and-count
//! of corrupt frames, end-of-stream, resume after `kill -9`, and bad-input exit codes.

use sol_ipc::{topics, DeliveryMode, IpcNode, TopicOptions};
use sol_messages::{Control, ControlCommand, FrameHeader, ServiceKind};
use sol_runtime::lockstep::Acker;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn shared() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
}

/// A 6-frame TUM folder copied from 7-Scenes; frame 2 is corrupted.
fn make_dataset(dir: &Path) {
    make_clean_dataset(dir, 6);
    std::fs::write(dir.join("rgb/1305031102.066667.jpg"), b"not a jpeg").unwrap();
}

/// An `n`-frame TUM folder copied from 7-Scenes (30 Hz stamps), every frame readable.
fn make_clean_dataset(dir: &Path, n: usize) {
    let src = shared().join("data/7scenes-redkitchen");
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    let mut rgb = String::new();
    for i in 0..n {
        let t = format!("{:.6}", 1305031102.0 + i as f64 / 30.0);
        let name = format!("rgb/{t}.jpg");
        std::fs::copy(src.join(&name), dir.join(&name)).unwrap();
        rgb.push_str(&format!("{t} {name}\n"));
    }
    std::fs::write(dir.join("rgb.txt"), rgb).unwrap();
    std::fs::copy(src.join("camera.toml"), dir.join("camera.toml")).unwrap();
}

fn write_config(dir: &Path, dataset: &Path, mode: &str) -> PathBuf {
    write_config_speed(dir, dataset, mode, 1.0)
}

fn write_config_speed(dir: &Path, dataset: &Path, mode: &str, speed: f64) -> PathBuf {
    write_config_run(dir, dataset, mode, speed, "")
}

/// A camera config with extra `[run]` lines (e.g. `frame_stride = 3`).
fn write_config_run(dir: &Path, dataset: &Path, mode: &str, speed: f64, run: &str) -> PathBuf {
    let cfg = dir.join("camera-test.toml");
    std::fs::write(
        &cfg,
        format!(
            "[run]\n{run}\ndataset = {:?}\nout_dir = {:?}\nmode = \"{mode}\"\nservices = [\"camera\", \"slam\"]\n\
             [camera]\nspeed = {speed:?}\nformat = \"gray8\"\nlockstep_consumers = [\"slam\"]\n[ipc]\nlockstep_resend_ms = 60000\n",
            dataset.display().to_string(),
            dir.join("out").display().to_string()
        ),
    )
    .unwrap();
    cfg
}

fn spawn(cfg: &Path, run_id: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_sol-camera-service"))
        .args(["--config", cfg.to_str().unwrap(), "--run-id", run_id])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

struct Consumer {
    frames: sol_ipc::Subscriber<FrameHeader, u8>,
    control: sol_ipc::MsgSubscriber<Control>,
    acker: Acker,
    _node: IpcNode,
}

impl Consumer {
    fn new(run_id: &str) -> Self {
        Self::with_mode(run_id, DeliveryMode::Lossless { buffer: 4 })
    }

    fn with_mode(run_id: &str, mode: DeliveryMode) -> Self {
        let node = IpcNode::new(run_id, "slam").unwrap();
        let opts = TopicOptions::new(mode).with_max_slice_len(640 * 480 * 3);
        let frames = node
            .subscriber::<FrameHeader, u8>(topics::FRAMES, &opts)
            .unwrap();
        let control = node
            .msg_subscriber::<Control>(topics::CONTROL, &TopicOptions::control())
            .unwrap();
        let acker = Acker::new(&node, ServiceKind::Slam).unwrap();
        Self {
            frames,
            control,
            acker,
            _node: node,
        }
    }

    /// Next frame seq (acknowledging it when `ack`), or None after `timeout`.
    fn next(&mut self, ack: bool, timeout: Duration) -> Option<u64> {
        let f = self.frames.recv_timeout(timeout).unwrap()?;
        let h = *f.header();
        assert_eq!((h.width, h.height, h.stride), (640, 480, 640));
        assert_eq!(f.payload().len(), 640 * 480);
        if ack {
            self.acker.ack(h.seq).unwrap();
        }
        Some(h.seq)
    }

    fn wait_end_of_stream(&mut self, timeout: Duration) -> Option<u64> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(m) = self
                .control
                .recv_timeout(Duration::from_millis(100))
                .unwrap()
            {
                if m.command == ControlCommand::EndOfStream {
                    return Some(m.arg);
                }
            }
        }
        None
    }
}

fn stop(mut child: Child, run_id: &str) -> std::process::ExitStatus {
    let node = IpcNode::new(run_id, "test-supervisor").unwrap();
    let mut ctl = node
        .msg_publisher::<Control>(topics::CONTROL, &TopicOptions::control())
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let _ = ctl.send(Control {
            command: ControlCommand::Shutdown,
            target: ServiceKind::Camera,
            sender: ServiceKind::Supervisor,
            ..Default::default()
        });
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > deadline {
            child.kill().unwrap();
            panic!("camera did not stop on Shutdown");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn stats(out: &Path) -> serde_json::Value {
    let dir = out.join("stats");
    let f = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("camera-")
        });
    serde_json::from_str(&std::fs::read_to_string(f.expect("camera stats file")).unwrap()).unwrap()
}

#[test]
fn lockstep_skips_corrupt_frames_and_signals_end_of_stream() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data);
    let cfg = write_config(dir.path(), &data, "lockstep");
    let run_id = format!("camt{}", std::process::id());
    let mut consumer = Consumer::new(&run_id);
    let child = spawn(&cfg, &run_id);
    let mut seqs = Vec::new();
    while let Some(s) = consumer.next(true, Duration::from_secs(20)) {
        seqs.push(s);
        if seqs.len() == 5 {
            break;
        }
    }
    assert_eq!(seqs, vec![0, 1, 3, 4, 5]);
    assert_eq!(
        consumer.wait_end_of_stream(Duration::from_secs(10)),
        Some(5)
    );
    assert!(stop(child, &run_id).success());
    let s = stats(&dir.path().join("out"));
    assert_eq!(s["counters"]["frames_published"], 5);
    assert_eq!(s["counters"]["frames_skipped"], 1);
    assert_eq!(s["finished"], true);
    assert!(s["info"]["calibration_source"]
        .as_str()
        .unwrap()
        .contains("camera.toml"));
}

#[test]
fn restarted_camera_republishes_its_unacknowledged_frame_then_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data);
    let cfg = write_config(dir.path(), &data, "lockstep");
    let run_id = format!("camr{}", std::process::id());
    let mut consumer = Consumer::new(&run_id);
    let mut child = spawn(&cfg, &run_id);
    assert_eq!(consumer.next(true, Duration::from_secs(20)), Some(0));
    // Frame 1 is published but never acknowledged: the camera waits; kill it there.
    assert_eq!(consumer.next(false, Duration::from_secs(20)), Some(1));
    std::thread::sleep(Duration::from_millis(200));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let child = spawn(&cfg, &run_id);
    // Lockstep: frame 1 was never acknowledged, so the restarted camera publishes it again
    // (skipping it would lose a frame no consumer had), then goes on (2 is corrupt → 3).
    assert_eq!(consumer.next(true, Duration::from_secs(20)), Some(1));
    assert_eq!(consumer.next(true, Duration::from_secs(20)), Some(3));
    assert_eq!(consumer.next(true, Duration::from_secs(20)), Some(4));
    assert_eq!(consumer.next(true, Duration::from_secs(20)), Some(5));
    assert_eq!(
        consumer.wait_end_of_stream(Duration::from_secs(10)),
        Some(5)
    );
    assert!(stop(child, &run_id).success());
    drop(consumer);
    // The killed instance left its node behind; remove the run's shared-memory files.
    let _ = sol_ipc::cleanup::remove_run_resources(&run_id);
    assert!(sol_ipc::cleanup::list_run_files(&run_id).is_empty());
}

#[test]
fn missing_dataset_exits_with_code_2_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(dir.path(), &dir.path().join("no-such-dataset"), "realtime");
    let out = Command::new(env!("CARGO_BIN_EXE_sol-camera-service"))
        .args([
            "--config",
            cfg.to_str().unwrap(),
            "--run-id",
            &format!("camm{}", std::process::id()),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no-such-dataset"), "{err}");
}

#[test]
fn realtime_pacing_follows_timestamps_times_speed() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_dataset(&data);
    // 30 Hz stamps at half speed: 1/15 s between frames, 5 published frames span 4 intervals
    // (the corrupt frame 2 keeps its time slot).
    let cfg = write_config_speed(dir.path(), &data, "realtime", 0.5);
    let run_id = format!("camp{}", std::process::id());
    let mut consumer = Consumer::with_mode(&run_id, DeliveryMode::Latest);
    let child = spawn(&cfg, &run_id);
    let mut got = Vec::new();
    while got.len() < 5 {
        match consumer.next(false, Duration::from_secs(20)) {
            Some(s) => got.push((s, Instant::now())),
            None => break,
        }
    }
    assert_eq!(
        got.iter().map(|g| g.0).collect::<Vec<_>>(),
        vec![0, 1, 3, 4, 5]
    );
    let span = got[4].1.duration_since(got[0].1).as_secs_f64();
    assert!(
        (0.30..0.60).contains(&span),
        "5 frames at 15 Hz took {span} s (expected 1/3 s)"
    );
    assert_eq!(
        consumer.wait_end_of_stream(Duration::from_secs(10)),
        Some(5)
    );
    assert!(stop(child, &run_id).success());
}

#[test]
fn stride_publishes_every_nth_frame_at_the_dataset_rate() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_clean_dataset(&data, 12);
    // Every 3rd of 12 frames at 30 Hz in realtime: 0, 3, 6, 9 with dataset timestamps, 1/10 s
    // apart (the rate drops to 10 Hz; 3 intervals = 0.3 s).
    let cfg = write_config_run(dir.path(), &data, "realtime", 1.0, "frame_stride = 3");
    let run_id = format!("cams{}", std::process::id());
    let mut consumer = Consumer::with_mode(&run_id, DeliveryMode::Latest);
    let child = spawn(&cfg, &run_id);
    let mut got = Vec::new();
    while got.len() < 4 {
        match consumer.next(false, Duration::from_secs(20)) {
            Some(s) => got.push((s, Instant::now())),
            None => break,
        }
    }
    assert_eq!(
        got.iter().map(|g| g.0).collect::<Vec<_>>(),
        vec![0, 3, 6, 9]
    );
    let span = got[3].1.duration_since(got[0].1).as_secs_f64();
    assert!(
        (0.25..0.50).contains(&span),
        "4 frames at stride 3 of 30 Hz took {span} s (expected 0.3 s)"
    );
    assert_eq!(
        consumer.wait_end_of_stream(Duration::from_secs(10)),
        Some(9)
    );
    assert!(stop(child, &run_id).success());
    let s = stats(&dir.path().join("out"));
    assert_eq!(s["counters"]["frames_published"], 4);
    assert_eq!(
        s["counters"]["frames_read"], 4,
        "only grid frames are decoded"
    );
    assert_eq!(s["info"]["frame_stride"], "3");
}

#[test]
fn strided_camera_resumes_on_the_grid_and_max_frames_counts_published_frames() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_clean_dataset(&data, 12);
    let cfg = write_config_run(
        dir.path(),
        &data,
        "lockstep",
        1.0,
        "frame_stride = 3\nmax_frames = 3",
    );
    let run_id = format!("camk{}", std::process::id());
    let mut consumer = Consumer::new(&run_id);
    let mut child = spawn(&cfg, &run_id);
    assert_eq!(consumer.next(true, Duration::from_secs(20)), Some(0));
    // Frame 3 is published but never acknowledged: kill the camera there.
    assert_eq!(consumer.next(false, Duration::from_secs(20)), Some(3));
    std::thread::sleep(Duration::from_millis(200));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let child = spawn(&cfg, &run_id);
    // The restarted camera publishes the unacknowledged frame 3 again, continues on the stride
    // grid and stops after the third frame of the run (frame 0 was done by the first instance).
    assert_eq!(consumer.next(true, Duration::from_secs(20)), Some(3));
    assert_eq!(consumer.next(true, Duration::from_secs(20)), Some(6));
    assert_eq!(
        consumer.wait_end_of_stream(Duration::from_secs(10)),
        Some(6)
    );
    assert!(stop(child, &run_id).success());
    drop(consumer);
    let _ = sol_ipc::cleanup::remove_run_resources(&run_id);
    assert!(sol_ipc::cleanup::list_run_files(&run_id).is_empty());
}

#[test]
fn random_drops_are_seeded_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    make_clean_dataset(&data, 12);
    // Seed 0 at 30 %: the frames sol_config::run::frame_dropped drops.
    let cfg = write_config_run(
        dir.path(),
        &data,
        "lockstep",
        1.0,
        "drop_fraction = 0.3\ndrop_seed = 0",
    );
    let expected: Vec<u64> = (0..12)
        .filter(|&i| !sol_config::run::frame_dropped(0, 0.3, i))
        .collect();
    assert!(expected.len() < 12 && expected.len() > 3, "{expected:?}");
    let run_id = format!("camd{}", std::process::id());
    let mut consumer = Consumer::new(&run_id);
    let child = spawn(&cfg, &run_id);
    let mut seqs = Vec::new();
    while seqs.len() < expected.len() {
        match consumer.next(true, Duration::from_secs(20)) {
            Some(s) => seqs.push(s),
            None => break,
        }
    }
    assert_eq!(seqs, expected);
    assert_eq!(
        consumer.wait_end_of_stream(Duration::from_secs(10)),
        expected.last().copied()
    );
    assert!(stop(child, &run_id).success());
    let s = stats(&dir.path().join("out"));
    assert_eq!(s["counters"]["frames_dropped"], 12 - expected.len() as u64);
}
