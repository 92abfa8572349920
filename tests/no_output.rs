//! A run that produces nothing useful says so: an RGB-D sequence whose depth is all zero
//! reaches the end of its stream with every service healthy, but no frame can initialise a map.
//! `sol run` must exit with code 3 ("no_output"), name the empty depth in `report.json`, and
//! never end "ok" with 0 poses.

use sol_integration_tests as it;
use std::time::Duration;

const FRAMES: usize = 12;

/// A TUM-layout copy of the first `FRAMES` frames of 7-Scenes (colour linked, camera.toml
/// copied) with every depth PNG replaced by zeros.
fn zero_depth_dataset(dir: &std::path::Path) {
    let src = it::shared_dir().join("data/7scenes-redkitchen");
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    std::fs::copy(src.join("camera.toml"), dir.join("camera.toml")).unwrap();
    let assoc = std::fs::read_to_string(src.join("associations.txt")).unwrap();
    let lines: Vec<&str> = assoc
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .take(FRAMES)
        .collect();
    let zeros = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(640, 480);
    for l in &lines {
        let f: Vec<&str> = l.split_whitespace().collect();
        std::os::unix::fs::symlink(src.join(f[1]), dir.join(f[1])).unwrap();
        zeros.save(dir.join(f[3])).unwrap();
    }
    std::fs::write(dir.join("associations.txt"), lines.join("\n") + "\n").unwrap();
}

#[test]
fn all_zero_depth_ends_with_no_output_not_ok() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("zero-depth");
    zero_depth_dataset(&data);
    let out = tmp.path().join("out");
    let cfg = tmp.path().join("config.toml");
    std::fs::write(
        &cfg,
        format!(
            "[run]\nshared_dir = {:?}\ndataset = {:?}\nout_dir = {:?}\nservices = [\"camera\", \"slam\"]\n\
             adapt = false\n[camera]\npublish_depth = true\n",
            it::shared_dir().display().to_string(),
            data.display().to_string(),
            out.display().to_string(),
        ),
    )
    .unwrap();
    let run_id = it::test_run_id("nooutput");
    let mut run = it::SolRun::start(&cfg, &run_id, &["--mode", "lockstep"]);
    let code = run.wait(Duration::from_secs(60));
    let report = run.report();
    assert_eq!(
        code,
        Some(3),
        "a run without any pose must not end ok: {report}"
    );
    assert_eq!(report["exit"]["reason"], "no_output", "{report}");
    let detail = report["exit"]["detail"].as_str().unwrap_or_default();
    assert!(detail.contains("no pose"), "{detail}");
    assert!(
        detail.contains("depth"),
        "the detail should name the empty depth: {detail}"
    );
    assert_eq!(report["outcome"]["poses"], 0, "{report}");
    assert_eq!(report["outcome"]["useful"], false, "{report}");
    assert_eq!(
        report["outcome"]["frames_depth_empty"].as_u64(),
        Some(FRAMES as u64),
        "{report}"
    );
    it::assert_no_processes(&run_id);
    it::assert_no_shm(&run_id);
}
