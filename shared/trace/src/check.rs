//! Structural check of a merged trace: what Perfetto and `chrome://tracing` need to show it
//! (and what a broken recorder or merge would get wrong).

use crate::TraceError;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};

/// Slack for comparing microsecond stamps (the files round to the nanosecond).
const TOL_US: f64 = 0.002;

/// What a valid trace holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TraceCheck {
    /// Complete spans per process name (`process_name` metadata; `pid-N` without it).
    pub spans_per_process: BTreeMap<String, usize>,
    /// Span names per process name.
    pub names_per_process: BTreeMap<String, BTreeSet<String>>,
    /// Flow ids (each with one "s" and one "f").
    pub flow_ids: BTreeSet<u64>,
    /// `args.frame` of every span that has one.
    pub frames: BTreeSet<u64>,
}

struct SpanRef {
    start: f64,
    end: f64,
}

/// `(pid, tid)`.
type Thread = (u64, u64);

struct FlowPoint {
    ph: String,
    ts: f64,
    thread: Thread,
}

fn invalid(msg: String) -> TraceError {
    TraceError::Invalid(msg)
}

/// Checks `trace`: a `traceEvents` array and `displayTimeUnit`; every event with `ph`, integer
/// `pid`/`tid` and a numeric `ts`; complete spans with a name and `dur ≥ 0`; timestamps
/// non-decreasing per thread in file order; spans of one thread nested, never overlapping in
/// part; every flow id with exactly one "s" before one "f" (and its "t"s between), each flow
/// point inside a span of its thread (`"bp":"e"` binds it there); and, when `otherData` gives
/// the run's window, every stamp inside it.
pub fn check(trace: &Value) -> Result<TraceCheck, TraceError> {
    let events = trace
        .get("traceEvents")
        .and_then(Value::as_array)
        .ok_or_else(|| invalid("no traceEvents array".into()))?;
    if trace
        .get("displayTimeUnit")
        .and_then(Value::as_str)
        .is_none()
    {
        return Err(invalid("no displayTimeUnit".into()));
    }
    let window = trace.get("otherData").and_then(|o| {
        Some((
            o.get("run_start_us")?.as_f64()?,
            o.get("run_end_us")?.as_f64()?,
        ))
    });
    let mut c = Collector {
        window,
        ..Collector::default()
    };
    for (i, e) in events.iter().enumerate() {
        c.add(i, e)?;
    }
    c.finish()
}

/// What [`check`] gathers while it reads the events in file order.
#[derive(Default)]
struct Collector {
    window: Option<(f64, f64)>,
    names: BTreeMap<u64, String>,
    spans: BTreeMap<Thread, Vec<SpanRef>>,
    last_ts: BTreeMap<Thread, f64>,
    flows: BTreeMap<u64, Vec<FlowPoint>>,
    span_pids: Vec<(u64, String)>,
    out: TraceCheck,
}

fn field<'a>(e: &'a Value, i: usize, key: &str, what: &str) -> Result<&'a Value, TraceError> {
    e.get(key)
        .ok_or_else(|| invalid(format!("event {i} has no {what}")))
}

impl Collector {
    /// One event: metadata (process names), or a stamped span / flow point.
    fn add(&mut self, i: usize, e: &Value) -> Result<(), TraceError> {
        let not = |what: &str| invalid(format!("event {i} has no {what}"));
        let ph = field(e, i, "ph", "ph")?.as_str().ok_or_else(|| not("ph"))?;
        let pid = field(e, i, "pid", "pid")?
            .as_u64()
            .ok_or_else(|| not("integer pid"))?;
        let tid = field(e, i, "tid", "tid")?
            .as_u64()
            .ok_or_else(|| not("integer tid"))?;
        if ph == "M" {
            if e.get("name").and_then(Value::as_str) == Some("process_name") {
                if let Some(n) = e.pointer("/args/name").and_then(Value::as_str) {
                    self.names.insert(pid, n.to_string());
                }
            }
            return Ok(());
        }
        let ts = field(e, i, "ts", "ts")?
            .as_f64()
            .ok_or_else(|| not("numeric ts"))?;
        let key = (pid, tid);
        let last = self.last_ts.entry(key).or_insert(f64::MIN);
        if ts + TOL_US < *last {
            return Err(invalid(format!(
                "event {i}: ts {ts} before {last} on pid {pid} tid {tid}"
            )));
        }
        *last = ts;
        if let Some((start, end)) = self.window {
            if ts < start - TOL_US || ts > end + TOL_US {
                return Err(invalid(format!(
                    "event {i}: ts {ts} outside the run [{start}, {end}]"
                )));
            }
        }
        match ph {
            "X" => self.add_span(i, e, key, ts),
            "s" | "t" | "f" => {
                let id = field(e, i, "id", "flow id")?
                    .as_u64()
                    .ok_or_else(|| not("integer flow id"))?;
                self.flows.entry(id).or_default().push(FlowPoint {
                    ph: ph.to_string(),
                    ts,
                    thread: key,
                });
                Ok(())
            }
            other => Err(invalid(format!("event {i}: unexpected ph {other:?}"))),
        }
    }

    fn add_span(&mut self, i: usize, e: &Value, key: Thread, ts: f64) -> Result<(), TraceError> {
        let name = e
            .get("name")
            .and_then(Value::as_str)
            .ok_or_else(|| invalid(format!("span {i} has no name")))?;
        let dur = e
            .get("dur")
            .and_then(Value::as_f64)
            .filter(|d| *d >= 0.0)
            .ok_or_else(|| invalid(format!("span {i} has no dur >= 0")))?;
        if let Some((_, end)) = self.window {
            if ts + dur > end + TOL_US {
                return Err(invalid(format!("span {i} ends after the run")));
            }
        }
        if let Some(f) = e.pointer("/args/frame").and_then(Value::as_u64) {
            self.out.frames.insert(f);
        }
        self.span_pids.push((key.0, name.to_string()));
        self.spans.entry(key).or_default().push(SpanRef {
            start: ts,
            end: ts + dur,
        });
        Ok(())
    }

    /// The checks over whole threads and flows, and the per-process counts.
    fn finish(mut self) -> Result<TraceCheck, TraceError> {
        for ((pid, tid), list) in &self.spans {
            check_nesting(list).map_err(|m| invalid(format!("pid {pid} tid {tid}: {m}")))?;
        }
        for (id, points) in &self.flows {
            check_flow(points, &self.spans).map_err(|m| invalid(format!("flow {id}: {m}")))?;
            self.out.flow_ids.insert(*id);
        }
        for (pid, name) in self.span_pids {
            let process = self
                .names
                .get(&pid)
                .cloned()
                .unwrap_or_else(|| format!("pid-{pid}"));
            *self
                .out
                .spans_per_process
                .entry(process.clone())
                .or_insert(0) += 1;
            self.out
                .names_per_process
                .entry(process)
                .or_default()
                .insert(name);
        }
        Ok(self.out)
    }
}

/// One flow: one "s" and one "f", every point between them and inside a span of its thread.
fn check_flow(points: &[FlowPoint], spans: &BTreeMap<Thread, Vec<SpanRef>>) -> Result<(), String> {
    let starts = points.iter().filter(|p| p.ph == "s").count();
    let ends = points.iter().filter(|p| p.ph == "f").count();
    if starts != 1 || ends != 1 {
        return Err(format!("{starts} starts and {ends} ends"));
    }
    let s_ts = points.iter().find(|p| p.ph == "s").map_or(0.0, |p| p.ts);
    let f_ts = points.iter().find(|p| p.ph == "f").map_or(0.0, |p| p.ts);
    for p in points {
        if p.ts + TOL_US < s_ts || p.ts > f_ts + TOL_US {
            return Err(format!("{} at {} outside s..f", p.ph, p.ts));
        }
        if !spans.get(&p.thread).is_some_and(|l| encloses(l, p.ts)) {
            let (pid, tid) = p.thread;
            return Err(format!(
                "{} at {} in no span of pid {pid} tid {tid}",
                p.ph, p.ts
            ));
        }
    }
    Ok(())
}

/// Spans of one thread, in start order: each either ends before the next starts or contains
/// it whole.
fn check_nesting(list: &[SpanRef]) -> Result<(), String> {
    let mut order: Vec<&SpanRef> = list.iter().collect();
    // Equal starts: the longer (outer) first.
    order.sort_by(|a, b| a.start.total_cmp(&b.start).then(b.end.total_cmp(&a.end)));
    let mut stack: Vec<f64> = Vec::new();
    for s in order {
        while stack.last().is_some_and(|&end| end <= s.start + TOL_US) {
            stack.pop();
        }
        if let Some(&end) = stack.last() {
            if s.end > end + TOL_US {
                return Err(format!(
                    "span [{}, {}] overlaps the end {end} of an enclosing one",
                    s.start, s.end
                ));
            }
        }
        stack.push(s.end);
    }
    Ok(())
}

/// Whether a span of `list` (file order = start order) holds `ts`.
fn encloses(list: &[SpanRef], ts: f64) -> bool {
    let n = list.partition_point(|s| s.start <= ts + TOL_US);
    list[..n].iter().rev().any(|s| s.end + TOL_US >= ts)
}
