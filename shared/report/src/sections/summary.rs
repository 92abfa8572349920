//! The summary table: what ran, whether the machine kept up, what tracking and learning did.

use super::{cell, Inputs};
use crate::page::Page;
use crate::run_dir::{at, num};
use serde_json::Value;

fn text(v: &Value, path: &str) -> String {
    match at(v, path) {
        Some(Value::String(s)) => s.clone(),
        Some(Value::Null) | None => "–".to_string(),
        Some(v) => v.to_string(),
    }
}

/// Rows of (label, value per run).
fn rows(reports: &[&Value]) -> Vec<Vec<String>> {
    type Get = fn(&Value) -> String;
    let spec: [(&str, Get); 20] = [
        ("mode", |r| text(r, "mode")),
        ("dataset", |r| text(r, "dataset")),
        ("config", |r| text(r, "config_file")),
        ("duration s", |r| cell(num(r, "duration_s"), 1)),
        ("exit", |r| text(r, "exit.reason")),
        ("useful result", |r| text(r, "outcome.useful")),
        ("warnings", |r| match at(r, "outcome.warnings") {
            Some(Value::Array(a)) if !a.is_empty() => a
                .iter()
                .map(|w| {
                    w.as_str()
                        .map(str::to_string)
                        .unwrap_or_else(|| w.to_string())
                })
                .collect::<Vec<_>>()
                .join("; "),
            _ => "none".to_string(),
        }),
        ("frames read", |r| cell(num(r, "frames.read"), 0)),
        ("poses", |r| cell(num(r, "outcome.poses"), 0)),
        ("poses % of published (realtime)", |r| {
            cell(num(r, "realtime.poses_pct"), 1)
        }),
        ("tracked frames without pose", |r| {
            cell(num(r, "tracking.frames_without_pose"), 0)
        }),
        ("losses / relocalisations / new maps", |r| {
            format!(
                "{} / {} / {}",
                cell(num(r, "tracking.losses"), 0),
                cell(num(r, "tracking.relocalisations"), 0),
                cell(num(r, "tracking.new_maps"), 0)
            )
        }),
        ("tracking ms p50 / p99", |r| {
            format!(
                "{} / {}",
                cell(num(r, "tracking.time_ms.p50"), 1),
                cell(num(r, "tracking.time_ms.p99"), 1)
            )
        }),
        ("glass-to-pose ms p50 / p99", |r| {
            format!(
                "{} / {}",
                cell(num(r, "realtime.glass_to_pose_ms.p50"), 1),
                cell(num(r, "realtime.glass_to_pose_ms.p99"), 1)
            )
        }),
        ("deadline misses %", |r| {
            cell(num(r, "realtime.deadline.miss_pct"), 1)
        }),
        ("learning steps", |r| {
            cell(
                num(r, "realtime.learning.steps").or_else(|| num(r, "learning.loss_reports")),
                0,
            )
        }),
        ("learner CPU ms / step", |r| {
            cell(num(r, "realtime.learning.cpu_ms_per_step"), 0)
        }),
        ("stopped at step", |r| text(r, "learning.stopped_at_step")),
        ("guard accepted / rolled back", |r| {
            format!(
                "{} / {}",
                cell(num(r, "learning.guard.accepted"), 0),
                cell(num(r, "learning.guard.rolled_back"), 0)
            )
        }),
        ("CPU cores used", |r| {
            cell(num(r, "realtime.cpu_cores_used"), 2)
        }),
    ];
    spec.iter()
        .map(|(label, get)| {
            let mut row = vec![label.to_string()];
            row.extend(reports.iter().map(|r| get(r)));
            row
        })
        .collect()
}

/// Writes the summary section.
pub fn summary(inp: &Inputs, page: &mut Page) {
    page.section("summary", "Summary");
    let runs = inp.runs();
    let names: Vec<String> = runs.iter().map(|(_, n)| n.clone()).collect();
    let mut header = vec![""];
    header.extend(names.iter().map(String::as_str));
    let reports: Vec<&Value> = runs.iter().map(|(r, _)| &r.report).collect();
    page.table(&header, &rows(&reports));
    let path = inp.run.path.display().to_string();
    page.text(&format!(
        "Run folder {path}. Figures are read from report.json; realtime rows are empty in \
         lockstep runs (lockstep pauses the camera for the slowest service: a simulation, not \
         what a robot gets)."
    ));
}
