//! sol-metrics agrees with the reference tool `evo` (v1.38.1) to 1e-5 on ATE and RPE.
//!
//! The fixtures (`tools/fixtures/`) hold perturbed copies of the 7-Scenes and KITTI-07 ground
//! truth (made by `tools/src/bin/eval_perturb.rs`) and evo's statistics for each command in
//! `evo_results.json` (regenerate with `tools/fixtures/run_evo.sh`). This test parses each
//! stored evo command, runs the same evaluation through sol-metrics and compares.

use serde_json::Value;
use sol_datasets::{Trajectory, TrajectoryFormat};
use sol_metrics::{associate, ate, rpe, Alignment, Association, RpeDelta, TrajEvalOptions};
use std::path::{Path, PathBuf};

const TOL: f64 = 1e-5;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn shared() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("../shared"))
}

/// Resolves a path of the stored command (written relative to the repo root, `../shared`).
fn resolve(p: &str) -> PathBuf {
    match p.strip_prefix("../shared/") {
        Some(rest) => shared().join(rest),
        None => workspace().join(p),
    }
}

struct Case {
    ape: bool,
    format: TrajectoryFormat,
    gt: PathBuf,
    est: PathBuf,
    align: Alignment,
    delta: RpeDelta,
    angle: bool,
}

fn parse(cmd: &str) -> Case {
    let w: Vec<&str> = cmd.split_whitespace().collect();
    let flag = |f: &str| w.iter().position(|x| *x == f).map(|i| w[i + 1]);
    let align = if w.contains(&"-as") {
        Alignment::Sim3
    } else if w.contains(&"-a") {
        Alignment::Se3
    } else {
        Alignment::None
    };
    let d: f64 = flag("--delta").map_or(1.0, |v| v.parse().unwrap());
    let delta = match flag("--delta_unit") {
        Some("m") => RpeDelta::Metres(d),
        _ => RpeDelta::Frames(d as usize),
    };
    Case {
        ape: w[0] == "evo_ape",
        format: if w[1] == "tum" {
            TrajectoryFormat::Tum
        } else {
            TrajectoryFormat::Kitti
        },
        gt: resolve(w[2]),
        est: resolve(w[3]),
        align,
        delta,
        angle: flag("--pose_relation") == Some("angle_deg"),
    }
}

fn close(name: &str, what: &str, ours: f64, evo: &Value) -> f64 {
    let evo = evo.as_f64().unwrap();
    assert!(
        (ours - evo).abs() <= TOL,
        "{name}: {what} sol {ours:.9} vs evo {evo:.9} (diff {:.2e})",
        (ours - evo).abs()
    );
    (ours - evo).abs()
}

#[test]
fn sol_metrics_matches_evo_fixtures() {
    let fixtures = workspace().join("tools/fixtures/evo_results.json");
    let text = std::fs::read_to_string(&fixtures).expect("evo fixtures");
    let all: serde_json::Map<String, Value> = serde_json::from_str(&text).unwrap();
    assert!(all.len() >= 12, "expected the full fixture set");
    let mut checked = 0;
    for (name, v) in &all {
        let c = parse(v["command"].as_str().unwrap());
        let gt = Trajectory::load(Path::new(&c.gt), c.format).unwrap();
        let est = Trajectory::load(Path::new(&c.est), c.format).unwrap();
        let assoc = match c.format {
            TrajectoryFormat::Tum | TrajectoryFormat::Euroc => Association::Time { max_diff: 0.01 },
            TrajectoryFormat::Kitti => Association::Index,
        };
        let matches = match assoc {
            Association::Time { max_diff } => {
                associate::associate_by_time(&gt.timestamps, &est.timestamps, max_diff)
            }
            Association::Index => associate::associate_by_index(&gt.timestamps, &est.timestamps),
        };
        if let Some(m) = v.get("matched") {
            assert_eq!(
                matches.len() as u64,
                m.as_u64().unwrap(),
                "{name}: matched poses"
            );
        }
        let g: Vec<_> = matches.iter().map(|&(i, _)| gt.poses[i]).collect();
        let e: Vec<_> = matches.iter().map(|&(_, j)| est.poses[j]).collect();
        let (a, aligned) = ate::ate(&g, &e, c.align).unwrap();
        if let Some(s) = v.get("scale") {
            close(name, "scale", a.scale, s);
        }
        let stats = if c.ape {
            a.stats
        } else {
            let r = rpe::rpe(&g, &aligned, c.delta, false).unwrap();
            if let Some(p) = v.get("pairs") {
                assert_eq!(r.pairs as u64, p.as_u64().unwrap(), "{name}: RPE pairs");
            }
            if c.angle {
                r.rot_deg
            } else {
                r.trans
            }
        };
        let s = &v["stats"];
        let mut worst = 0.0f64;
        for (k, ours) in [
            ("rmse", stats.rmse),
            ("mean", stats.mean),
            ("median", stats.median),
            ("std", stats.std),
            ("min", stats.min),
            ("max", stats.max),
        ] {
            worst = worst.max(close(name, k, ours, &s[k]));
        }
        eprintln!(
            "{name}: rmse {:.9} (evo {:.9}), max |diff| over 6 stats {worst:.2e}",
            stats.rmse,
            s["rmse"].as_f64().unwrap()
        );
        checked += 1;
    }
    assert_eq!(checked, all.len());
    // The top-level entry point gives the same ATE as the pieces above.
    let gt = Trajectory::load(
        &resolve("../shared/data/7scenes-redkitchen/groundtruth.txt"),
        TrajectoryFormat::Tum,
    )
    .unwrap();
    let est = Trajectory::load(
        &workspace().join("tools/fixtures/7scenes_perturbed.tum"),
        TrajectoryFormat::Tum,
    )
    .unwrap();
    let r = sol_metrics::evaluate_trajectory(
        &gt.timestamps,
        &gt.poses,
        &est.timestamps,
        &est.poses,
        &TrajEvalOptions {
            alignment: Alignment::Sim3,
            ..Default::default()
        },
    )
    .unwrap();
    close(
        "evaluate_trajectory",
        "ate_rmse_m",
        r.ate_rmse_m,
        &all["tum_ape_sim3"]["stats"]["rmse"],
    );
}
