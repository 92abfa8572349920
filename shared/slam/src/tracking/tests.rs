//! Tracker tests on real data: the first frames of 7-Scenes redkitchen with dataset depth.
//!
//! The data folder is `$SOL_SHARED/data/7scenes-redkitchen` (default `<workspace>/../shared`);
//! the tests are skipped with a message when it is absent.

use super::*;
use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions, OutputFormat, Trajectory};
use std::path::PathBuf;

/// The dataset at `root` read as greyscale with depth, as the tracker tests track it.
pub(crate) fn open_gray_depth(root: &std::path::Path) -> sol_datasets::IndexedSource {
    let opts = OpenOptions {
        format: OutputFormat::Gray8,
        depth: true,
        ..Default::default()
    };
    open_dataset(root, &opts).unwrap()
}

/// The 7-Scenes redkitchen folder, or `None` (with a message) when it is absent.
pub(crate) fn dataset() -> Option<PathBuf> {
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
    let mut src = open_gray_depth(root);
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

/// ATE RMSE of `traj` against the dataset's ground truth (for the other tracking tests).
pub(crate) fn ate_of(
    root: &std::path::Path,
    traj: &Trajectory,
    alignment: sol_metrics::Alignment,
) -> f64 {
    ate(root, traj, alignment)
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
    assert_eq!(aligned.tracker.depth_scale_align, 1.0);
    let (a, _) = run_with(&root, n, aligned.clone(), jump);
    let raw = TrackerParams {
        tracker: crate::TrackerConfig {
            depth_scale_align: 0.0,
            ..aligned.tracker.clone()
        },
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

/// Feeds the first `n` frames of the dataset, replacing those for which `blank(seq)` holds by
/// a featureless image without depth (a covered lens); returns every result.
fn run_blanked(root: &std::path::Path, n: usize, blank: impl Fn(u64) -> bool) -> Vec<TrackResult> {
    run_blanked_with(root, n, TrackerParams::default(), blank)
}

/// [`run_blanked`] with `params`.
fn run_blanked_with(
    root: &std::path::Path,
    n: usize,
    params: TrackerParams,
    blank: impl Fn(u64) -> bool,
) -> Vec<TrackResult> {
    let mut src = open_gray_depth(root);
    let cam = src.info().camera.unwrap();
    let mut tracker = Tracker::new(cam, params).unwrap();
    let mut frame = Frame::default();
    let black = vec![0u8; 640 * 480];
    let mut out = Vec::new();
    for _ in 0..n {
        assert!(src.read_next(&mut frame).unwrap());
        let (w, h) = (frame.width as usize, frame.height as usize);
        let r = if blank(frame.seq) {
            let image = GrayImageView::new(&black, w, h).unwrap();
            tracker.track(frame.seq, frame.timestamp, &image, None, None)
        } else {
            let image = GrayImageView::new(&frame.pixels, w, h).unwrap();
            let depth = DepthView::new(&frame.depth, w, h).unwrap();
            tracker.track(frame.seq, frame.timestamp, &image, Some(&depth), None)
        };
        out.push(r.unwrap());
    }
    let c = tracker.counters();
    assert_eq!(c.frames, n as u64);
    out
}

/// Ground-truth camera-to-world pose of the frame at `t`.
fn gt_pose(root: &std::path::Path, t: f64) -> Isometry3<f64> {
    let gt = open_dataset(root, &OpenOptions::default())
        .unwrap()
        .info()
        .load_ground_truth()
        .unwrap()
        .unwrap();
    let i = gt
        .timestamps
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1 - t).abs().total_cmp(&(b.1 - t).abs()))
        .unwrap()
        .0;
    gt.poses[i]
}

/// Two covered frames (fewer than `lost_after_frames`): the map is kept, the third frame is
/// relocalised against the keyframes, and its pose agrees with the motion of the ground truth.
#[test]
fn short_loss_is_relocalised_in_the_same_map() {
    let Some(root) = dataset() else {
        return;
    };
    let r = run_blanked(&root, 60, |s| (40..42).contains(&s));
    for x in &r[40..42] {
        assert_eq!(x.state, TrackingState::RecentlyLost);
        assert!(x.pose.is_none());
        assert_eq!(x.quality.source, PoseSource::None);
    }
    let back = &r[42];
    assert_eq!(back.quality.source, PoseSource::Relocalised, "{back:?}");
    assert!(back.quality.inliers >= 50 && back.quality.rmse_px < 3.0);
    assert!(r[43..].iter().all(|x| x.pose.is_some() && !x.initialised));
    // Relative motion 39 → 42 equals the ground truth's within 2 cm.
    let ts = |i: usize| r[i].pose.unwrap();
    let est = ts(39).inverse() * ts(42);
    let gt = gt_pose(&root, ts_of(&root, 39)).inverse() * gt_pose(&root, ts_of(&root, 42));
    let err = (est.translation.vector - gt.translation.vector).norm();
    assert!(err < 0.02, "relocalised pose off by {err:.3} m");
}

/// Timestamp of frame `i` of the dataset.
fn ts_of(root: &std::path::Path, i: usize) -> f64 {
    let mut src = open_dataset(root, &OpenOptions::default()).unwrap();
    let mut f = Frame::default();
    for _ in 0..=i {
        assert!(src.read_next(&mut f).unwrap());
    }
    f.timestamp
}

/// Covered for longer than `lost_after_frames` and `lost_after_s` (0 here): the map is
/// dropped, and the next frame with depth starts a new map placed by PnP against the last
/// tracked frame — the trajectory keeps the camera's motion over the gap instead of restarting
/// at the last pose.
#[test]
fn long_loss_starts_a_bridged_map_that_keeps_the_motion() {
    let Some(root) = dataset() else {
        return;
    };
    let params = TrackerParams {
        tracker: crate::TrackerConfig {
            lost_after_s: 0.0,
            ..Default::default()
        },
        ..TrackerParams::default()
    };
    let lost = params.tracker.lost_after_frames;
    let r = run_blanked_with(&root, 70, params, |s| (40..55).contains(&s));
    assert_eq!(r[40 + lost - 1].state, TrackingState::Lost);
    assert!(r[40..55].iter().all(|x| x.pose.is_none()));
    let back = &r[55];
    assert!(back.initialised);
    assert_eq!(back.quality.source, PoseSource::Bridged, "{back:?}");
    assert!(r[56..].iter().all(|x| x.pose.is_some()));
    let ts = |i: usize| r[i].pose.unwrap();
    let est = ts(39).inverse() * ts(55);
    let gt = gt_pose(&root, ts_of(&root, 39)).inverse() * gt_pose(&root, ts_of(&root, 55));
    let moved = gt.translation.vector.norm();
    let err = (est.translation.vector - gt.translation.vector).norm();
    assert!(
        err < 0.02 && err < 0.5 * moved,
        "bridge off by {err:.3} m over a gap of {moved:.3} m"
    );
}

/// Covered for 15 frames (0.5 s): more than `lost_after_frames`, less than `lost_after_s`
/// (3 s, ORB-SLAM3's window). Late in the sequence, in a map of more than 10 keyframes, the
/// map is kept and every covered frame is recently lost; the first uncovered frame
/// relocalises in the same map, with no new map, and its pose agrees with the motion of the
/// ground truth across the gap. Early, in a map of a few keyframes (cheap to rebuild), the
/// tracker gives the map up after `lost_after_frames` as before.
#[test]
fn a_loss_shorter_than_lost_after_s_keeps_the_map() {
    let Some(root) = dataset() else {
        return;
    };
    let params = TrackerParams::default();
    let lost = params.tracker.lost_after_frames;
    assert!(params.tracker.lost_after_s >= 1.0 && lost < 15);
    let r = run_blanked_with(&root, 230, params.clone(), |s| (200..215).contains(&s));
    for x in &r[200..215] {
        assert_eq!(x.state, TrackingState::RecentlyLost, "{x:?}");
        assert!(x.pose.is_none() && !x.initialised);
    }
    let back = &r[215];
    assert_eq!(back.quality.source, PoseSource::Relocalised, "{back:?}");
    assert!(!back.initialised);
    assert!(r[216..].iter().all(|x| x.pose.is_some() && !x.initialised));
    let ts = |i: usize| r[i].pose.unwrap();
    let est = ts(199).inverse() * ts(215);
    let gt = gt_pose(&root, ts_of(&root, 199)).inverse() * gt_pose(&root, ts_of(&root, 215));
    let err = (est.translation.vector - gt.translation.vector).norm();
    assert!(err < 0.02, "relocalised pose off by {err:.3} m");
    let early = run_blanked_with(&root, 60, params, |s| (40..55).contains(&s));
    assert_eq!(early[40 + lost - 1].state, TrackingState::Lost);
}

/// A tracker "crashes" after frame 79: its map is encoded, decoded into a fresh tracker (as a
/// restarted SLAM service does), and the next frame is relocalised against the restored map —
/// in the same world frame, so the trajectory has no offset: frames 80.. agree with an
/// uninterrupted tracker's poses within 2 cm.
#[test]
fn restored_map_is_relocalised_without_an_offset() {
    let Some(root) = dataset() else {
        return;
    };
    let mut src = open_gray_depth(&root);
    let cam = src.info().camera.unwrap();
    let mut whole = Tracker::new(cam, TrackerParams::default()).unwrap();
    let mut frames = Vec::new();
    for _ in 0..110 {
        let mut f = Frame::default();
        assert!(src.read_next(&mut f).unwrap());
        frames.push(f);
    }
    let track = |t: &mut Tracker, f: &Frame| {
        let (w, h) = (f.width as usize, f.height as usize);
        let image = GrayImageView::new(&f.pixels, w, h).unwrap();
        let depth = DepthView::new(&f.depth, w, h).unwrap();
        t.track(f.seq, f.timestamp, &image, Some(&depth), None)
            .unwrap()
    };
    let mut last_pose = None;
    let mut bytes = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let r = track(&mut whole, f);
        if i == 79 {
            whole.wait_for_mapping().unwrap();
            let n = whole.encode_map(&mut bytes).unwrap();
            assert!(n >= 5, "{n} keyframes by frame 79");
            last_pose = r.pose;
            break;
        }
    }
    let restored_map = crate::map::Map::decode(&bytes).unwrap();
    let mut restarted = Tracker::new(cam, TrackerParams::default()).unwrap();
    let info = restarted
        .restore_map(restored_map, last_pose)
        .unwrap()
        .expect("a map with keyframes");
    assert!(info.keyframes >= 5 && info.points > 200, "{info:?}");
    let mut fresh = Tracker::new(cam, TrackerParams::default()).unwrap();
    let empty = fresh.restore_map(crate::map::Map::new(1.2, 8), None);
    assert!(matches!(empty, Ok(None)), "an empty map is ignored");
    assert_eq!(fresh.state(), TrackingState::NotInitialised);
    for f in &frames[80..] {
        let a = track(&mut whole, f);
        let b = track(&mut restarted, f);
        if f.seq == 80 {
            assert_eq!(b.quality.source, PoseSource::Relocalised, "{b:?}");
            assert!(!b.initialised, "no new map after a restore");
        }
        let (pa, pb) = (a.pose.unwrap(), b.pose.expect("restarted tracker posed"));
        let d = (pa.translation.vector - pb.translation.vector).norm();
        assert!(d < 0.02, "frame {}: restarted tracker {d:.3} m off", f.seq);
    }
    assert_eq!(restarted.counters().new_maps, 0);
    // Restoring into a tracker that has started is refused.
    let mut bytes2 = Vec::new();
    whole.encode_map(&mut bytes2).unwrap();
    let again = crate::map::Map::decode(&bytes2).unwrap();
    assert!(matches!(
        restarted.restore_map(again, None),
        Err(SlamError::Restore(_))
    ));
}

/// Tracks the first `n` frames, setting the previous frame's inlier count to `prev_inliers`
/// (when given) before each frame after the 10th; returns the counters.
fn run_with_prev_inliers(
    root: &std::path::Path,
    n: usize,
    params: TrackerParams,
    prev_inliers: Option<usize>,
) -> TrackCounters {
    let mut src = open_gray_depth(root);
    let mut tracker = Tracker::new(src.info().camera.unwrap(), params).unwrap();
    let mut frame = Frame::default();
    for i in 0..n {
        assert!(src.read_next(&mut frame).unwrap());
        let (w, h) = (frame.width as usize, frame.height as usize);
        let image = GrayImageView::new(&frame.pixels, w, h).unwrap();
        let depth = DepthView::new(&frame.depth, w, h).unwrap();
        if let (Some(p), true) = (prev_inliers, i >= 10) {
            tracker.prev_inliers = p;
        }
        let r = tracker
            .track(frame.seq, frame.timestamp, &image, Some(&depth), None)
            .unwrap();
        assert!(r.pose.is_some(), "frame {i} lost");
    }
    tracker.counters()
}

#[test]
fn inlier_collapse_sends_the_motion_model_pose_to_the_check() {
    let Some(root) = dataset() else { return };
    let n = 30;
    let plain = run_with_prev_inliers(&root, n, TrackerParams::default(), None);
    // Every frame after the 10th looks like a collapse from 100 000 inliers.
    let collapsed = run_with_prev_inliers(&root, n, TrackerParams::default(), Some(100_000));
    let off = TrackerParams {
        tracker: crate::TrackerConfig {
            verify_inlier_drop: 0.0,
            ..Default::default()
        },
        ..TrackerParams::default()
    };
    let collapsed_off = run_with_prev_inliers(&root, n, off, Some(100_000));
    assert!(
        collapsed.motion_checks >= plain.motion_checks + 15,
        "checks with a collapse {} vs without {}",
        collapsed.motion_checks,
        plain.motion_checks
    );
    assert_eq!(collapsed_off.motion_checks, plain.motion_checks);
}

/// A stalled tracker: frames 101..=130 (1 s) never reach it. The frame after the gap is not
/// extrapolated by a one-frame velocity over 30 frames (no motion-model pose); it is placed by
/// the reference keyframe's or a relocalisation's PnP in the same map, no new map starts, and
/// every pose after the gap agrees with an uninterrupted tracker's within 2 cm.
#[test]
fn a_stall_is_tracked_across_in_the_same_map() {
    let Some(root) = dataset() else {
        return;
    };
    let mut src = open_gray_depth(&root);
    let cam = src.info().camera.unwrap();
    let mut whole = Tracker::new(cam, TrackerParams::default()).unwrap();
    let mut stalled = Tracker::new(cam, TrackerParams::default()).unwrap();
    let mut frame = Frame::default();
    for _ in 0..160 {
        assert!(src.read_next(&mut frame).unwrap());
        let (w, h) = (frame.width as usize, frame.height as usize);
        let image = GrayImageView::new(&frame.pixels, w, h).unwrap();
        let depth = DepthView::new(&frame.depth, w, h).unwrap();
        let a = whole
            .track(frame.seq, frame.timestamp, &image, Some(&depth), None)
            .unwrap();
        if (101..=130).contains(&frame.seq) {
            continue;
        }
        let b = stalled
            .track(frame.seq, frame.timestamp, &image, Some(&depth), None)
            .unwrap();
        if frame.seq == 131 {
            assert_ne!(b.quality.source, PoseSource::MotionModel, "{b:?}");
        }
        let (pa, pb) = (a.pose.unwrap(), b.pose.expect("stalled tracker posed"));
        let d = (pa.translation.vector - pb.translation.vector).norm();
        assert!(
            d < 0.02,
            "frame {}: {d:.3} m off the uninterrupted tracker",
            frame.seq
        );
    }
    assert_eq!(stalled.counters().new_maps, 0);
    assert_eq!(stalled.counters().frames_without_pose, 0);
}

/// The gap ratio that decides whether the constant velocity may be extrapolated.
#[test]
fn gap_ratio_of_the_time_since_the_last_frame() {
    use super::motion::gap_ratio;
    assert_eq!(gap_ratio(0.1, 0.02), 5.0);
    assert_eq!(gap_ratio(0.1, 0.0), 1.0, "unknown velocity span");
    assert_eq!(gap_ratio(-0.1, 0.02), 1.0, "time going backwards");
}

/// Relocalisation also tries the keyframes nearest to the last pose: in a map of 30
/// keyframes along a line, with the newest as reference, a camera last seen beside the third
/// keyframe gets that keyframe (and its neighbours) as candidates, which neither the
/// covisible nor the recent keyframes would have offered.
#[test]
fn relocalisation_candidates_include_the_keyframes_near_the_last_pose() {
    let cam = PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
    let mut t = Tracker::new(cam, TrackerParams::default()).unwrap();
    let ids: Vec<KeyFrameId> = {
        let mut map = t.map.lock().unwrap();
        (0..30)
            .map(|i| {
                let centre = nalgebra::Vector3::new(i as f64 * 0.5, 0.0, 0.0);
                map.add_keyframe(crate::map::KeyFrame {
                    id: 0,
                    frame_seq: i * 10,
                    timestamp: i as f64,
                    pose_cw: Isometry3::translation(-centre.x, -centre.y, -centre.z),
                    keypoints: Vec::new(),
                    descriptors: Vec::new(),
                    depth: Vec::new(),
                    map_points: Vec::new(),
                    covisibility: std::collections::BTreeMap::new(),
                    parent: None,
                })
            })
            .collect()
    };
    t.reference_kf = ids.last().copied();
    t.last.pose_cw = Isometry3::translation(-1.05, 0.0, -0.1);
    let map = t.map.clone();
    let map = map.lock().unwrap();
    t.candidate_keyframes(&map);
    assert!(t.reloc_kfs.contains(&ids[2]), "{:?}", t.reloc_kfs);
    assert!(t.reloc_kfs.contains(&ids[0]) && t.reloc_kfs.contains(&ids[4]));
    let mut seen = t.reloc_kfs.clone();
    seen.sort_unstable();
    seen.dedup();
    assert_eq!(seen.len(), t.reloc_kfs.len(), "each candidate once");
    assert!(t.reloc_kfs.len() <= 1 + 10 + 8 + 10);
}

/// Runs `n` frames with `params`, timing each `track` call from outside; returns the results
/// with that wall time (s).
fn run_timed(root: &std::path::Path, n: usize, params: TrackerParams) -> Vec<(TrackResult, f64)> {
    let mut src = open_gray_depth(root);
    let cam = src.info().camera.unwrap();
    let mut tracker = Tracker::new(cam, params).unwrap();
    let mut frame = Frame::default();
    let mut out = Vec::new();
    for _ in 0..n {
        assert!(src.read_next(&mut frame).unwrap());
        let (w, h) = (frame.width as usize, frame.height as usize);
        let image = GrayImageView::new(&frame.pixels, w, h).unwrap();
        let depth = DepthView::new(&frame.depth, w, h).unwrap();
        let t0 = Instant::now();
        let r = tracker
            .track(frame.seq, frame.timestamp, &image, Some(&depth), None)
            .unwrap();
        out.push((r, t0.elapsed().as_secs_f64()));
    }
    out
}

/// In lockstep the wait for local mapping is measured apart from the tracker's own time: the
/// two add up to at most the call's wall time (were the wait inside `tracking_s` it would count
/// twice and exceed it on every keyframe frame, where local BA runs), every keyframe frame
/// waited, and a realtime tracker never waits.
#[test]
fn lockstep_mapping_wait_is_not_tracking_time() {
    let Some(root) = dataset() else {
        return;
    };
    let n = 40;
    let lockstep = run_timed(&root, n, TrackerParams::default());
    let mut keyframes = 0;
    for (r, wall) in &lockstep {
        assert!(
            r.tracking_s + r.mapping_wait_s <= *wall,
            "frame {}: tracking {} + wait {} > call {wall}",
            r.seq,
            r.tracking_s,
            r.mapping_wait_s
        );
        let stages = r.timings.extract_s + r.timings.prepare_s + r.timings.pose_s;
        assert!(stages <= r.tracking_s, "frame {}", r.seq);
        if r.keyframe_event.is_some() {
            keyframes += 1;
            assert!(r.mapping_wait_s > 0.0, "frame {}", r.seq);
        }
    }
    assert!(keyframes >= 2, "{keyframes} keyframes");
    let realtime = TrackerParams {
        lockstep: false,
        ..TrackerParams::default()
    };
    let rt = run_timed(&root, 10, realtime);
    assert!(rt.iter().all(|(r, _)| r.mapping_wait_s == 0.0));
}

/// Largest entry of `T_a⁻¹ T_b − I`: 0 for the same pose.
fn pose_gap(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    ((a.inverse() * b).to_homogeneous() - nalgebra::Matrix4::identity()).amax()
}

/// Every posed frame carries its pose relative to its reference keyframe; a frame that became
/// a keyframe is referenced to itself, so its final pose is its keyframe's pose after local
/// BA, and the final keyframe-relative trajectory moves the frames BA corrected after they
/// were published (and only by what BA did: a keyframe frame's final pose is its keyframe's).
#[test]
fn final_poses_follow_their_keyframes_through_local_ba() {
    let Some(root) = dataset() else {
        return;
    };
    let mut src = open_gray_depth(&root);
    let cam = src.info().camera.unwrap();
    let mut tracker = Tracker::new(cam, TrackerParams::default()).unwrap();
    let mut frame = Frame::default();
    let mut posed = Vec::new();
    for _ in 0..120 {
        assert!(src.read_next(&mut frame).unwrap());
        let (w, h) = (frame.width as usize, frame.height as usize);
        let image = GrayImageView::new(&frame.pixels, w, h).unwrap();
        let depth = DepthView::new(&frame.depth, w, h).unwrap();
        let r = tracker
            .track(frame.seq, frame.timestamp, &image, Some(&depth), None)
            .unwrap();
        if let Some(p) = r.pose {
            let reference = r.reference.expect("a posed frame has a reference keyframe");
            posed.push((p, reference, r.keyframe_event.is_some() || r.initialised));
        }
    }
    tracker.wait_for_mapping().unwrap();
    assert_eq!(posed.len(), 120);
    let map = tracker.map();
    let (mut keyframes, mut moved) = (0, 0);
    for (published, reference, is_kf) in &posed {
        let fin = tracker.final_pose(reference).unwrap().expect("map kept");
        if *is_kf {
            keyframes += 1;
            // A keyframe frame is its own reference: relative pose identity.
            assert!(pose_gap(&reference.t_frame_keyframe, &Isometry3::identity()) < 1e-9);
            let kf_cw = map
                .lock()
                .unwrap()
                .keyframe_pose(reference.keyframe)
                .unwrap();
            assert!(pose_gap(&fin, &kf_cw.inverse()) < 1e-9);
            moved += usize::from(pose_gap(&fin, published) > 1e-6);
        }
    }
    eprintln!("keyframe frames {keyframes}, moved by local BA after publication {moved}");
    assert!(keyframes >= 3, "{keyframes} keyframes");
    assert!(moved >= 1, "local BA moved no published keyframe pose");
}
