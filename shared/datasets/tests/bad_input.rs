//! Constructed bad inputs: missing folders/index files, corrupt and truncated images.

use sol_datasets::*;
use std::path::{Path, PathBuf};

fn shared() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
}

/// A small TUM folder with 5 frames copied from 7-Scenes; returns its frame file names.
fn make_tum(dir: &Path, with_camera: bool) -> Vec<String> {
    let src = shared().join("data/7scenes-redkitchen");
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let mut rgb = String::from("# timestamp filename\n");
    let mut depth = String::new();
    let mut names = Vec::new();
    for i in 0..5 {
        let t = format!("{:.6}", 1305031102.0 + i as f64 / 30.0);
        let name = format!("rgb/{t}.jpg");
        std::fs::copy(src.join(&name), dir.join(&name)).unwrap();
        let dname = format!("depth/{t}.png");
        std::fs::copy(src.join(&dname), dir.join(&dname)).unwrap();
        rgb.push_str(&format!("{t} {name}\n"));
        // Depth stamps offset by 5 ms to exercise timestamp association.
        depth.push_str(&format!(
            "{:.6} {dname}\n",
            1305031102.005 + i as f64 / 30.0
        ));
        names.push(name);
    }
    std::fs::write(dir.join("rgb.txt"), rgb).unwrap();
    std::fs::write(dir.join("depth.txt"), depth).unwrap();
    if with_camera {
        std::fs::copy(src.join("camera.toml"), dir.join("camera.toml")).unwrap();
    }
    names
}

#[test]
fn missing_folder_names_the_path() {
    let e = open_dataset(
        Path::new("/nonexistent/sol-dataset"),
        &OpenOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(e, DatasetError::Missing { .. }));
    assert!(e.to_string().contains("/nonexistent/sol-dataset"), "{e}");
}

#[test]
fn missing_index_file_names_the_path() {
    let dir = tempfile::tempdir().unwrap();
    make_tum(dir.path(), true);
    std::fs::remove_file(dir.path().join("depth.txt")).unwrap();
    let e = open_dataset(
        dir.path(),
        &OpenOptions {
            depth: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("depth.txt"), "{e}");
    // KITTI without times.txt.
    let k = dir.path().join("kitti");
    std::fs::create_dir_all(k.join("sequences/07/image_0")).unwrap();
    std::fs::write(
        k.join("sequences/07/calib.txt"),
        "P0: 1 0 1 0 0 1 1 0 0 0 1 0\n",
    )
    .unwrap();
    let e = open_dataset(&k, &OpenOptions::default()).unwrap_err();
    assert!(
        matches!(e, DatasetError::Missing { .. }) && e.to_string().contains("times.txt"),
        "{e}"
    );
}

#[test]
fn associates_depth_by_timestamp_without_associations_file() {
    let dir = tempfile::tempdir().unwrap();
    make_tum(dir.path(), true);
    let mut src = open_dataset(
        dir.path(),
        &OpenOptions {
            depth: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(src.info().frames, 5);
    assert!(src.entries().iter().all(|e| e.depth.is_some()));
    let f = src.next_frame().unwrap().unwrap();
    assert!(f.has_depth());
    // With a tolerance below the 5 ms offset nothing is associated → depth mode fails clearly.
    let e = open_dataset(
        dir.path(),
        &OpenOptions {
            depth: true,
            max_time_diff: 0.001,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(matches!(e, DatasetError::Missing { .. }), "{e}");
}

#[test]
fn corrupt_and_truncated_frames_are_skippable() {
    let dir = tempfile::tempdir().unwrap();
    let names = make_tum(dir.path(), true);
    // Frame 1: truncated JPEG (first half of the file). Frame 3: not an image at all.
    let p1 = dir.path().join(&names[1]);
    let bytes = std::fs::read(&p1).unwrap();
    std::fs::write(&p1, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::write(dir.path().join(&names[3]), b"garbage, not a jpeg").unwrap();
    // Frame 4: deleted.
    std::fs::remove_file(dir.path().join(&names[4])).unwrap();
    let mut src = open_dataset(dir.path(), &OpenOptions::default()).unwrap();
    let mut f = Frame::default();
    let (mut good, mut bad) = (Vec::new(), Vec::new());
    loop {
        match src.read_next(&mut f) {
            Ok(true) => good.push(f.seq),
            Ok(false) => break,
            Err(e) => {
                assert!(e.is_frame_error(), "{e}");
                if let DatasetError::CorruptFrame { seq, ref path, .. } = e {
                    assert!(path.starts_with(dir.path()));
                    bad.push(seq);
                }
            }
        }
    }
    assert_eq!(good, vec![0, 2]);
    assert_eq!(bad, vec![1, 3, 4]);
}

#[test]
fn wrong_intrinsics_size_is_a_calibration_error() {
    let dir = tempfile::tempdir().unwrap();
    make_tum(dir.path(), false);
    std::fs::write(
        dir.path().join("camera.toml"),
        "fx = 585.0\nfy = 585.0\ncx = 160.0\ncy = 120.0\nwidth = 320\nheight = 240\n",
    )
    .unwrap();
    let e = open_dataset(dir.path(), &OpenOptions::default()).unwrap_err();
    assert!(
        matches!(e, DatasetError::CalibrationKey { key: "width", .. }),
        "{e}"
    );
    assert!(
        e.to_string().contains("camera.toml") && e.to_string().contains("640×480"),
        "{e}"
    );
}

#[test]
fn wrong_config_intrinsics_size_stops_the_run() {
    let dir = tempfile::tempdir().unwrap();
    make_tum(dir.path(), false);
    let cfg = sol_geometry::PinholeCamera::new(500.0, 500.0, 320.0, 200.0, 640, 400).unwrap();
    let opts = OpenOptions {
        config_camera: Some(cfg),
        ..Default::default()
    };
    let e = open_dataset(dir.path(), &opts).unwrap_err();
    assert!(
        matches!(e, DatasetError::ConfigCalibration { key: "height", .. }),
        "{e}"
    );
    assert!(e.to_string().contains("camera.intrinsics.height"), "{e}");
}

#[test]
fn partial_distortion_in_camera_toml_stops_the_run() {
    let dir = tempfile::tempdir().unwrap();
    make_tum(dir.path(), false);
    std::fs::write(
        dir.path().join("camera.toml"),
        "fx = 585.0\nfy = 585.0\ncx = 320.0\ncy = 240.0\nwidth = 640\nheight = 480\nk1 = 0.26\n",
    )
    .unwrap();
    let e = open_dataset(dir.path(), &OpenOptions::default()).unwrap_err();
    assert!(
        matches!(e, DatasetError::CalibrationKey { key: "k2", .. }),
        "{e}"
    );
    assert!(e.to_string().contains("camera.toml"), "{e}");
}

#[test]
fn config_camera_is_used_only_without_calibration_file() {
    let dir = tempfile::tempdir().unwrap();
    make_tum(dir.path(), false);
    let cfg = sol_geometry::PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
    let opts = OpenOptions {
        config_camera: Some(cfg),
        ..Default::default()
    };
    let src = open_dataset(dir.path(), &opts).unwrap();
    assert_eq!(src.info().calibration, CalibrationOrigin::Config);
    assert_eq!(src.info().camera.unwrap().fx, 500.0);
    assert_eq!(src.info().depth_factor, 5000.0);
    std::fs::copy(
        shared().join("data/7scenes-redkitchen/camera.toml"),
        dir.path().join("camera.toml"),
    )
    .unwrap();
    let src = open_dataset(dir.path(), &opts).unwrap();
    assert!(matches!(
        src.info().calibration,
        CalibrationOrigin::DatasetFile(_)
    ));
    assert_eq!(src.info().camera.unwrap().fx, 585.0);
    assert_eq!(src.info().depth_factor, 1000.0);
}

#[test]
fn image_folder_plays_at_its_rate() {
    let dir = tempfile::tempdir().unwrap();
    let src_dir = shared().join("data/kitti-odometry-07/sequences/07/image_0");
    for i in 0..3 {
        let n = format!("{i:06}.png");
        std::fs::copy(src_dir.join(&n), dir.path().join(&n)).unwrap();
    }
    let mut src = open_dataset(
        dir.path(),
        &OpenOptions {
            rate_hz: 4.0,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(src.info().kind, DatasetKind::ImageFolder);
    assert_eq!(src.info().calibration, CalibrationOrigin::None);
    src.seek(2).unwrap();
    let f = src.next_frame().unwrap().unwrap();
    assert_eq!((f.seq, f.timestamp), (2, 0.5));
    let empty = tempfile::tempdir().unwrap();
    assert!(matches!(
        open_dataset(empty.path(), &OpenOptions::default()),
        Err(DatasetError::UnknownLayout { .. })
    ));
}
