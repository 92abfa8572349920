//! Trajectory against ground truth: a top view after alignment and the position error over
//! time, for the run and the baseline.

use super::Inputs;
use crate::page::Page;
use crate::svg::{Plot, Series, Style, PALETTE};
use sol_datasets::{open_dataset, FrameSource, OpenOptions, Trajectory};
use sol_geometry::Isometry3;
use sol_metrics::{associate::associate_by_time, ate::ate, Alignment};

/// One run's trajectory aligned to the ground truth.
struct Aligned {
    name: String,
    /// (time since the first ground-truth pose, aligned position, error m); a gap in the
    /// estimate longer than three frame periods is a NaN row, so the line breaks there.
    rows: Vec<(f64, [f64; 3], f64)>,
    rmse: f64,
    scale: f64,
    matched: usize,
}

fn load_ground_truth(inp: &Inputs) -> Result<Trajectory, String> {
    let Some(ds) = &inp.dataset else {
        return Err("report.json names no dataset; pass --dataset".into());
    };
    let src = open_dataset(ds, &OpenOptions::default())
        .map_err(|e| format!("cannot open dataset {}: {e}", ds.display()))?;
    match src.info().load_ground_truth() {
        Ok(Some(t)) if !t.is_empty() => Ok(t),
        Ok(_) => Err(format!("dataset {} has no ground truth", ds.display())),
        Err(e) => Err(format!("ground truth of {}: {e}", ds.display())),
    }
}

fn align_run(
    gt: &Trajectory,
    est: &Trajectory,
    name: &str,
    mode: Alignment,
) -> Result<Aligned, String> {
    let m = associate_by_time(&gt.timestamps, &est.timestamps, 0.01);
    if m.len() < 3 {
        return Err(format!(
            "{name}: {} poses match the ground truth in time (need 3)",
            m.len()
        ));
    }
    let g: Vec<Isometry3<f64>> = m.iter().map(|&(i, _)| gt.poses[i]).collect();
    let e: Vec<Isometry3<f64>> = m.iter().map(|&(_, j)| est.poses[j]).collect();
    let (res, aligned) = ate(&g, &e, mode).map_err(|e| format!("{name}: alignment failed: {e}"))?;
    let t0 = gt.timestamps.first().copied().unwrap_or(0.0);
    let mut dts: Vec<f64> = m
        .windows(2)
        .map(|w| est.timestamps[w[1].1] - est.timestamps[w[0].1])
        .collect();
    dts.sort_by(f64::total_cmp);
    let period = dts.get(dts.len() / 2).copied().unwrap_or(0.0);
    let mut rows = Vec::with_capacity(m.len());
    let mut last_t = f64::NAN;
    for (k, &(i, j)) in m.iter().enumerate() {
        let t = est.timestamps[j];
        if period > 0.0 && t - last_t > 3.0 * period {
            rows.push((f64::NAN, [f64::NAN; 3], f64::NAN));
        }
        last_t = t;
        let p = aligned[k].translation.vector;
        let err = (gt.poses[i].translation.vector - p).norm();
        rows.push((t - t0, [p.x, p.y, p.z], err));
    }
    Ok(Aligned {
        name: name.to_string(),
        rows,
        rmse: res.stats.rmse,
        scale: res.scale,
        matched: res.matched,
    })
}

/// The two axes along which the ground truth spreads most (a top view for a ground robot or
/// a car; for a hand-held camera the widest projection).
fn view_axes(gt: &Trajectory) -> (usize, usize) {
    let n = gt.poses.len().max(1) as f64;
    let mut var = [0.0f64; 3];
    for (a, v) in var.iter_mut().enumerate() {
        let mean = gt
            .poses
            .iter()
            .map(|p| p.translation.vector[a])
            .sum::<f64>()
            / n;
        *v = gt
            .poses
            .iter()
            .map(|p| (p.translation.vector[a] - mean).powi(2))
            .sum::<f64>()
            / n;
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| var[b].total_cmp(&var[a]));
    let (a, b) = (order[0].min(order[1]), order[0].max(order[1]));
    (a, b)
}

/// Writes the trajectory section.
pub fn trajectory(inp: &Inputs, page: &mut Page) {
    page.section("trajectory", "Trajectory");
    let gt = match load_ground_truth(inp) {
        Ok(g) => g,
        Err(e) => {
            page.note(&format!("No trajectory plot: {e}."));
            return;
        }
    };
    let mut aligned = Vec::new();
    for (run, name) in inp.runs() {
        match &run.trajectory {
            Some(t) if !t.is_empty() => match align_run(&gt, t, &name, inp.alignment) {
                Ok(a) => aligned.push(a),
                Err(e) => page.note(&format!("No trajectory for {e}.")),
            },
            _ => page.note(&format!(
                "No trajectory for {name}: {}/trajectory.tum is missing or empty.",
                run.path.display()
            )),
        }
    }
    if aligned.is_empty() {
        return;
    }
    let (a, b) = view_axes(&gt);
    let axis = ["x", "y", "z"];
    let t0 = gt.timestamps.first().copied().unwrap_or(0.0);
    let mut top = vec![Series {
        name: "ground truth".into(),
        color: "#999999".into(),
        points: gt
            .poses
            .iter()
            .map(|p| (p.translation.vector[a], p.translation.vector[b]))
            .collect(),
        style: Style::Line,
    }];
    let mut err = Vec::new();
    for (k, al) in aligned.iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()].to_string();
        top.push(Series {
            name: al.name.clone(),
            color: color.clone(),
            points: al.rows.iter().map(|r| (r.1[a], r.1[b])).collect(),
            style: Style::Line,
        });
        err.push(Series {
            name: al.name.clone(),
            color,
            points: al.rows.iter().map(|r| (r.0, r.2 * 100.0)).collect(),
            style: Style::Line,
        });
    }
    let mode = match inp.alignment {
        Alignment::Sim3 => "Sim(3)",
        Alignment::Se3 => "SE(3)",
        Alignment::None => "no",
    };
    page.chart(
        "trajectory-top",
        Plot {
            id: "trajectory-top".into(),
            title: format!("Trajectory, {mode} alignment (top view)"),
            x_label: format!("{} (m)", axis[a]),
            y_label: format!("{} (m)", axis[b]),
            height: 420.0,
            series: top,
            equal_aspect: true,
            ..Default::default()
        }
        .render(),
    );
    page.chart(
        "ate-over-time",
        Plot {
            id: "ate-over-time".into(),
            title: "Position error over time".into(),
            x_label: format!("dataset time since {t0:.3} s (s)"),
            y_label: "error (cm)".into(),
            series: err,
            y_from_zero: true,
            ..Default::default()
        }
        .render(),
    );
    let rows: Vec<Vec<String>> = aligned
        .iter()
        .map(|a| {
            vec![
                a.name.clone(),
                format!("{:.2}", a.rmse * 100.0),
                format!("{:.4}", a.scale),
                a.matched.to_string(),
            ]
        })
        .collect();
    page.table(&["run", "ATE RMSE cm", "scale", "poses matched"], &rows);
    page.text(&format!(
        "Ground truth from {}; poses associated by time (0.01 s), as sol eval traj does; \
         a break in a line is a gap of more than three frames without pose.",
        inp.dataset
            .as_ref()
            .map(|d| d.display().to_string())
            .unwrap_or_default()
    ));
}
