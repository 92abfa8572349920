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
    run_with(root, n, TrackerParams::default(), |_| 1.0)
}

/// Tracks `n` frames with dataset depth × `depth_scale(seq)`.
fn run_with(
    root: &std::path::Path,
    n: usize,
    params: TrackerParams,
    depth_scale: impl Fn(u64) -> f32,
) -> (Trajectory, Vec<TrackingState>) {
    let opts = OpenOptions {
        format: OutputFormat::Gray8,
        depth: true,
        ..Default::default()
    };
    let mut src = open_dataset(root, &opts).unwrap();
    let cam = src.info().camera.unwrap();
    let mut tracker = Tracker::new(cam, params).unwrap();
    let mut frame = Frame::default();
    let mut traj = Trajectory::default();
    let mut states = Vec::new();
    let mut scaled = Vec::new();
    for _ in 0..n {
        assert!(src.read_next(&mut frame).unwrap());
        let (w, h) = (frame.width as usize, frame.height as usize);
        let image = GrayImageView::new(&frame.pixels, w, h).unwrap();
        let k = depth_scale(frame.seq);
        scaled.clear();
        scaled.extend(frame.depth.iter().map(|z| z * k));
        let depth = DepthView::new(&scaled, w, h).unwrap();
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

/// ATE RMSE of `traj` against the dataset's ground truth.
fn ate(root: &std::path::Path, traj: &Trajectory, alignment: sol_metrics::Alignment) -> f64 {
    let gt = open_dataset(root, &OpenOptions::default())
        .unwrap()
        .info()
        .load_ground_truth()
        .unwrap()
        .unwrap();
    let opts = sol_metrics::TrajEvalOptions {
        alignment,
        ..Default::default()
    };
    sol_metrics::evaluate_trajectory(
        &gt.timestamps,
        &gt.poses,
        &traj.timestamps,
        &traj.poses,
        &opts,
    )
    .unwrap()
    .ate_rmse_m
}

/// Pseudo depth whose scale drifts (×1 at the start to ×2.5 after 150 frames): with the depth
/// rescaled to the map at each keyframe the map keeps one scale and the trajectory stays
/// accurate up to one similarity; taking the depth as given makes the trajectory's scale drift.
#[test]
fn depth_scale_drift_is_absorbed_by_scale_alignment() {
    let Some(root) = dataset() else {
        return;
    };
    let n = 150;
    let jump = |seq: u64| 1.0 + seq as f32 / 100.0;
    let aligned = TrackerParams::default();
    assert_eq!(aligned.depth_scale_align, 1.0);
    let (a, _) = run_with(&root, n, aligned.clone(), jump);
    let raw = TrackerParams {
        depth_scale_align: 0.0,
        ..aligned
    };
    let (b, _) = run_with(&root, n, raw, jump);
    let (ea, eb) = (
        ate(&root, &a, sol_metrics::Alignment::Sim3),
        ate(&root, &b, sol_metrics::Alignment::Sim3),
    );
    eprintln!("ATE(Sim3) with drifting depth scale: aligned {ea:.4} m, as given {eb:.4} m");
    assert_eq!(a.len(), n);
    assert!(
        ea < 0.03 && ea < 0.7 * eb,
        "aligned {ea:.4} m, as given {eb:.4} m"
    );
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
    let ate = ate(&root, &a, sol_metrics::Alignment::Se3);
    eprintln!("ATE(SE3) over {n} frames: {ate:.4} m");
    assert!(ate < 0.03, "ATE {ate:.4} m");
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
