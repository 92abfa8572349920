//! End-to-end behaviour of the trajectory and depth metrics on constructed and real data.

use sol_datasets::{open_dataset, write_depth_png, FrameSource, OpenOptions, PRED_DEPTH_SCALE};
use sol_geometry::{Isometry3, Sim3, UnitQuaternion, Vector3};
use sol_metrics::*;
use std::path::PathBuf;

fn shared() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
}

fn curve(n: usize) -> (Vec<f64>, Vec<Isometry3<f64>>) {
    let t: Vec<f64> = (0..n).map(|i| i as f64 / 30.0).collect();
    let p = t
        .iter()
        .map(|&s| {
            Isometry3::new(
                Vector3::new(s.sin() * 3.0, s * 0.5, (2.0 * s).cos()),
                Vector3::new(0.1 * s, 0.3 * s.sin(), 0.0),
            )
        })
        .collect();
    (t, p)
}

#[test]
fn sim3_transformed_copy_has_zero_sim3_ate_only() {
    let (t, gt) = curve(200);
    let s = Sim3::new(
        UnitQuaternion::from_scaled_axis(Vector3::new(0.2, 1.0, -0.4)),
        Vector3::new(5.0, -1.0, 2.0),
        0.37,
    );
    let est: Vec<_> = gt.iter().map(|p| s.transform_pose(p)).collect();
    let opts = TrajEvalOptions {
        alignment: Alignment::Sim3,
        ..Default::default()
    };
    let r = evaluate_trajectory(&t, &gt, &t, &est, &opts).unwrap();
    assert!(
        r.ate_rmse_m < 1e-9 && r.rpe_trans_rmse_m < 1e-9 && r.rpe_rot_rmse_deg < 1e-6,
        "{r:?}"
    );
    assert!((r.scale - 1.0 / 0.37).abs() < 1e-9);
    assert_eq!(r.matched, 200);
    let se3 = evaluate_trajectory(&t, &gt, &t, &est, &TrajEvalOptions::default()).unwrap();
    assert!(se3.ate_rmse_m > 0.1 && se3.scale == 1.0);
    // Timestamps shifted by more than the tolerance: nothing matches.
    let late: Vec<f64> = t.iter().map(|x| x + 0.5 / 30.0).collect();
    assert!(matches!(
        evaluate_trajectory(&t, &gt, &late, &est, &opts),
        Err(MetricsError::NoMatches)
    ));
}

#[test]
fn rpe_sees_per_step_error_and_ate_sees_offsets() {
    // gt: 1 m steps along x; est: 1.1 m steps → RPE(1 frame) = 0.1 m per pair without alignment.
    let n = 50;
    let t: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let gt: Vec<_> = (0..n)
        .map(|i| Isometry3::translation(i as f64, 0.0, 0.0))
        .collect();
    let est: Vec<_> = (0..n)
        .map(|i| Isometry3::translation(1.1 * i as f64, 0.0, 0.0))
        .collect();
    let opts = TrajEvalOptions {
        alignment: Alignment::None,
        association: Association::Index,
        ..Default::default()
    };
    let r = evaluate_trajectory(&t, &gt, &t, &est, &opts).unwrap();
    assert!(
        (r.rpe_trans_rmse_m - 0.1).abs() < 1e-12,
        "{}",
        r.rpe_trans_rmse_m
    );
    assert_eq!(r.rpe.pairs, n - 1);
    assert!((r.ate_max_m - 0.1 * (n - 1) as f64).abs() < 1e-9);
    let d5 = TrajEvalOptions {
        rpe_delta: RpeDelta::Frames(5),
        ..opts.clone()
    };
    let r5 = evaluate_trajectory(&t, &gt, &t, &est, &d5).unwrap();
    assert_eq!(r5.rpe.pairs, 9);
    assert!((r5.rpe_trans_rmse_m - 0.5).abs() < 1e-12);
    let m = TrajEvalOptions {
        rpe_delta: RpeDelta::Metres(3.0),
        ..opts
    };
    let rm = evaluate_trajectory(&t, &gt, &t, &est, &m).unwrap();
    // Pairs chosen on the estimate: every 3rd frame reaches 3.3 m ≥ 3 m.
    assert_eq!(rm.rpe.pairs, 16);
    assert!((rm.rpe_trans_rmse_m - 0.3).abs() < 1e-12);
}

#[test]
fn kitti_segments_measure_scale_drift() {
    let n = 400;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.1).collect();
    let gt: Vec<_> = (0..n)
        .map(|i| Isometry3::translation(0.0, 0.0, i as f64))
        .collect();
    let est: Vec<_> = (0..n)
        .map(|i| Isometry3::translation(0.0, 0.0, 1.01 * i as f64))
        .collect();
    let opts = TrajEvalOptions {
        alignment: Alignment::None,
        association: Association::Index,
        segment_lengths: vec![100.0, 200.0, 800.0],
        ..Default::default()
    };
    let r = evaluate_trajectory(&t, &gt, &t, &est, &opts).unwrap();
    let s100 = r.segments.per_length[0];
    // A segment closes at the first frame beyond the length: 101 m travelled, 1.01 m error.
    assert!((s100.t_rel_pct - 1.01).abs() < 1e-9, "{s100:?}");
    assert_eq!(s100.r_rel_deg_per_100m, 0.0);
    assert_eq!(r.segments.undefined_lengths, vec![800.0]);
    assert!(r.kitti_t_rel_pct.unwrap() > 1.0);
    assert!((r.short_segments.per_length[0].t_rel_pct - 1.1).abs() < 1e-9); // 11 m segment, 0.11 m error
    let identical = evaluate_trajectory(&t, &gt, &t, &gt, &opts).unwrap();
    assert_eq!(identical.kitti_t_rel_pct, Some(0.0));
}

/// The 7-Scenes sample with its depth maps, and its folder.
fn redkitchen_with_depth() -> (PathBuf, sol_datasets::IndexedSource) {
    let root = shared().join("data/7scenes-redkitchen");
    let src = open_dataset(
        &root,
        &OpenOptions {
            depth: true,
            ..Default::default()
        },
    )
    .unwrap();
    (root, src)
}

/// Writes frame `f`'s ground-truth depth times `gain` as a prediction PNG into `dir`.
fn write_scaled_prediction(
    dir: &std::path::Path,
    f: &sol_datasets::Frame,
    gain: f32,
    scratch: &mut Vec<u8>,
) {
    let d: Vec<f32> = f.depth.iter().map(|v| v * gain).collect();
    let p = sol_datasets::depth_png_path(dir, f.timestamp);
    write_depth_png(&p, f.width, f.height, &d, PRED_DEPTH_SCALE, scratch).unwrap();
}

#[test]
fn depth_dir_on_7scenes() {
    let (root, mut src) = redkitchen_with_depth();
    let exact = tempfile::tempdir().unwrap();
    let halved = tempfile::tempdir().unwrap();
    let mut scratch = Vec::new();
    for seq in [0u64, 100, 200] {
        src.seek(seq).unwrap();
        let f = src.next_frame().unwrap().unwrap();
        write_scaled_prediction(exact.path(), &f, 1.0, &mut scratch);
        write_scaled_prediction(halved.path(), &f, 0.5, &mut scratch);
    }
    let none = DepthOptions {
        scaling: Scaling::None,
        ..Default::default()
    };
    let r = depth_eval::evaluate_depth_dir(&root, exact.path(), &none).unwrap();
    assert_eq!(
        (r.summary.images, r.predictions_found, r.gt_frames),
        (3, 3, 1000)
    );
    assert!(
        r.summary.mean.abs_rel < 1e-4 && r.summary.mean.delta1 == 1.0,
        "{r:?}"
    );
    let r = depth_eval::evaluate_depth_dir(&root, halved.path(), &none).unwrap();
    assert!((r.summary.mean.abs_rel - 0.5).abs() < 1e-3, "{r:?}");
    let r = depth_eval::evaluate_depth_dir(&root, halved.path(), &DepthOptions::default()).unwrap();
    assert!(
        r.summary.mean.abs_rel < 1e-3 && (r.summary.scale_median - 2.0).abs() < 1e-3,
        "{r:?}"
    );
    let empty = tempfile::tempdir().unwrap();
    assert!(matches!(
        depth_eval::evaluate_depth_dir(&root, empty.path(), &none),
        Err(MetricsError::NoDepth { .. })
    ));
}

/// Two folders with different frames are compared on the frames both have: a run that is
/// exact on its frames but also holds a frame the baseline lacks is judged only where both are.
#[test]
fn depth_comparison_uses_only_the_common_frames() {
    let (root, mut src) = redkitchen_with_depth();
    let run = tempfile::tempdir().unwrap();
    let base = tempfile::tempdir().unwrap();
    let mut scratch = Vec::new();
    // run: frames 0, 100 exact and 300 at double depth; baseline: 0, 100, 200 at 1.5x.
    for (seq, run_gain, base_gain) in [
        (0u64, Some(1.0f32), Some(1.5f32)),
        (100, Some(1.0), Some(1.5)),
        (200, None, Some(1.5)),
        (300, Some(2.0), None),
    ] {
        src.seek(seq).unwrap();
        let f = src.next_frame().unwrap().unwrap();
        for (dir, gain) in [(run.path(), run_gain), (base.path(), base_gain)] {
            if let Some(g) = gain {
                write_scaled_prediction(dir, &f, g, &mut scratch);
            }
        }
    }
    let none = DepthOptions {
        scaling: Scaling::None,
        ..Default::default()
    };
    let c = depth_eval::compare_depth_dirs(&root, run.path(), base.path(), &none).unwrap();
    assert_eq!((c.common_frames, c.run_only, c.baseline_only), (2, 1, 1));
    assert!(c.run.mean.abs_rel < 1e-4, "{c:?}");
    assert!((c.baseline.mean.abs_rel - 0.5).abs() < 1e-3, "{c:?}");
    assert!(c.abs_rel_ratio < 1e-3, "{c:?}");
    // Over all its own frames the run includes the doubled frame: AbsRel ~ 1/3.
    assert!(
        (c.run_all.summary.mean.abs_rel - 1.0 / 3.0).abs() < 1e-3,
        "{c:?}"
    );
    let empty = tempfile::tempdir().unwrap();
    let only_300 = tempfile::tempdir().unwrap();
    src.seek(300).unwrap();
    let f = src.next_frame().unwrap().unwrap();
    write_scaled_prediction(only_300.path(), &f, 1.0, &mut scratch);
    assert!(matches!(
        depth_eval::compare_depth_dirs(&root, only_300.path(), base.path(), &none),
        Err(MetricsError::NoDepth { .. })
    ));
    assert!(depth_eval::compare_depth_dirs(&root, empty.path(), base.path(), &none).is_err());
}

#[test]
fn resample_keeps_constant_and_invalid_regions() {
    let src = vec![2.0f32; 4 * 4];
    let mut dst = Vec::new();
    depth_eval::resample_depth(&src, 4, 4, &mut dst, 8, 6);
    assert!(dst.iter().all(|&v| (v - 2.0).abs() < 1e-6));
    let mut holes = src.clone();
    holes[0] = 0.0;
    depth_eval::resample_depth(&holes, 4, 4, &mut dst, 8, 8);
    assert_eq!(dst[0], 0.0);
    assert!(dst.iter().all(|&v| v == 0.0 || (v - 2.0).abs() < 1e-6));
}

#[test]
fn depth_dir_on_kitti_raw_with_garg_crop() {
    let root = shared().join("data/kitti-raw-tiny");
    let mut src = open_dataset(
        &root,
        &OpenOptions {
            depth: true,
            ..Default::default()
        },
    )
    .unwrap();
    let pred = tempfile::tempdir().unwrap();
    let mut scratch = Vec::new();
    // Prediction: the LiDAR depth × 1.5 where present, 10 m elsewhere (values up to ~120 m, so
    // stored with the outdoor scale 256 instead of 5000).
    for _ in 0..3 {
        let f = src.next_frame().unwrap().unwrap();
        let d: Vec<f32> = f
            .depth
            .iter()
            .map(|&g| if g > 0.0 { 1.5 * g } else { 10.0 })
            .collect();
        let p = sol_datasets::depth_png_path(pred.path(), f.timestamp);
        write_depth_png(&p, f.width, f.height, &d, 256.0, &mut scratch).unwrap();
    }
    let opts = DepthOptions {
        scaling: Scaling::Median,
        min_depth: 1e-3,
        max_depth: 80.0,
        crop: Crop::Garg,
        pred_scale: 256.0,
    };
    let r = depth_eval::evaluate_depth_dir(&root, pred.path(), &opts).unwrap();
    assert_eq!(r.summary.images, 3);
    assert!(r.summary.mean.abs_rel < 2e-3, "{r:?}");
    assert!((r.summary.scale_median - 1.0 / 1.5).abs() < 1e-3, "{r:?}");
    let none = DepthOptions {
        scaling: Scaling::None,
        ..opts
    };
    let r = depth_eval::evaluate_depth_dir(&root, pred.path(), &none).unwrap();
    assert!((r.summary.mean.abs_rel - 0.5).abs() < 0.01, "{r:?}");
}
