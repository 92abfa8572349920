//! sol-trace: spans of every sol process on one time axis, for `sol run --trace FILE.json`.
//!
//! - [`span`] / [`record`]: complete spans ("ph":"X") named by stage (`decode`, `inference`,
//!   `tracking`, `local BA`, `learning step`, …) with the frame id in `args.frame`, stamped
//!   with CLOCK_MONOTONIC ([`clock`]), which all processes of a machine share; `pid` is the
//!   process, `tid` the kernel thread id.
//! - [`Span::flow`] / [`flow_at`]: a point of the flow of one frame id; the merge links a
//!   frame's points across processes in time order (capture → depth → tracking → keyframe →
//!   learning → the first inference with refiners learned from it).
//! - Off by default: until [`start`] is called every call costs one branch. On, each thread
//!   records into its own preallocated buffer ([`recorder::THREAD_CAPACITY`] events), and
//!   [`flush`] appends them to `<dir>/<service>-<pid>.jsonl`, one file per process
//!   incarnation, so a restarted service adds a file and a killed one keeps what it flushed.
//! - [`merge::write_merged`] joins the files into one `{"traceEvents":[…],
//!   "displayTimeUnit":"ms"}` document for the Perfetto UI and `chrome://tracing`;
//!   [`check::check`] validates one.
//!
//! ```
//! let dir = tempfile::tempdir().unwrap();
//! sol_trace::start(dir.path(), "example").unwrap();
//! {
//!     let s = sol_trace::span("decode", 7);
//!     s.flow(7);
//! }
//! sol_trace::flush().unwrap();
//! let (trace, stats) = sol_trace::merge::merge_dir(dir.path(), None).unwrap();
//! assert_eq!(stats.spans, 1);
//! let checked = sol_trace::check::check(&trace).unwrap();
//! assert_eq!(checked.spans_per_process["example"], 1);
//! ```
#![warn(missing_docs)]

pub mod check;
pub mod clock;
pub mod merge;
pub mod recorder;

pub use recorder::{
    dropped, enabled, flow_at, flush, now_ns, record, record_with_flow, span, start, Span, NO_FRAME,
};

use std::path::PathBuf;

/// Errors of the recorder, the merge and the check.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// A trace file could not be written or read.
    #[error("trace file {path}: {message}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A thread panicked while holding the recorder's lock.
    #[error("trace recorder lock poisoned")]
    Poisoned,
    /// A merged trace breaks a rule of [`check::check`].
    #[error("invalid trace: {0}")]
    Invalid(String),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::thread_cpu_ns;
    use serde_json::json;

    /// The whole path in one test (the recorder is process-wide): two threads, nested spans,
    /// post-hoc spans, a flow across them, a second "process" file, merge and check.
    #[test]
    fn records_flushes_merges_and_checks() {
        let dir = tempfile::tempdir().unwrap();
        // Off: nothing is recorded and no file appears.
        drop(span("off", 1));
        assert_eq!(now_ns(), 0);
        flush().unwrap();
        let t0 = clock::monotonic_ns();
        start(dir.path(), "svc").unwrap();
        {
            let outer = span("tracking", 3);
            let inner_start = now_ns();
            std::thread::sleep(std::time::Duration::from_millis(1));
            record("extract", 3, inner_start, 500_000);
            outer.flow(3);
        }
        std::thread::Builder::new()
            .name("learner".into())
            .spawn(|| {
                let s = span("learning step", 3);
                std::thread::sleep(std::time::Duration::from_millis(1));
                s.flow(3);
            })
            .unwrap()
            .join()
            .unwrap();
        {
            let lone = span("idle", NO_FRAME);
            lone.flow(99); // a flow seen once links nothing: left out
        }
        flush().unwrap();
        // A second incarnation of another service, written by hand like the recorder does.
        let other = dir.path().join("camera-1.jsonl");
        let ts = t0 as f64 / 1e3;
        let lines = [
            json!({"ph":"M","pid":1,"tid":0,"name":"process_name","args":{"name":"camera"}}),
            json!({"ph":"X","pid":1,"tid":1,"ts":ts,"dur":1.0,"name":"publish","args":{"frame":3}}),
            json!({"ph":"t","pid":1,"tid":1,"ts":ts + 0.5,"name":"frame","cat":"frame","id":3,"bp":"e"}),
        ];
        let text: String = lines.iter().map(|l| format!("{l}\n")).collect();
        std::fs::write(&other, text + "{\"truncated\n").unwrap();
        let t1 = clock::monotonic_ns();
        let out = dir.path().join("merged/trace.json");
        let stats = merge::write_merged(dir.path(), &out, Some((t0, t1))).unwrap();
        assert_eq!(stats.files, 2);
        assert_eq!(stats.spans, 5);
        assert_eq!(stats.flows, 1);
        assert_eq!(stats.bad_lines, 1);
        let trace: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        let c = check::check(&trace).unwrap();
        assert_eq!(c.spans_per_process["svc"], 4);
        assert_eq!(c.spans_per_process["camera"], 1);
        assert!(c.names_per_process["svc"].contains("learning step"));
        assert_eq!(c.flow_ids.iter().copied().collect::<Vec<_>>(), vec![3]);
        let phases: Vec<&str> = trace["traceEvents"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["cat"] == "frame")
            .map(|e| e["ph"].as_str().unwrap())
            .collect();
        assert_eq!(phases, vec!["s", "t", "f"]);
        let thread_names: Vec<&str> = trace["traceEvents"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["name"] == "thread_name")
            .filter_map(|e| e["args"]["name"].as_str())
            .collect();
        assert!(thread_names.contains(&"learner"), "{thread_names:?}");
        assert_eq!(dropped(), 0);
    }

    /// The cost of one span with a flow point, off and on (flushes included), in thread CPU
    /// time: `cargo test --release -p sol-trace -- --ignored span_cost --nocapture`.
    #[test]
    #[ignore = "benchmark"]
    fn span_cost() {
        const N: u64 = 200_000;
        let per_span = |n: u64| {
            let t0 = thread_cpu_ns();
            for i in 0..n {
                let s = span("tracking", i);
                s.flow(i);
                drop(s);
                if i % 4096 == 4095 {
                    flush().unwrap();
                }
            }
            flush().unwrap();
            (thread_cpu_ns() - t0) as f64 / n as f64
        };
        let off = per_span(N);
        let dir = tempfile::tempdir().unwrap();
        start(dir.path(), "bench").unwrap();
        let on = per_span(N);
        println!(
            "span + flow point: off {off:.1} ns, on {on:.1} ns (thread CPU, flushes included)"
        );
        assert_eq!(dropped(), 0);
    }

    #[test]
    fn check_refuses_broken_traces() {
        let span = |tid: u64, ts: f64, dur: f64| json!({"ph":"X","pid":1,"tid":tid,"ts":ts,"dur":dur,"name":"a"});
        let flow = |ph: &str, ts: f64| json!({"ph":ph,"pid":1,"tid":1,"ts":ts,"name":"frame","cat":"frame","id":5,"bp":"e"});
        let doc = |events: Vec<serde_json::Value>| json!({"traceEvents": events, "displayTimeUnit": "ms"});
        let good = doc(vec![
            span(1, 0.0, 10.0),
            flow("s", 1.0),
            span(1, 2.0, 3.0),
            span(1, 20.0, 5.0),
            flow("f", 21.0),
        ]);
        check::check(&good).unwrap();
        // Partial overlap on one thread.
        let overlap = doc(vec![span(1, 0.0, 10.0), span(1, 5.0, 10.0)]);
        assert!(check::check(&overlap).is_err());
        // Out of order on one thread.
        let unordered = doc(vec![span(1, 5.0, 1.0), span(1, 0.0, 1.0)]);
        assert!(check::check(&unordered).is_err());
        // A flow without its end, and a flow point outside every span.
        let open = doc(vec![span(1, 0.0, 10.0), flow("s", 1.0)]);
        assert!(check::check(&open).is_err());
        let unbound = doc(vec![span(1, 0.0, 10.0), flow("s", 1.0), flow("f", 15.0)]);
        assert!(check::check(&unbound).is_err());
        // Outside the run's window.
        let mut late = doc(vec![span(1, 0.0, 10.0)]);
        late["otherData"] = json!({"run_start_us": 0.0, "run_end_us": 5.0});
        assert!(check::check(&late).is_err());
        assert!(check::check(&json!({"traceEvents": []})).is_err());
    }
}
