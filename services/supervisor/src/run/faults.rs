//! The fault schedule of `sol run --faults`: kill or stall a service at a time or frame,
//! watch how the supervisor notices and restarts it, and report each fault in `report.json`.
//!
//! Grammar (entries separated by commas, spaces ignored):
//!
//! ```text
//! schedule := entry ("," entry)*
//! entry    := action ":" service "@" when
//! action   := "kill"                      SIGKILL
//!           | "stall"                     SIGSTOP, then SIGCONT after the duration
//! service  := "camera" | "depth" | "slam"
//! when     := time | "frame:" N           N = the camera's frame sequence number
//! time     := NUMBER ("s" | "ms")
//! stall    := "stall:" service "@" when "+" time
//! ```
//!
//! e.g. `kill:depth@10s, stall:slam@12s+800ms, kill:camera@frame:200`. A malformed schedule
//! is refused before anything starts, with the entry and what is wrong in it.

use super::children::ServiceProc;
use serde_json::{json, Value};
use sol_messages::{ServiceKind, NO_SEQ};
use std::time::{Duration, Instant};

/// What a fault does to the service's current instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultAction {
    /// SIGKILL.
    Kill,
    /// SIGSTOP, and SIGCONT after this long (unless the watchdog killed it meanwhile).
    Stall(Duration),
}

/// When a fault fires.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultTrigger {
    /// This long after the services were started.
    After(Duration),
    /// Once the camera reports this frame sequence number (or a later one).
    Frame(u64),
}

/// One entry of the schedule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fault {
    /// What is done.
    pub action: FaultAction,
    /// To which service.
    pub service: ServiceKind,
    /// When.
    pub trigger: FaultTrigger,
    /// The entry as written (for the report and the log).
    pub text: String,
}

/// A parsed `--faults` value (what clap hands over).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FaultSchedule(pub Vec<Fault>);

/// clap's value parser of `--faults`.
pub fn parse_arg(s: &str) -> Result<FaultSchedule, String> {
    parse_schedule(s).map(FaultSchedule)
}

/// Parses a `--faults` schedule (see the module documentation); the error names the entry
/// and what is wrong in it.
pub fn parse_schedule(s: &str) -> Result<Vec<Fault>, String> {
    let entries: Vec<&str> = s.split(',').map(str::trim).collect();
    if entries.iter().all(|e| e.is_empty()) {
        return Err("empty fault schedule".into());
    }
    entries
        .into_iter()
        .map(|e| parse_entry(e).map_err(|why| format!("fault `{e}`: {why}")))
        .collect()
}

fn parse_entry(e: &str) -> Result<Fault, String> {
    let e_compact: String = e.chars().filter(|c| !c.is_whitespace()).collect();
    let (action, rest) = e_compact
        .split_once(':')
        .ok_or("expected ACTION:SERVICE@WHEN, e.g. kill:depth@10s")?;
    let (service, when) = rest
        .split_once('@')
        .ok_or("expected SERVICE@WHEN after the action, e.g. depth@10s")?;
    let service = match service {
        "camera" => ServiceKind::Camera,
        "depth" => ServiceKind::Depth,
        "slam" => ServiceKind::Slam,
        other => return Err(format!("unknown service `{other}` (camera, depth, slam)")),
    };
    let (when, duration) = match when.split_once('+') {
        Some((w, d)) => (w, Some(parse_time(d)?)),
        None => (when, None),
    };
    let action = match (action, duration) {
        ("kill", None) => FaultAction::Kill,
        ("kill", Some(_)) => return Err("a kill takes no +DURATION".into()),
        ("stall", Some(d)) if !d.is_zero() => FaultAction::Stall(d),
        ("stall", _) => return Err("a stall needs +DURATION > 0, e.g. stall:slam@12s+800ms".into()),
        (other, _) => return Err(format!("unknown action `{other}` (kill, stall)")),
    };
    let trigger = match when.strip_prefix("frame:") {
        Some(n) => FaultTrigger::Frame(
            n.parse()
                .map_err(|_| format!("frame number `{n}` is not a non-negative integer"))?,
        ),
        None => FaultTrigger::After(parse_time(when)?),
    };
    Ok(Fault {
        action,
        service,
        trigger,
        text: e_compact,
    })
}

/// `12s`, `0.5s`, `800ms`.
fn parse_time(t: &str) -> Result<Duration, String> {
    let (num, scale) = if let Some(n) = t.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = t.strip_suffix('s') {
        (n, 1.0)
    } else {
        return Err(format!(
            "time `{t}` needs a unit: s or ms (e.g. 10s, 800ms)"
        ));
    };
    let v: f64 = num
        .parse()
        .map_err(|_| format!("time `{t}`: `{num}` is not a number"))?;
    if !v.is_finite() || v < 0.0 || v * scale > 86_400.0 {
        return Err(format!("time `{t}` must be between 0 and one day"));
    }
    Ok(Duration::from_secs_f64(v * scale))
}

/// What happened to one fault during the run.
#[derive(Debug, Clone, Default)]
struct FaultRecord {
    injected_at: Option<Instant>,
    pid: u32,
    restarts_before: u32,
    camera_seq: Option<u64>,
    /// SIGCONT sent (a stall the watchdog did not kill first).
    resumed_at: Option<Instant>,
    /// The watchdog reported the instance stalled, or the supervisor saw it gone (exit reaped).
    detected_at: Option<Instant>,
    /// A new instance was running.
    restarted_at: Option<Instant>,
    /// The camera's frame sequence number when the service was back (restarted or resumed;
    /// for a fault never recovered from, when it was detected): the end of the fault's seam.
    back_seq: Option<u64>,
    /// Why it could not be injected (service not running).
    skipped: Option<String>,
}

/// Injects the schedule's faults as they come due and follows each one's detection and
/// restart; polled by the supervision loop.
pub struct FaultRunner {
    faults: Vec<Fault>,
    records: Vec<FaultRecord>,
    started: Instant,
}

impl FaultRunner {
    /// A runner for `faults`, timed from `started` (when the services were spawned).
    pub fn new(faults: Vec<Fault>, started: Instant) -> Self {
        let records = vec![FaultRecord::default(); faults.len()];
        Self {
            faults,
            records,
            started,
        }
    }

    /// Injects due faults, resumes stalls whose time is up and notes detections/restarts.
    pub fn poll(&mut self, procs: &[ServiceProc]) {
        let now = Instant::now();
        let camera_seq = procs
            .iter()
            .find(|p| p.kind == ServiceKind::Camera)
            .map(|p| p.last_seq)
            .filter(|&s| s != NO_SEQ);
        for (f, r) in self.faults.iter().zip(self.records.iter_mut()) {
            let Some(p) = procs.iter().find(|p| p.kind == f.service) else {
                if r.skipped.is_none() && r.injected_at.is_none() {
                    r.skipped = Some(format!("{} is not a service of this run", f.service.name()));
                }
                continue;
            };
            match r.injected_at {
                None if r.skipped.is_none() => {
                    let due = match f.trigger {
                        FaultTrigger::After(d) => now.duration_since(self.started) >= d,
                        FaultTrigger::Frame(n) => camera_seq.is_some_and(|s| s >= n),
                    };
                    if !due {
                        continue;
                    }
                    if !p.is_running() || p.pid == 0 {
                        // Not running right now (restarting after an earlier fault): try again.
                        continue;
                    }
                    let sig = match f.action {
                        FaultAction::Kill => libc::SIGKILL,
                        FaultAction::Stall(_) => libc::SIGSTOP,
                    };
                    // SAFETY: kill(2) with the pid of our own running child (not yet reaped, so
                    // the pid cannot have been reused) and a valid signal number.
                    let rc = unsafe { libc::kill(p.pid as libc::pid_t, sig) };
                    if rc != 0 {
                        r.skipped = Some(format!(
                            "kill({}, {sig}) failed: {}",
                            p.pid,
                            std::io::Error::last_os_error()
                        ));
                        continue;
                    }
                    tracing::warn!(fault = f.text, pid = p.pid, "fault injected");
                    r.injected_at = Some(now);
                    r.pid = p.pid;
                    r.restarts_before = p.restarts;
                    r.camera_seq = camera_seq;
                }
                Some(at) => {
                    let same_instance = p.is_running() && p.pid == r.pid;
                    // The watchdog's stall report on this instance (it comes before the
                    // SIGCONT below, in the same turn of the supervisor at the latest), or the
                    // instance gone (an exit reaped, a watchdog kill), is the detection.
                    if r.detected_at.is_none() && r.resumed_at.is_none() {
                        r.detected_at = p.watch.detection_of(r.pid, at);
                    }
                    if let FaultAction::Stall(d) = f.action {
                        if r.resumed_at.is_none() && same_instance && now >= at + d {
                            // SAFETY: as above: our running, unreaped child.
                            unsafe { libc::kill(p.pid as libc::pid_t, libc::SIGCONT) };
                            r.resumed_at = Some(now);
                            r.back_seq = camera_seq;
                            tracing::info!(fault = f.text, pid = p.pid, "stalled service resumed");
                        }
                    }
                    // A resumed stall (noticed or not) is over: what happens to that instance
                    // later (another fault, the end of the run) is not its doing.
                    if r.resumed_at.is_some() {
                        continue;
                    }
                    if r.detected_at.is_none() && !same_instance {
                        r.detected_at = Some(now);
                    }
                    if r.restarted_at.is_none()
                        && p.is_running()
                        && p.pid != r.pid
                        && p.restarts > r.restarts_before
                    {
                        r.restarted_at = Some(now);
                        r.back_seq = camera_seq;
                    }
                }
                None => {}
            }
        }
    }

    /// Each fault's seam for [`super::fault_effects`]: injection time, and the camera's frame
    /// sequence numbers when it was injected and when the service was back (`None` for a
    /// fault not injected, or injected before the camera's first frame).
    pub fn seams(&self) -> Vec<Option<super::fault_effects::Seam>> {
        self.faults
            .iter()
            .zip(&self.records)
            .map(|(f, r)| {
                Some(super::fault_effects::Seam {
                    service: f.service,
                    injected_at: r.injected_at?,
                    from_seq: r.camera_seq?,
                    back_seq: r.back_seq,
                })
            })
            .collect()
    }

    /// Stalled instances still stopped when the run ends get SIGCONT, so shutdown can reach
    /// them.
    pub fn resume_all(&mut self, procs: &[ServiceProc]) {
        for (f, r) in self.faults.iter().zip(self.records.iter_mut()) {
            if let (FaultAction::Stall(_), Some(_), None) = (f.action, r.injected_at, r.resumed_at)
            {
                if procs
                    .iter()
                    .any(|p| p.kind == f.service && p.is_running() && p.pid == r.pid)
                {
                    // SAFETY: our running, unreaped child, as in `poll`.
                    unsafe { libc::kill(r.pid as libc::pid_t, libc::SIGCONT) };
                    r.resumed_at = Some(Instant::now());
                }
            }
        }
    }

    /// The `faults` section of `report.json`: per fault when it was injected, when the
    /// supervisor noticed and when a new instance ran (ms after injection, `null` = never).
    pub fn to_json(&self) -> Value {
        let ms = |a: Instant, b: Option<Instant>| {
            b.map(|b| (b.duration_since(a).as_secs_f64() * 1e4).round() / 10.0)
        };
        let list: Vec<Value> = self
            .faults
            .iter()
            .zip(&self.records)
            .map(|(f, r)| {
                let mut o = json!({
                    "fault": f.text,
                    "service": f.service.name(),
                    "action": match f.action { FaultAction::Kill => "kill", FaultAction::Stall(_) => "stall" },
                });
                if let Some(obj) = o.as_object_mut() {
                    match r.injected_at {
                        Some(at) => {
                            obj.insert(
                                "injected_s".into(),
                                json!(at.duration_since(self.started).as_secs_f64()),
                            );
                            obj.insert("pid".into(), json!(r.pid));
                            obj.insert("camera_seq".into(), json!(r.camera_seq));
                            obj.insert("detected_after_ms".into(), json!(ms(at, r.detected_at)));
                            obj.insert("restarted_after_ms".into(), json!(ms(at, r.restarted_at)));
                            obj.insert("resumed_after_ms".into(), json!(ms(at, r.resumed_at)));
                            let outcome = match (r.detected_at, r.restarted_at) {
                                (Some(_), Some(_)) => "restarted",
                                (Some(_), None) if r.resumed_at.is_some() => {
                                    "detected, resumed without restart"
                                }
                                (Some(_), None) => "detected, not restarted",
                                (None, _) if r.resumed_at.is_some() => {
                                    "resumed without being detected"
                                }
                                (None, _) => "not detected",
                            };
                            obj.insert("outcome".into(), json!(outcome));
                        }
                        None => {
                            obj.insert("injected_s".into(), Value::Null);
                            obj.insert(
                                "not_injected".into(),
                                json!(r.skipped.clone().unwrap_or_else(|| "not due before the run ended".into())),
                            );
                        }
                    }
                }
                o
            })
            .collect();
        Value::Array(list)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_issue_schedule_parses() {
        let f = parse_schedule(
            "kill:depth@8s, stall:slam@12s+800ms, kill:slam@16s, kill:camera@frame:200, stall:depth@24s+2s",
        )
        .unwrap();
        assert_eq!(f.len(), 5);
        assert_eq!(f[0].action, FaultAction::Kill);
        assert_eq!(f[0].service, ServiceKind::Depth);
        assert_eq!(f[0].trigger, FaultTrigger::After(Duration::from_secs(8)));
        assert_eq!(f[1].action, FaultAction::Stall(Duration::from_millis(800)));
        assert_eq!(f[1].trigger, FaultTrigger::After(Duration::from_secs(12)));
        assert_eq!(f[3].trigger, FaultTrigger::Frame(200));
        assert_eq!(f[3].service, ServiceKind::Camera);
        assert_eq!(f[4].action, FaultAction::Stall(Duration::from_secs(2)));
        assert_eq!(
            parse_schedule("kill:slam@0.5s").unwrap()[0].trigger,
            FaultTrigger::After(Duration::from_millis(500))
        );
    }

    #[test]
    fn malformed_schedules_name_the_entry_and_the_problem() {
        for (s, needle) in [
            ("", "empty"),
            ("kill:depth", "SERVICE@WHEN"),
            ("kill", "ACTION:SERVICE@WHEN"),
            ("kill:gpu@1s", "unknown service `gpu`"),
            ("pause:slam@1s", "unknown action `pause`"),
            ("kill:slam@10", "needs a unit"),
            ("kill:slam@-1s", "between 0 and one day"),
            ("kill:slam@xs", "not a number"),
            ("stall:slam@1s", "needs +DURATION"),
            ("stall:slam@1s+0ms", "needs +DURATION"),
            ("kill:slam@1s+5s", "takes no +DURATION"),
            ("kill:slam@frame:x", "frame number `x`"),
            ("kill:slam@1s,,kill:depth@2s", "fault ``"),
        ] {
            let e = parse_schedule(s).unwrap_err();
            assert!(e.contains(needle), "{s:?}: {e}");
        }
        let e = parse_schedule("kill:slam@1s, kill:gpu@2s").unwrap_err();
        assert!(e.starts_with("fault `kill:gpu@2s`"), "{e}");
    }
}
