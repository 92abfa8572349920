//! The CPU budget in the supervisor: how each service is started (nice, CPU affinity, the
//! thread-count environment of its pools) and what the kernel actually applied, read back from
//! `/proc` and `sched_getaffinity` after the start.

use serde_json::{json, Value};
use sol_config::budget::{Budget, LearnerClass, ServiceBudget};
use sol_messages::ServiceKind;
use sol_runtime::procfs;

/// Name of the learner thread (and, inherited, of its kernel pool's threads).
pub const LEARNER_THREAD: &str = "sol-adapt";

/// How one service is started.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Launch {
    /// Absolute nice to set in the child before `exec` (the supervisor's own nice plus the
    /// budget's), or `None` to leave it.
    pub nice: Option<i32>,
    /// CPUs to restrict the child to before `exec` (empty = no restriction).
    pub cpus: Vec<usize>,
    /// Environment set for the child (thread counts of its pools).
    pub env: Vec<(String, String)>,
}

/// nice of the recorder (`sol run --record`) relative to the supervisor's: below inference
/// (`budget.nice.depth`, 5). The recorder is off the critical path (no publisher waits for
/// it in realtime, it may drop and counts what it dropped); at this class its receive loop,
/// which only copies samples out of shared memory, still wakes in time for most newest-only
/// samples, and its writer thread (JPEG and base64 encoding, nearly all of its CPU) lowers
/// itself to nice 19. With the whole process at nice 19 the receive loop missed a third of
/// the poses (597 of 899 received, realtime main job at load 9-12).
pub const RECORDER_NICE: i32 = 10;

/// The nice of the calling process (`getpriority`), 0 when unreadable.
fn own_nice() -> i32 {
    procfs::read_process(std::process::id() as i32).map_or(0, |s| s.nice as i32)
}

/// The launch of service `kind` under `budget`: nice relative to the supervisor's own (so
/// `nice -n 5 sol run` keeps every service's order without asking for privileges), affinity as
/// declared, and for the depth service `CANDLE_NUM_THREADS` / `RAYON_NUM_THREADS` unless the
/// caller's environment already sets them.
pub fn launch_for(kind: ServiceKind, budget: &Budget, depth_threads: usize) -> Launch {
    if kind == ServiceKind::Recorder {
        return Launch {
            nice: Some((own_nice() + RECORDER_NICE).clamp(-20, 19)),
            ..Launch::default()
        };
    }
    let Some(b) = budget.service(kind.name()) else {
        return Launch::default();
    };
    let mut env = Vec::new();
    if kind == ServiceKind::Depth {
        let candle = budget
            .depth
            .threads
            .iter()
            .find(|(n, _)| *n == "candle")
            .map_or(1, |(_, t)| *t);
        for (var, n) in [
            ("CANDLE_NUM_THREADS", candle),
            ("RAYON_NUM_THREADS", depth_threads),
        ] {
            if std::env::var_os(var).is_none() {
                env.push((var.to_string(), n.to_string()));
            }
        }
    }
    Launch {
        nice: Some((own_nice() + b.nice).clamp(-20, 19)),
        cpus: b.affinity.clone(),
        env,
    }
}

/// What the kernel applied to one instance of a service.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Applied {
    /// nice read back from `/proc/<pid>/stat`.
    pub nice: Option<i64>,
    /// CPUs read back with `sched_getaffinity`.
    pub cpus: Vec<usize>,
    /// What was refused.
    pub warnings: Vec<String>,
}

/// Reads back what instance `pid` got and compares it with `launch`.
pub fn observe(kind: ServiceKind, pid: u32, launch: &Launch) -> Applied {
    let pid = pid as i32;
    let mut a = Applied {
        nice: procfs::read_process(pid).map(|s| s.nice),
        ..Default::default()
    };
    match sol_runtime::sched::affinity(pid) {
        Ok(c) => a.cpus = c,
        Err(e) => a.warnings.push(format!("{}: {e}", kind.name())),
    }
    if let (Some(want), Some(got)) = (launch.nice, a.nice) {
        if want as i64 != got {
            a.warnings.push(format!(
                "{}: nice {want} refused (runs at nice {got})",
                kind.name()
            ));
        }
    }
    if !launch.cpus.is_empty() && a.cpus != launch.cpus {
        a.warnings.push(format!(
            "{}: CPU affinity {:?} refused (runs on {:?})",
            kind.name(),
            launch.cpus,
            a.cpus
        ));
    }
    a
}

/// The learner threads of depth instance `pid`: `(cpu_s, policy name, nice)` summed / of the
/// first one; `None` when the learner thread does not exist (yet).
pub fn learner_threads(pid: u32) -> Option<(f64, &'static str, i64)> {
    let tasks: Vec<_> = procfs::tasks(pid as i32)
        .into_iter()
        .filter(|(_, s)| s.comm == LEARNER_THREAD)
        .collect();
    let first = tasks.first()?;
    let cpu = tasks.iter().map(|(_, s)| s.cpu_s()).sum();
    Some((cpu, first.1.policy_name(), first.1.nice))
}

/// The class the depth service gives its learner: `declared`, except in a learner-paced
/// lockstep run (`adapt.lockstep_wait_for_learning`), where every frame waits for the learner,
/// so it is on the critical path and keeps the service's class (`normal`).
pub fn effective_learner_class(
    cfg: &sol_config::SolConfig,
    declared: LearnerClass,
) -> LearnerClass {
    let lockstep = cfg.run.mode == sol_config::run::RunMode::Lockstep;
    if cfg.adapt.learner_paced(lockstep, cfg.run.adapt) {
        LearnerClass::Normal
    } else {
        declared
    }
}

/// Whether the learner's observed `(policy, nice)` is what `class` asks for (a refusal of
/// `SCHED_IDLE` that fell back to nice 19 is reported, but counts as honoured).
pub fn learner_warning(class: LearnerClass, policy: &str, nice: i64) -> Option<String> {
    match class {
        LearnerClass::Idle if policy == "SCHED_IDLE" => None,
        LearnerClass::Idle if nice == 19 => Some(format!(
            "learner: SCHED_IDLE refused, runs at nice 19 ({policy})"
        )),
        LearnerClass::Idle => Some(format!(
            "learner: SCHED_IDLE and nice 19 refused (runs {policy}, nice {nice})"
        )),
        LearnerClass::Nice if nice != 19 => Some(format!(
            "learner: nice 19 refused (runs {policy}, nice {nice})"
        )),
        _ => None,
    }
}

/// The `budget` object of `report.json` for one service: declared and applied.
pub fn service_json(b: &ServiceBudget, launch: &Launch, applied: Option<&Applied>) -> Value {
    let threads: serde_json::Map<String, Value> = b
        .threads
        .iter()
        .map(|(n, t)| (n.to_string(), json!(t)))
        .collect();
    json!({
        "threads": threads,
        "nice_declared": b.nice,
        "nice_asked": launch.nice,
        "nice_applied": applied.and_then(|a| a.nice),
        "affinity_declared": b.affinity,
        "affinity_applied": applied.map(|a| a.cpus.clone()),
        "env": launch.env.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn budget() -> Budget {
        sol_config::budget::BudgetConfig::default()
            .resolve(Path::new("t.toml"), 1, 1, true, 2)
            .unwrap()
    }

    #[test]
    fn depth_gets_the_pool_sizes_and_a_lower_class_than_slam() {
        let b = budget();
        let d = launch_for(ServiceKind::Depth, &b, 1);
        let s = launch_for(ServiceKind::Slam, &b, 1);
        assert!(d.nice.unwrap() > s.nice.unwrap(), "{d:?} {s:?}");
        if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
            assert!(d.env.contains(&("CANDLE_NUM_THREADS".into(), "1".into())));
        }
        assert!(s.env.is_empty());
        assert!(launch_for(ServiceKind::Adapt, &b, 1).nice.is_none());
        assert_eq!(
            launch_for(ServiceKind::Recorder, &b, 1).nice,
            Some((own_nice() + RECORDER_NICE).clamp(-20, 19))
        );
    }

    #[test]
    fn a_refused_affinity_or_nice_is_a_warning() {
        let me = std::process::id();
        let own = procfs::read_process(me as i32).unwrap().nice as i32;
        let ok = observe(
            ServiceKind::Slam,
            me,
            &Launch {
                nice: Some(own),
                ..Default::default()
            },
        );
        assert!(ok.warnings.is_empty(), "{:?}", ok.warnings);
        let bad = observe(
            ServiceKind::Slam,
            me,
            &Launch {
                nice: Some(own + 1),
                cpus: vec![1023],
                env: vec![],
            },
        );
        assert_eq!(bad.warnings.len(), 2, "{:?}", bad.warnings);
        assert!(bad.warnings[1].contains("affinity"), "{:?}", bad.warnings);
    }

    #[test]
    fn a_learner_paced_run_keeps_the_learner_on_the_normal_class() {
        let mut cfg = sol_config::SolConfig::default();
        assert_eq!(
            effective_learner_class(&cfg, LearnerClass::Idle),
            LearnerClass::Idle
        );
        cfg.run.mode = sol_config::run::RunMode::Lockstep;
        assert_eq!(
            effective_learner_class(&cfg, LearnerClass::Idle),
            LearnerClass::Idle
        );
        cfg.adapt.lockstep_wait_for_learning = true;
        assert_eq!(
            effective_learner_class(&cfg, LearnerClass::Idle),
            LearnerClass::Normal
        );
    }

    #[test]
    fn learner_warnings() {
        assert_eq!(learner_warning(LearnerClass::Idle, "SCHED_IDLE", 5), None);
        assert!(learner_warning(LearnerClass::Idle, "SCHED_OTHER", 19)
            .unwrap()
            .contains("nice 19"));
        assert!(learner_warning(LearnerClass::Idle, "SCHED_OTHER", 5).is_some());
        assert!(learner_warning(LearnerClass::Nice, "SCHED_OTHER", 5).is_some());
        assert_eq!(
            learner_warning(LearnerClass::Normal, "SCHED_OTHER", 5),
            None
        );
    }
}
