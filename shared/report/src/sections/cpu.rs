//! CPU seconds per service (from `/proc`, `realtime.cpu_s`) and the CPU budget applied.

use super::Inputs;
use crate::page::Page;
use crate::run_dir::{at, num};
use crate::svg::{bar_chart, BarGroup, PALETTE};
use serde_json::Value;

/// Writes the CPU section.
pub fn cpu(inp: &Inputs, page: &mut Page) {
    page.section("cpu", "CPU per service");
    let runs = inp.runs();
    let services: Vec<String> = at(&inp.run.report, "realtime.cpu_s")
        .and_then(Value::as_object)
        .map(|o| o.keys().filter(|k| *k != "total").cloned().collect())
        .unwrap_or_default();
    if services.is_empty() {
        page.note("No CPU figures: report.json has no realtime.cpu_s (a lockstep run).");
        return;
    }
    let groups: Vec<BarGroup> = runs
        .iter()
        .enumerate()
        .map(|(k, (r, name))| BarGroup {
            name: name.clone(),
            color: PALETTE[k].to_string(),
            values: services
                .iter()
                .map(|s| num(&r.report, &format!("realtime.cpu_s.{s}")).unwrap_or(f64::NAN))
                .collect(),
        })
        .collect();
    page.chart(
        "cpu",
        bar_chart(
            "cpu",
            "CPU time per service (s)",
            "CPU s",
            &services,
            &groups,
        ),
    );
    let rows: Vec<Vec<String>> = runs
        .iter()
        .map(|(r, name)| {
            vec![
                name.clone(),
                super::cell(num(&r.report, "realtime.cpu_s.total"), 1),
                super::cell(num(&r.report, "duration_s"), 1),
                super::cell(num(&r.report, "realtime.cpu_cores_used"), 2),
                super::cell(num(&r.report, "budget.cores"), 0),
            ]
        })
        .collect();
    page.table(
        &["run", "CPU s total", "wall s", "cores used", "cores"],
        &rows,
    );
    if let Some(w) = at(&inp.run.report, "budget.warnings").and_then(Value::as_array) {
        for warning in w {
            page.note(&format!(
                "Budget: {}",
                warning
                    .as_str()
                    .map(str::to_string)
                    .unwrap_or_else(|| warning.to_string())
            ));
        }
    }
}
