//! The per-process span recorder: a preallocated buffer per thread, appended to one JSON-lines
//! file per process incarnation by [`flush`].
//!
//! Off (the default) every call is one relaxed load and one branch. On, a span is one clock
//! read at its start, one at its end and a push into the calling thread's buffer under that
//! thread's own (uncontended) lock; nothing is allocated per span. A full buffer drops spans
//! (counted, [`dropped`]) until the next flush.

use crate::clock::{monotonic_ns, thread_id};
use crate::TraceError;
use std::cell::OnceCell;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Events one thread keeps between two flushes (a flush each second: 16384 is ~50 spans per
/// frame at 300 frames/s).
pub const THREAD_CAPACITY: usize = 1 << 14;

/// The `frame` argument of a span that belongs to no frame (written without `args`).
pub const NO_FRAME: u64 = u64::MAX;

/// Name and category of the flow events (one flow per frame id).
pub const FLOW_NAME: &str = "frame";

static ENABLED: AtomicBool = AtomicBool::new(false);
static DROPPED: AtomicU64 = AtomicU64::new(0);
static THREADS: Mutex<Vec<Arc<ThreadBuf>>> = Mutex::new(Vec::new());
static SINK: Mutex<Option<Sink>> = Mutex::new(None);

#[derive(Debug, Clone, Copy)]
enum Kind {
    /// A complete span ("ph":"X") of this duration.
    Span { dur_ns: u64 },
    /// A point of flow `id` (the merge gives it its phase: first "s", last "f", else "t").
    Flow,
}

#[derive(Debug, Clone, Copy)]
struct Event {
    name: &'static str,
    ts_ns: u64,
    kind: Kind,
    /// Span: the frame id (`args.frame`); flow: the flow id.
    id: u64,
}

struct ThreadBuf {
    tid: u32,
    name: String,
    events: Mutex<Vec<Event>>,
    described: AtomicBool,
}

struct Sink {
    out: BufWriter<File>,
    path: PathBuf,
    pid: u32,
    /// The buffer swapped with a thread's at flush (same capacity), so flushing allocates
    /// nothing either.
    spare: Vec<Event>,
}

thread_local! {
    static LOCAL: OnceCell<Arc<ThreadBuf>> = const { OnceCell::new() };
}

/// Whether this process records spans.
#[inline]
pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// The clock when recording (CLOCK_MONOTONIC ns), else 0: the start stamp of a span recorded
/// later with [`record`].
#[inline]
pub fn now_ns() -> u64 {
    if enabled() {
        monotonic_ns()
    } else {
        0
    }
}

/// Starts recording: appends to `<dir>/<service>-<pid>.jsonl` (a restarted service is a new
/// process, hence a new file) and names the process `service` in the trace. Returns the file.
pub fn start(dir: &Path, service: &str) -> Result<PathBuf, TraceError> {
    let pid = std::process::id();
    let path = dir.join(format!("{service}-{pid}.jsonl"));
    let io = |e: std::io::Error| TraceError::Io {
        path: path.clone(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(io)?;
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(io)?;
    let mut out = BufWriter::new(file);
    write!(
        out,
        "{{\"ph\":\"M\",\"pid\":{pid},\"tid\":0,\"name\":\"process_name\",\"args\":{{\"name\":"
    )
    .map_err(io)?;
    serde_json::to_writer(&mut out, service).map_err(|e| io(e.into()))?;
    writeln!(out, "}}}}").map_err(io)?;
    out.flush().map_err(io)?;
    let mut sink = SINK.lock().map_err(|_| TraceError::Poisoned)?;
    *sink = Some(Sink {
        out,
        path: path.clone(),
        pid,
        spare: Vec::with_capacity(THREAD_CAPACITY),
    });
    ENABLED.store(true, Ordering::Relaxed);
    Ok(path)
}

/// A span: recorded when dropped, from its creation to then (nothing when not recording).
#[must_use = "a span is recorded when dropped"]
pub struct Span {
    name: &'static str,
    frame: u64,
    start_ns: u64,
}

/// Opens span `name` about `frame` (or [`NO_FRAME`]).
#[inline]
pub fn span(name: &'static str, frame: u64) -> Span {
    Span {
        name,
        frame,
        start_ns: now_ns(),
    }
}

impl Span {
    /// Adds a point of flow `id` inside this span, now (links it to the other spans of `id`).
    #[inline]
    pub fn flow(&self, id: u64) {
        if self.start_ns != 0 {
            flow_at(id, monotonic_ns());
        }
    }

    /// When the span started (0 when not recording).
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }
}

impl Drop for Span {
    #[inline]
    fn drop(&mut self) {
        if self.start_ns != 0 {
            let end = monotonic_ns();
            push(Event {
                name: self.name,
                ts_ns: self.start_ns,
                kind: Kind::Span {
                    dur_ns: end.saturating_sub(self.start_ns),
                },
                id: self.frame,
            });
        }
    }
}

/// Records span `name` of `frame` that an existing timer measured: it started at `start_ns`
/// (from [`now_ns`]; 0 = not recording, nothing happens) and lasted `dur_ns`.
#[inline]
pub fn record(name: &'static str, frame: u64, start_ns: u64, dur_ns: u64) {
    if start_ns != 0 && enabled() {
        push(Event {
            name,
            ts_ns: start_ns,
            kind: Kind::Span { dur_ns },
            id: frame,
        });
    }
}

/// [`record`], with a point of flow `flow` in the middle of the span.
#[inline]
pub fn record_with_flow(name: &'static str, frame: u64, start_ns: u64, dur_ns: u64, flow: u64) {
    record(name, frame, start_ns, dur_ns);
    if start_ns != 0 {
        flow_at(flow, start_ns + dur_ns / 2);
    }
}

/// Adds a point of flow `id` at `ts_ns`; it binds to the calling thread's span enclosing
/// `ts_ns` (record one around it).
#[inline]
pub fn flow_at(id: u64, ts_ns: u64) {
    if ts_ns != 0 && enabled() {
        push(Event {
            name: FLOW_NAME,
            ts_ns,
            kind: Kind::Flow,
            id,
        });
    }
}

/// Spans dropped because a thread's buffer was full before a flush.
pub fn dropped() -> u64 {
    DROPPED.load(Ordering::Relaxed)
}

fn push(ev: Event) {
    LOCAL.with(|local| {
        let buf = local.get_or_init(register);
        if let Ok(mut v) = buf.events.lock() {
            if v.len() < v.capacity() {
                v.push(ev);
                return;
            }
        }
        DROPPED.fetch_add(1, Ordering::Relaxed);
    });
}

/// The calling thread's buffer, created on its first span (one allocation per thread).
fn register() -> Arc<ThreadBuf> {
    let tid = thread_id();
    let name = std::thread::current()
        .name()
        .map_or_else(|| format!("thread-{tid}"), str::to_string);
    let buf = Arc::new(ThreadBuf {
        tid,
        name,
        events: Mutex::new(Vec::with_capacity(THREAD_CAPACITY)),
        described: AtomicBool::new(false),
    });
    if let Ok(mut threads) = THREADS.lock() {
        threads.push(buf.clone());
    }
    buf
}

/// Appends every thread's recorded events to the process's file (no-op when not recording).
/// Call it periodically (the service runtime does, with its stats) and before exit, so a killed
/// process loses at most the last period.
pub fn flush() -> Result<(), TraceError> {
    if !enabled() {
        return Ok(());
    }
    let mut guard = SINK.lock().map_err(|_| TraceError::Poisoned)?;
    let Some(sink) = guard.as_mut() else {
        return Ok(());
    };
    let threads = THREADS.lock().map_err(|_| TraceError::Poisoned)?;
    let Sink {
        out,
        path,
        pid,
        spare,
    } = sink;
    let io = |e: std::io::Error| TraceError::Io {
        path: path.clone(),
        message: e.to_string(),
    };
    for t in threads.iter() {
        if !t.described.swap(true, Ordering::Relaxed) {
            write!(
                out,
                "{{\"ph\":\"M\",\"pid\":{pid},\"tid\":{},\"name\":\"thread_name\",\"args\":{{\"name\":",
                t.tid
            )
            .map_err(io)?;
            serde_json::to_writer(&mut *out, &t.name).map_err(|e| io(e.into()))?;
            writeln!(out, "}}}}").map_err(io)?;
        }
        if let Ok(mut v) = t.events.lock() {
            std::mem::swap(&mut *v, spare);
        }
        for ev in spare.iter() {
            write_event(out, *pid, t.tid, ev).map_err(io)?;
        }
        spare.clear();
    }
    out.flush().map_err(io)
}

/// Microseconds with three decimals, from nanoseconds, without floating point.
struct Micros(u64);

impl std::fmt::Display for Micros {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{:03}", self.0 / 1000, self.0 % 1000)
    }
}

fn write_event(out: &mut impl Write, pid: u32, tid: u32, ev: &Event) -> std::io::Result<()> {
    write!(
        out,
        "{{\"pid\":{pid},\"tid\":{tid},\"ts\":{},",
        Micros(ev.ts_ns)
    )?;
    match ev.kind {
        Kind::Span { dur_ns } => {
            write!(out, "\"ph\":\"X\",\"dur\":{},\"name\":", Micros(dur_ns))?;
            serde_json::to_writer(&mut *out, ev.name)?;
            if ev.id == NO_FRAME {
                writeln!(out, "}}")
            } else {
                writeln!(out, ",\"args\":{{\"frame\":{}}}}}", ev.id)
            }
        }
        Kind::Flow => writeln!(
            out,
            "\"ph\":\"t\",\"name\":\"{FLOW_NAME}\",\"cat\":\"{FLOW_NAME}\",\"id\":{},\"bp\":\"e\"}}",
            ev.id
        ),
    }
}
