//! Merges the per-process files of a run (`<dir>/*.jsonl`, [`crate::start`]) into one
//! Chrome-trace / Perfetto JSON document.
//!
//! Flow points are recorded without a phase (a service does not know whether it is the first
//! or the last to see a frame): here each flow id's points are put in time order and the first
//! becomes "s", the last "f", those between "t"; an id seen once links nothing and is left out.

use crate::TraceError;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// What [`merge_dir`] read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MergeStats {
    /// Per-process files read.
    pub files: usize,
    /// Complete spans.
    pub spans: usize,
    /// Flows (ids linking two points or more).
    pub flows: usize,
    /// Lines that did not parse (a process killed in the middle of a write).
    pub bad_lines: usize,
}

fn ts_of(v: &Value) -> f64 {
    v.get("ts").and_then(Value::as_f64).unwrap_or(0.0)
}

/// Reads every `*.jsonl` file of `dir` and returns the merged trace
/// (`{"traceEvents":[...],"displayTimeUnit":"ms","otherData":{...}}`): metadata first, then
/// the events in time order. `window_ns` (the run's start and end, CLOCK_MONOTONIC) goes into
/// `otherData` as `run_start_us` / `run_end_us`.
pub fn merge_dir(
    dir: &Path,
    window_ns: Option<(u64, u64)>,
) -> Result<(Value, MergeStats), TraceError> {
    let mut stats = MergeStats::default();
    let mut meta = Vec::new();
    let mut events = Vec::new();
    let mut flows: BTreeMap<u64, Vec<Value>> = BTreeMap::new();
    let entries = std::fs::read_dir(dir).map_err(|e| TraceError::Io {
        path: dir.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut files: Vec<_> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
        .collect();
    files.sort();
    for path in &files {
        let text = std::fs::read_to_string(path).map_err(|e| TraceError::Io {
            path: path.clone(),
            message: e.to_string(),
        })?;
        stats.files += 1;
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let Ok(v) = serde_json::from_str::<Value>(line) else {
                stats.bad_lines += 1;
                continue;
            };
            match v.get("ph").and_then(Value::as_str) {
                Some("M") => meta.push(v),
                Some("t") => match v.get("id").and_then(Value::as_u64) {
                    Some(id) => flows.entry(id).or_default().push(v),
                    None => stats.bad_lines += 1,
                },
                Some("X") => {
                    stats.spans += 1;
                    events.push(v);
                }
                _ => stats.bad_lines += 1,
            }
        }
    }
    for points in flows.values_mut().filter(|p| p.len() >= 2) {
        points.sort_by(|a, b| ts_of(a).total_cmp(&ts_of(b)));
        let last = points.len() - 1;
        for (i, p) in points.iter_mut().enumerate() {
            let ph = match i {
                0 => "s",
                i if i == last => "f",
                _ => "t",
            };
            p["ph"] = json!(ph);
        }
        stats.flows += 1;
        events.append(points);
    }
    // Stable: a span and the flow point at its very start keep the span first.
    events.sort_by(|a, b| ts_of(a).total_cmp(&ts_of(b)));
    meta.extend(events);
    let mut other = json!({ "source": "sol run --trace" });
    if let Some((start, end)) = window_ns {
        other["run_start_us"] = json!(start as f64 / 1e3);
        other["run_end_us"] = json!(end as f64 / 1e3);
    }
    Ok((
        json!({ "traceEvents": meta, "displayTimeUnit": "ms", "otherData": other }),
        stats,
    ))
}

/// [`merge_dir`], written to `out` (compact JSON).
pub fn write_merged(
    dir: &Path,
    out: &Path,
    window_ns: Option<(u64, u64)>,
) -> Result<MergeStats, TraceError> {
    let (trace, stats) = merge_dir(dir, window_ns)?;
    let io = |e: std::io::Error| TraceError::Io {
        path: out.to_path_buf(),
        message: e.to_string(),
    };
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io)?;
    }
    let file = std::fs::File::create(out).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    serde_json::to_writer(&mut w, &trace).map_err(|e| io(e.into()))?;
    std::io::Write::flush(&mut w).map_err(io)?;
    Ok(stats)
}
