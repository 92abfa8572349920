//! The fault timeline: per service, when each fault was injected, detected and repaired;
//! under it, which frames were tracked, recovering, or without pose (`frames.csv`).

use super::{cell, Inputs};
use crate::page::Page;
use crate::run_dir::{at, RunDir};
use crate::svg::{timeline, Lane};
use serde_json::Value;

const NOT_TRACKED: &str = "#bbbbbb";
const NO_POSE: &str = "#d62728";
const RECOVERING: &str = "#e69f00";

/// Spans of consecutive frames (by sequence number) in one non-ok condition.
fn tracking_lane(run: &RunDir) -> Option<Lane> {
    let (first, last) = (
        run.frames.first()?.seq,
        run.frames.iter().map(|f| f.seq).max()?,
    );
    let stride = {
        let mut d: Vec<u64> = run
            .frames
            .windows(2)
            .filter(|w| w[1].seq > w[0].seq)
            .map(|w| w[1].seq - w[0].seq)
            .collect();
        d.sort_unstable();
        d.get(d.len() / 2).copied().unwrap_or(1).max(1)
    };
    let mut by_seq = std::collections::BTreeMap::new();
    for f in &run.frames {
        by_seq.insert(f.seq, f.state.as_str());
    }
    let class = |seq: u64| -> Option<(&'static str, &'static str)> {
        match by_seq.get(&seq) {
            None => Some((NOT_TRACKED, "not tracked")),
            Some(&"ok") => None,
            Some(&"recovering") => Some((RECOVERING, "recovering")),
            Some(_) => Some((NO_POSE, "no pose")),
        }
    };
    let mut spans = Vec::new();
    let mut open: Option<(u64, (&str, &str))> = None;
    let mut seq = first;
    while seq <= last + stride {
        let c = if seq > last { None } else { class(seq) };
        match (open, c) {
            (Some((s, oc)), c) if c != Some(oc) => {
                let n = (seq - s) / stride;
                spans.push((
                    s as f64,
                    seq as f64,
                    oc.0.to_string(),
                    format!("frames {s}–{}: {} ({n} frames)", seq - stride, oc.1),
                ));
                open = c.map(|c| (seq, c));
            }
            (None, Some(c)) => open = Some((seq, c)),
            _ => {}
        }
        seq += stride;
    }
    Some(Lane {
        name: "tracking".into(),
        spans,
        events: Vec::new(),
    })
}

fn ms(f: &Value, k: &str) -> Option<f64> {
    f.get(k).and_then(Value::as_f64)
}

/// Writes the fault section.
pub fn faults(inp: &Inputs, page: &mut Page) {
    page.section("faults", "Faults and tracking timeline");
    let run = inp.run;
    let faults: Vec<&Value> = at(&run.report, "faults")
        .and_then(Value::as_array)
        .map(|a| a.iter().collect())
        .unwrap_or_default();
    let period = run.seconds_per_seq();
    let mut lanes: Vec<Lane> = ["camera", "depth", "slam"]
        .iter()
        .map(|s| Lane {
            name: s.to_string(),
            spans: Vec::new(),
            events: Vec::new(),
        })
        .collect();
    let mut rows = Vec::new();
    for f in &faults {
        let service = f.get("service").and_then(Value::as_str).unwrap_or("?");
        let name = f.get("fault").and_then(Value::as_str).unwrap_or("?");
        let Some(seq) = f.get("camera_seq").and_then(Value::as_f64) else {
            continue;
        };
        let after = |k: &str| -> Option<f64> { Some(seq + ms(f, k)? / 1000.0 / period?) };
        let lane = match lanes.iter().position(|l| l.name == service) {
            Some(i) => i,
            None => {
                lanes.push(Lane {
                    name: service.to_string(),
                    spans: Vec::new(),
                    events: Vec::new(),
                });
                lanes.len() - 1
            }
        };
        let l = &mut lanes[lane];
        l.events.push((
            seq,
            "#000000".into(),
            format!("{name}: injected at frame {seq:.0}"),
        ));
        if let Some(d) = after("detected_after_ms") {
            l.events.push((
                d,
                "#f0e442".into(),
                format!(
                    "{name}: detected after {} ms",
                    cell(ms(f, "detected_after_ms"), 0)
                ),
            ));
        }
        let end = after("restarted_after_ms").or_else(|| after("resumed_after_ms"));
        if let Some(e) = end {
            l.spans.push((
                seq,
                e,
                "#cc79a7".into(),
                format!(
                    "{name}: {}",
                    f.get("outcome").and_then(Value::as_str).unwrap_or("")
                ),
            ));
        }
        if let Some(r) = after("restarted_after_ms") {
            l.events.push((
                r,
                "#009e73".into(),
                format!(
                    "{name}: restarted after {} ms",
                    cell(ms(f, "restarted_after_ms"), 0)
                ),
            ));
        }
        rows.push(vec![
            name.to_string(),
            format!("{seq:.0}"),
            cell(ms(f, "detected_after_ms"), 0),
            cell(ms(f, "restarted_after_ms").or(ms(f, "resumed_after_ms")), 0),
            cell(ms(f, "frames_without_pose"), 0),
            cell(ms(f, "learning_steps_redone"), 0),
            cell(ms(f, "trajectory_jump"), 3),
            f.get("outcome")
                .and_then(Value::as_str)
                .unwrap_or("")
                .to_string(),
        ]);
    }
    if let Some(t) = tracking_lane(run) {
        lanes.push(t);
    }
    let seqs = run.frames.iter().map(|f| f.seq as f64);
    let (lo, hi) = seqs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| {
        (a.min(s), b.max(s))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        page.note(&format!(
            "No timeline: {}/frames.csv is missing or empty.",
            run.path.display()
        ));
        return;
    }
    page.chart(
        "fault-timeline",
        timeline(
            "fault-timeline",
            "Faults (◆ injected / detected / restarted) and frames without pose",
            "frame",
            (lo, hi),
            &lanes,
        ),
    );
    if faults.is_empty() {
        page.text("No fault schedule in this run (sol run --faults).");
    } else {
        page.table(
            &[
                "fault",
                "frame",
                "detected ms",
                "restarted / resumed ms",
                "frames without pose",
                "steps redone",
                "seam jump (m, estimate's units)",
                "outcome",
            ],
            &rows,
        );
    }
    if let Some(ev) = at(&run.report, "watchdog.events").and_then(Value::as_array) {
        let rows: Vec<Vec<String>> = ev
            .iter()
            .map(|e| {
                let s = |k: &str| e.get(k).and_then(Value::as_str).unwrap_or("").to_string();
                vec![
                    s("service"),
                    s("kind"),
                    cell(ms(e, "since_s"), 2),
                    cell(ms(e, "detected_after_ms"), 0),
                    cell(ms(e, "lasted_ms"), 0),
                    s("outcome"),
                ]
            })
            .collect();
        if !rows.is_empty() {
            page.table(
                &[
                    "watchdog",
                    "kind",
                    "since s",
                    "detected after ms",
                    "lasted ms",
                    "outcome",
                ],
                &rows,
            );
        }
    }
    page.text(
        "Tracking lane: grey = frame never reached the tracker, red = tracked without pose, \
         orange = recovering; times after injection are converted to frames at the dataset's \
         frame period.",
    );
}
