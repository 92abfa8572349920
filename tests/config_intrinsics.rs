//! Calibration as a message: an image folder without `camera.toml`, its intrinsics only in the
//! config's `[camera.intrinsics]`, runs through every service (camera, depth with learning,
//! SLAM) — the SLAM and the depth service take their camera from the camera's `camera/info`,
//! not from the dataset — and yields poses. The same folder without intrinsics is refused up
//! front by the camera (exit 2 naming the calibration), not after a timeout.

use sol_integration_tests as it;
use std::path::Path;
use std::time::Duration;

const FRAMES: usize = 30;

/// The first `FRAMES` colour images of 7-Scenes redkitchen, linked into a plain folder: no
/// `camera.toml`, no index, no depth.
fn image_folder(dir: &Path) {
    let src = it::shared_dir().join("data/7scenes-redkitchen");
    std::fs::create_dir_all(dir).unwrap();
    let assoc = std::fs::read_to_string(src.join("associations.txt")).unwrap();
    for line in assoc
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .take(FRAMES)
    {
        let rgb = line.split_whitespace().nth(1).unwrap();
        let name = Path::new(rgb).file_name().unwrap();
        std::os::unix::fs::symlink(src.join(rgb), dir.join(name)).unwrap();
    }
    assert!(!dir.join("camera.toml").exists());
}

/// A config running camera, depth (learning) and SLAM on `data`, with `camera` appended.
fn write_config(dir: &Path, data: &Path, camera: &str) -> std::path::PathBuf {
    let cfg = dir.join("config.toml");
    std::fs::write(
        &cfg,
        format!(
            "[run]\nshared_dir = {:?}\ndataset = {:?}\nout_dir = {:?}\n\
             services = [\"camera\", \"depth\", \"slam\"]\nadapt = true\n{camera}",
            it::shared_dir().display().to_string(),
            data.display().to_string(),
            dir.join("out").display().to_string(),
        ),
    )
    .unwrap();
    cfg
}

/// 7-Scenes' Kinect colour camera (the dataset's own camera.toml, here in the config).
const INTRINSICS: &str = "[camera.intrinsics]\nfx = 585.0\nfy = 585.0\ncx = 320.0\ncy = 240.0\n\
                          width = 640\nheight = 480\n";

#[test]
fn image_folder_with_config_intrinsics_runs_through_every_service() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("images");
    image_folder(&data);
    let cfg = write_config(tmp.path(), &data, INTRINSICS);
    let run_id = it::test_run_id("cfgintr");
    let mut run = it::SolRun::start(&cfg, &run_id, &["--mode", "lockstep"]);
    let code = run.wait(Duration::from_secs(240));
    let report = run.report();
    assert_eq!(code, Some(0), "{report}");
    assert_eq!(report["exit"]["reason"], "end_of_stream", "{report}");
    for s in ["camera", "depth", "slam"] {
        assert_eq!(report["services"][s]["restarts"], 0, "{s}: {report}");
        assert_eq!(report["services"][s]["final"], "Finished", "{s}: {report}");
    }
    let camera = &report["services"]["camera"]["info"];
    assert_eq!(camera["dataset_kind"], "image_folder", "{report}");
    assert_eq!(
        camera["calibration_source"], "config [camera.intrinsics]",
        "{report}"
    );
    // Lockstep: the wait for local mapping after each frame is its own summary, one sample
    // per tracked frame beside the tracker's own time.
    let t = &report["tracking"];
    let tracked = t["frames_tracked"].as_u64();
    assert!(tracked.is_some_and(|n| n > 0), "{report}");
    assert_eq!(t["time_ms"]["count"].as_u64(), tracked, "{report}");
    assert_eq!(
        t["lockstep_mapping_wait_ms"]["count"].as_u64(),
        tracked,
        "{report}"
    );
    let tum = std::fs::read_to_string(tmp.path().join("out/trajectory.tum")).unwrap();
    let poses = tum
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .count();
    assert!(
        poses >= FRAMES - 2,
        "{poses} poses of {FRAMES} frames: {report}"
    );
    drop(run);
    it::assert_no_processes(&run_id);
}

#[test]
fn image_folder_without_any_calibration_is_bad_input_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("images");
    image_folder(&data);
    let cfg = write_config(tmp.path(), &data, "");
    let run_id = it::test_run_id("nocalib");
    let mut run = it::SolRun::start(&cfg, &run_id, &["--mode", "lockstep"]);
    // Well before the consumers' calibration timeout (ipc.camera_info_timeout_ms, 30 s).
    let code = run.wait(Duration::from_secs(20));
    let report = run.report();
    assert_eq!(code, Some(2), "{report}");
    assert_eq!(report["exit"]["reason"], "bad_input", "{report}");
    drop(run);
    it::assert_no_processes(&run_id);
}
