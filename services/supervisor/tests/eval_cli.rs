//! `sol eval traj|depth` end to end: the binary's JSON against the stored evo figures, and
//! clear errors for bad input.

use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn shared() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("../shared"))
}

fn sol(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sol"))
        .args(args)
        .output()
        .unwrap()
}

/// `sol eval traj --gt GT --est EST --format FORMAT --align ALIGN --json EXTRA…`, which must
/// succeed: its JSON report.
fn eval_traj_json(
    gt: &Path,
    est: &Path,
    format: &str,
    align: &str,
    extra: &[&str],
) -> serde_json::Value {
    let mut args = vec![
        "eval",
        "traj",
        "--gt",
        gt.to_str().unwrap(),
        "--est",
        est.to_str().unwrap(),
        "--format",
        format,
        "--align",
        align,
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = sol(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn evo(case: &str) -> serde_json::Value {
    let text =
        std::fs::read_to_string(workspace().join("tools/fixtures/evo_results.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v[case].clone()
}

#[test]
fn eval_traj_json_matches_evo() {
    let gt = shared().join("data/7scenes-redkitchen/groundtruth.txt");
    let est = workspace().join("tools/fixtures/7scenes_perturbed.tum");
    let r = eval_traj_json(&gt, &est, "tum", "sim3", &["--rpe-delta", "10"]);
    let ate = evo("tum_ape_sim3");
    assert!(
        (r["ate_rmse_m"].as_f64().unwrap() - ate["stats"]["rmse"].as_f64().unwrap()).abs() < 1e-5
    );
    assert!((r["scale"].as_f64().unwrap() - ate["scale"].as_f64().unwrap()).abs() < 1e-5);
    assert_eq!(r["matched"], ate["matched"]);
    let rpe = evo("tum_rpe_trans_sim3_d10f");
    assert!(
        (r["rpe_trans_rmse_m"].as_f64().unwrap() - rpe["stats"]["rmse"].as_f64().unwrap()).abs()
            < 1e-5
    );

    let gt = shared().join("data/kitti-odometry-07/poses/07.txt");
    let est = workspace().join("tools/fixtures/kitti07_perturbed.txt");
    let r = eval_traj_json(&gt, &est, "kitti", "se3", &[]);
    let ate = evo("kitti_ape_se3");
    assert!(
        (r["ate_rmse_m"].as_f64().unwrap() - ate["stats"]["rmse"].as_f64().unwrap()).abs() < 1e-5
    );
    // KITTI-07 (90 m) is shorter than 100 m: devkit errors undefined, short-segment drift defined.
    assert!(r["kitti_t_rel_pct"].is_null());
    assert_eq!(
        r["short_segments"]["per_length"].as_array().unwrap().len(),
        3
    );
}

#[test]
fn kitti_estimate_with_unposed_rows_keeps_frame_pairing() {
    // The ground truth as its own estimate, with frames 5..10 unposed (`nan` rows, as the SLAM
    // service writes them): every remaining row must still meet its own frame — zero error.
    let gt = shared().join("data/kitti-odometry-07/poses/07.txt");
    let text = std::fs::read_to_string(&gt).unwrap();
    let rows: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let est_text: String = rows
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let row = if (5..10).contains(&i) {
                sol_datasets::trajectory::KITTI_NO_POSE_ROW
            } else {
                l
            };
            format!("{row}\n")
        })
        .collect();
    let est = std::env::temp_dir().join(format!("sol-eval-nan-rows-{}.kitti", std::process::id()));
    std::fs::write(&est, est_text).unwrap();
    let r = eval_traj_json(&gt, &est, "kitti", "none", &[]);
    let _ = std::fs::remove_file(&est);
    assert_eq!(r["matched"].as_u64().unwrap() as usize, rows.len() - 5);
    assert!(r["ate_rmse_m"].as_f64().unwrap() < 1e-6, "{r}");
}

#[test]
fn strided_kitti_run_pairs_each_row_with_its_own_frame() {
    // What a `--stride 2` KITTI run writes: one row per dataset frame, the skipped frames
    // `nan`, ending at the last published frame (158 of 0..159). Every posed row must meet its
    // own ground-truth frame and RPE must pair consecutive *published* frames (0-2, 2-4, …).
    let gt = shared().join("data/kitti-odometry-07/poses/07.txt");
    let text = std::fs::read_to_string(&gt).unwrap();
    let rows: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let last = (rows.len() - 1) / 2 * 2;
    let est_text: String = rows[..=last]
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let row = if i % 2 == 0 {
                l
            } else {
                sol_datasets::trajectory::KITTI_NO_POSE_ROW
            };
            format!("{row}\n")
        })
        .collect();
    let est = std::env::temp_dir().join(format!("sol-eval-stride-{}.kitti", std::process::id()));
    std::fs::write(&est, est_text).unwrap();
    let r = eval_traj_json(&gt, &est, "kitti", "sim3", &[]);
    let _ = std::fs::remove_file(&est);
    let published = last / 2 + 1;
    assert_eq!(r["matched"].as_u64().unwrap() as usize, published, "{r}");
    assert_eq!(
        r["rpe"]["pairs"].as_u64().unwrap() as usize,
        published - 1,
        "{r}"
    );
    assert!(r["ate_rmse_m"].as_f64().unwrap() < 1e-6, "{r}");
    assert!(r["rpe_rot_rmse_deg"].as_f64().unwrap() < 1e-6, "{r}");
}

#[test]
fn eval_errors_name_the_missing_path() {
    let out = sol(&[
        "eval",
        "traj",
        "--gt",
        "/nonexistent/gt.txt",
        "--est",
        "/nonexistent/est.txt",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/gt.txt"));
    let data = shared().join("data/7scenes-redkitchen");
    let out = sol(&[
        "eval",
        "depth",
        "--dataset",
        data.to_str().unwrap(),
        "--pred",
        "/nonexistent/pred",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/pred"));
}

#[test]
fn eval_into_a_closed_pipe_is_not_a_panic() {
    // `sol eval traj ... | head -1`: the reader goes away before the report is written.
    let gt = shared().join("data/7scenes-redkitchen/groundtruth.txt");
    let mut child = Command::new(env!("CARGO_BIN_EXE_sol"))
        .args(["eval", "traj", "--gt", gt.to_str().unwrap()])
        .args(["--est", gt.to_str().unwrap(), "--format", "tum"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(out.status.success(), "{stderr}");
}

/// `--format euroc`: ground truth as an EuRoC CSV (ns timestamps, quaternion w first, an extra
/// column), estimate as TUM; the same poses give zero error and every pose matched.
#[test]
fn eval_reads_euroc_ground_truth_against_a_tum_estimate() {
    let tum = shared().join("data/7scenes-redkitchen/groundtruth.txt");
    let g = sol_datasets::Trajectory::load(&tum, sol_datasets::TrajectoryFormat::Tum).unwrap();
    // The library's EuRoC writer, plus the velocity column real files carry after the
    // quaternion (the reader ignores further columns).
    let csv: String = g
        .to_euroc_string()
        .lines()
        .map(|l| format!("{l},0.0\n"))
        .collect();
    let gt = std::env::temp_dir().join(format!("sol-eval-euroc-{}.csv", std::process::id()));
    std::fs::write(&gt, csv).unwrap();
    let r = eval_traj_json(&gt, &tum, "euroc", "se3", &[]);
    let _ = std::fs::remove_file(&gt);
    assert_eq!(r["matched"].as_u64().unwrap() as usize, g.len(), "{r}");
    assert!(r["ate_rmse_m"].as_f64().unwrap() < 1e-6, "{r}");
}

/// `--format euroc` with a `.csv` estimate (`trajectory.euroc.csv`, what a run on an EuRoC
/// input writes) reads the estimate as EuRoC CSV too.
#[test]
fn eval_reads_a_euroc_csv_estimate() {
    let tum = shared().join("data/7scenes-redkitchen/groundtruth.txt");
    let g = sol_datasets::Trajectory::load(&tum, sol_datasets::TrajectoryFormat::Tum).unwrap();
    let dir = std::env::temp_dir().join(format!("sol-eval-euroc-est-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let gt = dir.join("gt.csv");
    let est = dir.join("trajectory.euroc.csv");
    std::fs::write(&gt, g.to_euroc_string()).unwrap();
    // The estimate shifted by 1 m: zero error after SE(3) alignment, 1 m without, so the
    // estimate was read (as EuRoC CSV: it has no TUM lines at all).
    let mut shifted = g.clone();
    for p in &mut shifted.poses {
        p.translation.vector.x += 1.0;
    }
    std::fs::write(&est, shifted.to_euroc_string()).unwrap();
    let se3 = eval_traj_json(&gt, &est, "euroc", "se3", &[]);
    let none = eval_traj_json(&gt, &est, "euroc", "none", &[]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(se3["matched"].as_u64().unwrap() as usize, g.len(), "{se3}");
    assert!(se3["ate_rmse_m"].as_f64().unwrap() < 1e-6, "{se3}");
    assert!(
        (none["ate_rmse_m"].as_f64().unwrap() - 1.0).abs() < 1e-6,
        "{none}"
    );
}
