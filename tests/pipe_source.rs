//! The raw pipe source end to end: a test thread decodes 7-Scenes frames (the `image` crate)
//! and writes them as rgb24 into a FIFO at 30 Hz, then half a frame and closes it (a truncated
//! stream); `sol run` in realtime mode with `camera.source = "pipe:640x480@30:rgb24:FIFO"` and
//! the intrinsics in `[camera.intrinsics]` publishes every whole frame, ends at the close, and
//! the SLAM (camera taken from `camera/info`) yields poses.

use sol_integration_tests as it;
use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

const FRAMES: usize = 90;

/// The first `FRAMES` colour images of 7-Scenes as packed RGB.
fn frames() -> Vec<Vec<u8>> {
    let src = it::shared_dir().join("data/7scenes-redkitchen");
    let assoc = std::fs::read_to_string(src.join("associations.txt")).unwrap();
    assoc
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .take(FRAMES)
        .map(|l| {
            let rgb = l.split_whitespace().nth(1).unwrap();
            let img = image::open(src.join(rgb)).unwrap().to_rgb8();
            assert_eq!(img.dimensions(), (640, 480));
            img.into_raw()
        })
        .collect()
}

fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo");
}

#[test]
fn fifo_fed_frames_run_through_every_service_and_a_truncated_end_ends_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let fifo = tmp.path().join("camera.fifo");
    mkfifo(&fifo);
    let images = frames();
    let cfg = tmp.path().join("config.toml");
    std::fs::write(
        &cfg,
        format!(
            "[run]\nshared_dir = {:?}\nout_dir = {:?}\nservices = [\"camera\", \"depth\", \"slam\"]\n\
             adapt = false\n[camera]\nsource = \"pipe:640x480@30:rgb24:{}\"\n\
             [camera.intrinsics]\nfx = 585.0\nfy = 585.0\ncx = 320.0\ncy = 240.0\n\
             width = 640\nheight = 480\n",
            it::shared_dir().display().to_string(),
            tmp.path().join("out").display().to_string(),
            fifo.display(),
        ),
    )
    .unwrap();
    let run_id = it::test_run_id("pipe");
    let mut run = it::SolRun::start(&cfg, &run_id, &["--mode", "realtime"]);
    // The writer: opening blocks until the camera opens the FIFO; writes block while the
    // camera has not read (it waits for its consumers first), like a camera SDK's would.
    let writer = std::thread::spawn(move || {
        let mut w = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
        let t0 = Instant::now();
        for (i, f) in images.iter().enumerate() {
            let due = t0 + Duration::from_secs_f64(i as f64 / 30.0);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
            w.write_all(f).unwrap();
        }
        // A truncated stream: half a frame, then the writer goes away.
        w.write_all(&images[0][..images[0].len() / 2]).unwrap();
    });
    let code = run.wait(Duration::from_secs(180));
    writer.join().unwrap();
    let report = run.report();
    assert_eq!(code, Some(0), "{report}");
    assert_eq!(report["exit"]["reason"], "end_of_stream", "{report}");
    let camera = &report["services"]["camera"];
    assert_eq!(camera["info"]["dataset_kind"], "pipe", "{report}");
    // Every whole frame, and not the half one.
    assert_eq!(camera["counters"]["frames_read"], FRAMES, "{report}");
    assert_eq!(camera["counters"]["frames_published"], FRAMES, "{report}");
    for s in ["camera", "depth", "slam"] {
        assert_eq!(report["services"][s]["restarts"], 0, "{s}: {report}");
    }
    let tum = std::fs::read_to_string(tmp.path().join("out/trajectory.tum")).unwrap();
    let poses = tum
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .count();
    // How many frames a realtime SLAM takes depends on the machine's load (it keeps only the
    // newest frame); that the frames it took were tracked and written does not.
    let log = std::fs::read_to_string(tmp.path().join("out/frames.csv")).unwrap();
    let tracked = log.lines().skip(1).count();
    let tracked_ok = log.lines().skip(1).filter(|l| l.ends_with(",ok")).count();
    assert!(poses >= 1, "no pose from the pipe's frames: {report}");
    assert!(
        tracked_ok <= poses && poses <= tracked,
        "{poses} poses, {tracked_ok} of {tracked} tracked frames ok: {log}"
    );
    drop(run);
    it::assert_no_processes(&run_id);
}

/// A V4L2 camera that is not there (this machine has none) or a node that is not a camera:
/// the run ends as `bad_input` (exit 2) within seconds, the log names the device, no service
/// is left behind.
#[test]
fn a_v4l2_source_that_is_no_camera_is_bad_input_naming_the_device() {
    for (device, says) in [
        ("/dev/video-none", "missing V4L2 device: /dev/video-none"),
        ("/dev/null", "not a V4L2 device"),
    ] {
        let tmp = tempfile::tempdir().unwrap();
        let cfg = tmp.path().join("config.toml");
        std::fs::write(
            &cfg,
            format!(
                "[run]\nshared_dir = {:?}\nout_dir = {:?}\nservices = [\"camera\", \"depth\", \"slam\"]\n\
                 adapt = false\n[camera]\nsource = \"v4l2:{device}\"\n\
                 [camera.intrinsics]\nfx = 585.0\nfy = 585.0\ncx = 320.0\ncy = 240.0\n\
                 width = 640\nheight = 480\n",
                it::shared_dir().display().to_string(),
                tmp.path().join("out").display().to_string(),
            ),
        )
        .unwrap();
        let run_id = it::test_run_id("v4l2");
        let out = std::process::Command::new(it::bin_dir().join("sol"))
            .arg("run")
            .arg(&cfg)
            .env("SOL_RUN_ID", &run_id)
            .env("SOL_BIN_DIR", it::bin_dir())
            .env("RUST_LOG", "warn")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{device}: {err}");
        assert!(err.contains(says), "{device}: {err}");
        let report: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(tmp.path().join("out").join("report.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(report["exit"]["reason"], "bad_input", "{report}");
        it::assert_no_processes(&run_id);
    }
}
