//! Depth error over time: AbsRel of each saved depth map (`--save-depth`) against the
//! dataset's depth, for the run and the baseline (e.g. with and without adaptation).

use super::Inputs;
use crate::page::Page;
use crate::run_dir::at;
use crate::svg::{Plot, Series, Style, PALETTE};
use sol_metrics::depth_eval::{evaluate_depth_dir, on_common_frames};
use sol_metrics::{Crop, DepthOptions};

/// `sol eval depth`'s defaults, with the KITTI Garg crop and 80 m for KITTI inputs.
fn options(inp: &Inputs) -> DepthOptions {
    let kind = at(&inp.run.report, "services.camera.info.dataset_kind")
        .and_then(|v| v.as_str())
        .unwrap_or("");
    let mut o = DepthOptions::default();
    if kind.contains("kitti") {
        o.crop = Crop::Garg;
        o.max_depth = 80.0;
    }
    o
}

/// Writes the depth section.
pub fn depth(inp: &Inputs, page: &mut Page) {
    page.section("depth", "Depth error");
    let Some(ds) = &inp.dataset else {
        page.note("No depth plot: report.json names no dataset; pass --dataset.");
        return;
    };
    let opts = options(inp);
    let mut series = Vec::new();
    let mut rows = Vec::new();
    let mut t0 = f64::INFINITY;
    let mut evaluated = Vec::new();
    for (run, name) in inp.runs() {
        let Some(dir) = &run.depth_dir else {
            page.note(&format!(
                "No depth curve for {name}: {}/depth is missing (run with --save-depth).",
                run.path.display()
            ));
            continue;
        };
        match evaluate_depth_dir(ds, dir, &opts) {
            Ok(r) => {
                if let Some(&(t, _)) = r.per_image.first() {
                    t0 = t0.min(t);
                }
                evaluated.push((name, r));
            }
            Err(e) => page.note(&format!("No depth curve for {name}: {e}.")),
        }
    }
    if evaluated.is_empty() {
        return;
    }
    for (k, (name, r)) in evaluated.iter().enumerate() {
        series.push(Series {
            name: name.clone(),
            color: PALETTE[k % PALETTE.len()].to_string(),
            points: r
                .per_image
                .iter()
                .map(|(t, m)| (t - t0, m.metrics.abs_rel))
                .collect(),
            style: Style::Line,
        });
        let m = &r.summary.mean;
        rows.push(vec![
            name.clone(),
            r.summary.images.to_string(),
            format!("{:.4}", m.abs_rel),
            format!("{:.3}", m.delta1),
            format!("{:.3}", m.rmse),
        ]);
    }
    page.chart(
        "depth-over-time",
        Plot {
            id: "depth-over-time".into(),
            title: "Depth AbsRel per saved frame (median-scaled)".into(),
            x_label: format!("dataset time since {t0:.3} s (s)"),
            y_label: "AbsRel".into(),
            series,
            y_from_zero: true,
            ..Default::default()
        }
        .render(),
    );
    // Two runs rarely save the same frames (a learning run's depth service infers fewer in
    // real time): the fair comparison is on the frames both have.
    if let [(name_a, a), (name_b, b)] = evaluated.as_slice() {
        let (sa, sb) = on_common_frames(a, b);
        if sa.images > 0 {
            for (name, s) in [(name_a, &sa), (name_b, &sb)] {
                rows.push(vec![
                    format!("{name} (common frames)"),
                    s.images.to_string(),
                    format!("{:.4}", s.mean.abs_rel),
                    format!("{:.3}", s.mean.delta1),
                    format!("{:.3}", s.mean.rmse),
                ]);
            }
        }
    }
    page.table(&["run", "images", "AbsRel", "δ<1.25", "RMSE m"], &rows);
    page.text(&format!(
        "Against the depth of {} ({:.1}–{:.0} m, per-image median scaling{}), as sol eval depth \
         computes it.",
        ds.display(),
        opts.min_depth,
        opts.max_depth,
        if opts.crop == Crop::Garg {
            ", Garg crop"
        } else {
            ""
        }
    ));
}
