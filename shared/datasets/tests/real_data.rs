//! Readers on the real sample data in `$SOL_SHARED` (default `<workspace>/../shared`).

use sol_datasets::*;
use std::path::PathBuf;

fn shared() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
}

fn data(name: &str) -> PathBuf {
    shared().join("data").join(name)
}

#[test]
fn tum_7scenes_frames_depth_calibration_and_seek() {
    let root = data("7scenes-redkitchen");
    let opts = OpenOptions {
        depth: true,
        ..Default::default()
    };
    let mut src = open_dataset(&root, &opts).unwrap();
    let info = src.info().clone();
    assert_eq!(info.kind, DatasetKind::Tum);
    assert_eq!(info.frames, 1000);
    assert_eq!(info.depth_factor, 1000.0);
    assert!((info.rate_hz - 30.0).abs() < 1e-9);
    assert_eq!(
        info.calibration,
        CalibrationOrigin::DatasetFile(root.join("camera.toml"))
    );
    let cam = info.camera.unwrap();
    assert_eq!(
        (cam.fx, cam.cx, cam.width, cam.height),
        (585.0, 320.0, 640, 480)
    );

    let mut f = Frame::default();
    assert!(src.read_next(&mut f).unwrap());
    assert_eq!(
        (f.seq, f.width, f.height, f.format),
        (0, 640, 480, PixelFormat::Rgb8)
    );
    assert_eq!(f.pixels.len(), 640 * 480 * 3);
    assert!((f.timestamp - 1305031102.0).abs() < 1e-6);
    assert_eq!(f.depth.len(), 640 * 480);
    let valid: Vec<f32> = f.depth.iter().copied().filter(|&d| d > 0.0).collect();
    assert!(valid.len() > 640 * 480 / 2, "{} valid depths", valid.len());
    let mean = valid.iter().sum::<f32>() / valid.len() as f32;
    assert!(
        (0.5..5.0).contains(&mean),
        "mean depth {mean} m (mm read as metres?)"
    );
    // The buffers are reused: no reallocation for the next frame.
    let (pp, dp) = (f.pixels.as_ptr(), f.depth.as_ptr());
    assert!(src.read_next(&mut f).unwrap());
    assert_eq!(f.seq, 1);
    assert_eq!((pp, dp), (f.pixels.as_ptr(), f.depth.as_ptr()));

    src.seek(500).unwrap();
    assert_eq!(src.position(), 500);
    let g = src.next_frame().unwrap().unwrap();
    assert_eq!(g.seq, 500);
    assert!((g.timestamp - (1305031102.0 + 500.0 / 30.0)).abs() < 1e-5);
    src.seek(1000).unwrap();
    assert!(src.next_frame().unwrap().is_none());
    assert!(matches!(
        src.seek(1001),
        Err(DatasetError::SeekOutOfRange { .. })
    ));

    let gt = info.load_ground_truth().unwrap().unwrap();
    assert_eq!(gt.len(), 1000);
}

#[test]
fn tum_gray_output_matches_luma() {
    let root = data("7scenes-redkitchen");
    let mut rgb = open_dataset(&root, &OpenOptions::default()).unwrap();
    let mut gray = open_dataset(
        &root,
        &OpenOptions {
            format: OutputFormat::Gray8,
            ..Default::default()
        },
    )
    .unwrap();
    let a = rgb.next_frame().unwrap().unwrap();
    let b = gray.next_frame().unwrap().unwrap();
    assert_eq!(b.format, PixelFormat::Gray8);
    assert!(!b.has_depth());
    assert_eq!(b.pixels.len(), 640 * 480);
    for i in (0..640 * 480).step_by(997) {
        let (r, g, bl) = (
            a.pixels[3 * i] as f64,
            a.pixels[3 * i + 1] as f64,
            a.pixels[3 * i + 2] as f64,
        );
        let y = 0.299 * r + 0.587 * g + 0.114 * bl;
        assert!((b.pixels[i] as f64 - y).abs() <= 1.5, "pixel {i}");
    }
}

#[test]
fn kitti_odometry_07() {
    let root = data("kitti-odometry-07");
    let mut src = open_dataset(&root, &OpenOptions::default()).unwrap();
    let info = src.info().clone();
    assert_eq!(info.kind, DatasetKind::KittiOdometry);
    assert_eq!(info.frames, 160);
    let cam = info.camera.unwrap();
    assert_eq!(
        (cam.fx, cam.fy, cam.cx, cam.cy),
        (707.0912, 707.0912, 601.8873, 183.1104)
    );
    assert_eq!((cam.width, cam.height), (1226, 370));
    assert!(
        matches!(info.calibration, CalibrationOrigin::DatasetFile(ref p) if p.ends_with("calib.txt"))
    );
    assert!((info.rate_hz - 10.0).abs() < 0.5, "{}", info.rate_hz);
    let f = src.next_frame().unwrap().unwrap();
    assert_eq!(
        (f.format, f.width, f.height),
        (PixelFormat::Gray8, 1226, 370)
    );
    let gt = info.load_ground_truth().unwrap().unwrap();
    assert_eq!(gt.len(), 160);
    assert!((gt.timestamps[1] - 0.1038752).abs() < 1e-9);
    // Depth was asked for but KITTI odometry has none: a clear error.
    let e = open_dataset(
        &root,
        &OpenOptions {
            depth: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(matches!(e, DatasetError::Missing { .. }), "{e}");
}

#[test]
fn kitti_raw_tiny_with_lidar_depth() {
    let root = data("kitti-raw-tiny");
    let mut src = open_dataset(
        &root,
        &OpenOptions {
            depth: true,
            ..Default::default()
        },
    )
    .unwrap();
    let info = src.info().clone();
    assert_eq!(info.kind, DatasetKind::KittiRaw);
    assert_eq!(info.frames, 7);
    let cam = info.camera.unwrap();
    assert_eq!((cam.fx, cam.width, cam.height), (721.5377, 1242, 375));
    let f = src.next_frame().unwrap().unwrap();
    assert_eq!(f.format, PixelFormat::Rgb8);
    assert_eq!(f.depth.len(), 1242 * 375);
    let valid = f.depth.iter().filter(|&&d| d > 0.0).count() as f64 / f.depth.len() as f64;
    assert!((0.02..0.08).contains(&valid), "valid fraction {valid}");
    let max = f.depth.iter().copied().fold(0.0f32, f32::max);
    assert!((20.0..120.0).contains(&max), "max LiDAR depth {max}");
    let gt = info.load_ground_truth().unwrap().unwrap();
    assert!(gt.len() >= 7);
    assert!((gt.timestamps[0] - f.timestamp).abs() < 1e-9);
}

#[test]
fn depth_png_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let depth: Vec<f32> = (0..64 * 48)
        .map(|i| {
            if i % 7 == 0 {
                0.0
            } else {
                0.1 + i as f32 * 1e-3
            }
        })
        .collect();
    let p = depth_png_path(dir.path(), 1305031102.0333333);
    assert!(p.ends_with("1305031102.033333.png"));
    write_depth_png(&p, 64, 48, &depth, PRED_DEPTH_SCALE, &mut Vec::new()).unwrap();
    let mut back = Vec::new();
    let dims = read_depth_png(&mut Decoder::default(), &p, PRED_DEPTH_SCALE, &mut back).unwrap();
    assert_eq!(dims, (64, 48));
    for (a, b) in depth.iter().zip(&back) {
        assert!((a - b).abs() <= 1.0 / 5000.0, "{a} {b}");
    }
    assert!(write_depth_png(&p, 64, 47, &depth, PRED_DEPTH_SCALE, &mut Vec::new()).is_err());
}

#[test]
fn euroc_micro_left_camera_and_lens() {
    let root = data("euroc-v101-micro");
    let mut src = open_dataset(&root, &OpenOptions::default()).unwrap();
    let info = src.info().clone();
    assert_eq!(info.kind, DatasetKind::Euroc);
    assert_eq!(info.frames, 95);
    assert!((info.rate_hz - 20.0).abs() < 0.1, "{}", info.rate_hz);
    let cam = info.camera.unwrap();
    assert_eq!((cam.width, cam.height, cam.fx), (752, 480, 458.654));
    assert_eq!(cam.distortion.k1, -0.28340811);
    assert_eq!(cam.distortion.p2, 1.76187114e-05);
    let mut f = Frame::default();
    assert!(src.read_next(&mut f).unwrap());
    assert_eq!((f.width, f.height), (752, 480));
    assert!(f.timestamp > 1.4e9, "{}", f.timestamp);
}
