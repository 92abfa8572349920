//! Latency: a histogram per end-to-end path (`realtime.latency_paths`) and p50/p90/p99 per
//! stage and topic (`latency_us`, `tracking.stage_ms`).

use super::Inputs;
use crate::page::Page;
use crate::run_dir::at;
use crate::svg::{bar_chart, hbar_chart, tick_label, BarGroup, PALETTE};
use serde_json::Value;

fn f64s(v: Option<&Value>) -> Vec<f64> {
    v.and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
}

/// (category, p50, p90, p99) in milliseconds for every stage and topic of the report.
fn percentile_rows(report: &Value) -> Vec<(String, [f64; 3])> {
    let mut rows = Vec::new();
    if let Some(stages) = at(report, "tracking.stage_ms").and_then(Value::as_object) {
        for (name, s) in stages {
            let g = |k: &str| s.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
            rows.push((format!("track:{name}"), [g("p50"), g("p90"), g("p99")]));
        }
    }
    if let Some(lat) = at(report, "latency_us").and_then(Value::as_object) {
        for (name, per_service) in lat {
            // tracking_*: the same figures as tracking.stage_ms. camera/info and control are
            // latched/control topics: their "latency" is how late a subscriber joined.
            if name.starts_with("tracking_") || name == "camera/info" || name == "control" {
                continue;
            }
            let Some(per_service) = per_service.as_object() else {
                continue;
            };
            for (service, s) in per_service {
                let g = |k: &str| s.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN) / 1000.0;
                let label = if per_service.len() > 1 {
                    format!("{name} ({service})")
                } else {
                    name.clone()
                };
                rows.push((label, [g("p50_us"), g("p90_us"), g("p99_us")]));
            }
        }
    }
    rows
}

/// Writes the latency section.
pub fn latency(inp: &Inputs, page: &mut Page) {
    page.section("latency", "Latency");
    let report = &inp.run.report;
    let paths = at(report, "realtime.latency_paths").and_then(Value::as_object);
    let mut drawn = 0;
    for (name, p) in paths.into_iter().flatten() {
        let le = f64s(p.pointer("/histogram/le_ms"));
        let counts = f64s(p.pointer("/histogram/counts"));
        if counts.len() != le.len() + 1 || counts.iter().all(|c| *c == 0.0) {
            continue;
        }
        let mut cats: Vec<String> = le.iter().map(|v| format!("≤{}", tick_label(*v))).collect();
        cats.push(format!(
            ">{}",
            le.last().map(|v| tick_label(*v)).unwrap_or_default()
        ));
        // Trim empty buckets at both ends so the shape is readable.
        let first = counts.iter().position(|c| *c > 0.0).unwrap_or(0);
        let last = counts.iter().rposition(|c| *c > 0.0).unwrap_or(0);
        let id = format!("latency-{name}");
        let g = |k: &str| {
            p.get(k)
                .and_then(Value::as_f64)
                .map(tick_label)
                .unwrap_or_default()
        };
        page.chart(
            &id,
            bar_chart(
                &id,
                &format!(
                    "{name}: {} samples, p50 {} ms, p99 {} ms",
                    g("count"),
                    g("p50"),
                    g("p99")
                ),
                "frames",
                &cats[first..=last],
                &[BarGroup {
                    name: "count".into(),
                    color: PALETTE[0].into(),
                    values: counts[first..=last].to_vec(),
                }],
            ),
        );
        drawn += 1;
    }
    if drawn == 0 {
        page.note(
            "No latency histograms: report.json has no realtime.latency_paths (a lockstep run).",
        );
    }
    let rows = percentile_rows(report);
    if rows.is_empty() {
        page.note("No per-stage latencies in report.json.");
        return;
    }
    let cats: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    let groups: Vec<BarGroup> = ["p50", "p90", "p99"]
        .iter()
        .enumerate()
        .map(|(k, name)| BarGroup {
            name: name.to_string(),
            color: PALETTE[k].to_string(),
            values: rows.iter().map(|r| r.1[k]).collect(),
        })
        .collect();
    page.chart(
        "latency-stages",
        hbar_chart(
            "latency-stages",
            "Per stage, path and topic: p50 / p90 / p99 (ms)",
            "ms",
            &cats,
            &groups,
        ),
    );
    let table: Vec<Vec<String>> = rows
        .iter()
        .map(|(n, p)| {
            let mut r = vec![n.clone()];
            r.extend(p.iter().map(|v| format!("{v:.2}")));
            r
        })
        .collect();
    page.table(&["stage / topic", "p50 ms", "p90 ms", "p99 ms"], &table);
    page.text(
        "track:* are the tracker's own stages; topic rows are publish→take latencies of the \
         iceoryx2 topics; glass_to_pose is camera publish to pose publish.",
    );
}
