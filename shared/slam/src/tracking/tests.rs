//! Tracker tests on real data: the first frames of 7-Scenes redkitchen with dataset depth.
//!
//! The data folder is `$SOL_SHARED/data/7scenes-redkitchen` (default `<workspace>/../shared`);
//! the tests are skipped with a message when it is absent.

use super::*;
use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions, OutputFormat, Trajectory};
use std::path::PathBuf;

fn dataset() -> Option<PathBuf> {
    let shared = std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"));
    let p = shared.join("data/7scenes-redkitchen");
    if p.join("associations.txt").exists() {
        Some(p)
    } else {
        eprintln!("skipping: {} not found", p.display());
        None
    }
}

/// Tracks `n` frames with dataset depth; returns the trajectory and the final state.
fn run(root: &std::path::Path, n: usize) -> (Trajectory, Vec<TrackingState>) {
    let opts = OpenOptions {
        format: OutputFormat::Gray8,
        depth: true,
        ..Default::default()
    };
    let mut src = open_dataset(root, &opts).unwrap();
    let cam = src.info().camera.unwrap();
    let mut tracker = Tracker::new(cam, TrackerParams::default()).unwrap();
    let mut frame = Frame::default();
    let mut traj = Trajectory::default();
    let mut states = Vec::new();
    for _ in 0..n {
        assert!(src.read_next(&mut frame).unwrap());
        let (w, h) = (frame.width as usize, frame.height as usize);
        let image = GrayImageView::new(&frame.pixels, w, h).unwrap();
        let depth = DepthView::new(&frame.depth, w, h).unwrap();
        let r = tracker
            .track(frame.seq, frame.timestamp, &image, Some(&depth), None)
            .unwrap();
        states.push(r.state);
        if let Some(p) = r.pose {
            traj.push(frame.timestamp, p);
        }
    }
    (traj, states)
}

#[test]
fn rgbd_150_frames_accurate_and_deterministic() {
    let Some(root) = dataset() else {
        return;
    };
    let n = 150;
    let (a, states) = run(&root, n);
    assert!(states.iter().all(|s| *s == TrackingState::Ok), "{states:?}");
    assert_eq!(a.len(), n);
    let gt = open_dataset(&root, &OpenOptions::default())
        .unwrap()
        .info()
        .load_ground_truth()
        .unwrap()
        .unwrap();
    let opts = sol_metrics::TrajEvalOptions::default();
    let rep =
        sol_metrics::evaluate_trajectory(&gt.timestamps, &gt.poses, &a.timestamps, &a.poses, &opts)
            .unwrap();
    eprintln!("ATE(SE3) over {n} frames: {:.4} m", rep.ate_rmse_m);
    assert!(rep.ate_rmse_m < 0.03, "ATE {:.4} m", rep.ate_rmse_m);
    // Lockstep mode: a second run gives the same trajectory bit for bit.
    let (b, _) = run(&root, n);
    assert_eq!(a, b, "lockstep runs differ");
}

#[test]
fn frame_without_depth_does_not_initialise() {
    let Some(root) = dataset() else {
        return;
    };
    let mut src = open_dataset(
        &root,
        &OpenOptions {
            format: OutputFormat::Gray8,
            ..Default::default()
        },
    )
    .unwrap();
    let cam = src.info().camera.unwrap();
    let mut tracker = Tracker::new(cam, TrackerParams::default()).unwrap();
    let mut frame = Frame::default();
    assert!(src.read_next(&mut frame).unwrap());
    let image = GrayImageView::new(&frame.pixels, 640, 480).unwrap();
    let r = tracker
        .track(0, frame.timestamp, &image, None, None)
        .unwrap();
    assert!(r.pose.is_none());
    assert_eq!(r.state, TrackingState::NotInitialised);
    assert!(tracker.needs_depth());
    // Wrong image size is a typed error, not a panic.
    let small = GrayImageView::new(&frame.pixels[..320 * 240], 320, 240).unwrap();
    assert!(matches!(
        tracker.track(1, 0.0, &small, None, None),
        Err(SlamError::ImageSize { .. })
    ));
}
