//! Scheduling of the CPU budget (`[budget]`): CPU affinity, nice and `SCHED_IDLE` through
//! Linux system calls. On Linux nice and the scheduling policy belong to a *thread*; a thread
//! inherits them from the thread that creates it, so each is set before the threads that should
//! share it exist (a service in the child before `exec`, the learner on its own thread before
//! it builds its kernel pool).

use sol_config::budget::{LearnerClass, MAX_CPU};

/// A scheduling request the kernel refused.
#[derive(Debug, thiserror::Error)]
pub enum SchedError {
    /// `sched_setaffinity` / `sched_getaffinity` failed.
    #[error("CPU affinity {cpus:?} refused: {source}")]
    Affinity {
        /// The CPUs asked for.
        cpus: Vec<usize>,
        /// The kernel's error.
        source: std::io::Error,
    },
    /// `setpriority` failed.
    #[error("nice {nice} refused: {source}")]
    Nice {
        /// The nice value asked for.
        nice: i32,
        /// The kernel's error.
        source: std::io::Error,
    },
    /// `sched_setscheduler(SCHED_IDLE)` failed.
    #[error("SCHED_IDLE refused: {source}")]
    Idle {
        /// The kernel's error.
        source: std::io::Error,
    },
}

/// The id of the calling thread (`gettid`).
pub fn gettid() -> i32 {
    // SAFETY: gettid has no arguments and cannot fail.
    unsafe { libc::gettid() }
}

/// A `cpu_set_t` holding `cpus` (numbers above [`MAX_CPU`] are ignored; config validation
/// rejects them).
pub fn cpu_set(cpus: &[usize]) -> libc::cpu_set_t {
    // SAFETY: cpu_set_t is a plain bit array; all-zero is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus.iter().filter(|&&c| c <= MAX_CPU) {
        // SAFETY: `c` is below the set's capacity (CPU_SETSIZE = 1024).
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    set
}

/// Restricts thread or process `pid` (0 = the calling thread) to `cpus`.
pub fn set_affinity(pid: i32, cpus: &[usize]) -> Result<(), SchedError> {
    let set = cpu_set(cpus);
    // SAFETY: `set` is a valid cpu_set_t of the size passed.
    let rc = unsafe { libc::sched_setaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc != 0 {
        return Err(SchedError::Affinity {
            cpus: cpus.to_vec(),
            source: std::io::Error::last_os_error(),
        });
    }
    Ok(())
}

/// The CPUs thread or process `pid` (0 = the calling thread) may run on.
pub fn affinity(pid: i32) -> Result<Vec<usize>, SchedError> {
    // SAFETY: all-zero is a valid (empty) cpu_set_t.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `set` is a valid, writable cpu_set_t of the size passed.
    let rc =
        unsafe { libc::sched_getaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Err(SchedError::Affinity {
            cpus: Vec::new(),
            source: std::io::Error::last_os_error(),
        });
    }
    // SAFETY: `c` is below CPU_SETSIZE and `set` was filled by the kernel.
    Ok((0..=MAX_CPU)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect())
}

/// Sets the nice value of the calling thread only (`setpriority(PRIO_PROCESS, gettid())`);
/// threads it creates afterwards inherit it.
pub fn set_thread_nice(nice: i32) -> Result<(), SchedError> {
    // SAFETY: plain system call on the calling thread's id.
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, gettid() as libc::id_t, nice) };
    if rc != 0 {
        return Err(SchedError::Nice {
            nice,
            source: std::io::Error::last_os_error(),
        });
    }
    Ok(())
}

/// Puts the calling thread under `SCHED_IDLE` (threads it creates afterwards inherit it).
pub fn set_thread_idle() -> Result<(), SchedError> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pid 0 is the calling thread; `param` is valid for the call.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
    if rc != 0 {
        return Err(SchedError::Idle {
            source: std::io::Error::last_os_error(),
        });
    }
    Ok(())
}

/// What [`apply_learner_class`] achieved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AppliedClass {
    /// The class in effect: `SCHED_IDLE`, `nice 19` or `normal`.
    pub applied: &'static str,
    /// Why the asked class was not applied, if it was not.
    pub warning: Option<String>,
}

/// Applies `class` to the calling thread: `Idle` tries `SCHED_IDLE`, then nice 19; `Nice`
/// sets nice 19; `Normal` changes nothing. Never fails: a refusal is reported in the result.
pub fn apply_learner_class(class: LearnerClass) -> AppliedClass {
    let nice19 = |why: Option<String>| match set_thread_nice(19) {
        Ok(()) => AppliedClass {
            applied: "nice 19",
            warning: why,
        },
        Err(e) => AppliedClass {
            applied: "normal",
            warning: Some(match why {
                Some(w) => format!("{w}; {e}"),
                None => e.to_string(),
            }),
        },
    };
    match class {
        LearnerClass::Idle => match set_thread_idle() {
            Ok(()) => AppliedClass {
                applied: "SCHED_IDLE",
                warning: None,
            },
            Err(e) => nice19(Some(format!("{e}; fell back to nice 19"))),
        },
        LearnerClass::Nice => nice19(None),
        LearnerClass::Normal => AppliedClass {
            applied: "normal",
            warning: None,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procfs;

    #[test]
    fn learner_class_lands_on_the_calling_thread_only() {
        let pid = std::process::id() as i32;
        let before = procfs::read_task(pid, gettid()).expect("own task stat");
        // The thread stays alive until its /proc entry was read.
        let (tx, rx) = std::sync::mpsc::channel();
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let h = std::thread::spawn(move || {
            let a = apply_learner_class(LearnerClass::Idle);
            let _ = tx.send((gettid(), a));
            let _ = done_rx.recv();
        });
        let (tid, a) = rx.recv().unwrap();
        let st = procfs::read_task(pid, tid).expect("learner task stat");
        match a.applied {
            "SCHED_IDLE" => assert_eq!(st.policy, procfs::SCHED_IDLE_POLICY, "{st:?}"),
            "nice 19" => assert_eq!(st.nice, 19, "{st:?}"),
            other => panic!("neither SCHED_IDLE nor nice 19: {other} ({:?})", a.warning),
        }
        let _ = done_tx.send(());
        h.join().unwrap();
        // This thread kept its class.
        let after = procfs::read_task(pid, gettid()).expect("own task stat");
        assert_eq!((after.policy, after.nice), (before.policy, before.nice));
    }

    #[test]
    fn nice_class_sets_nice_19_and_affinity_round_trips() {
        let pid = std::process::id() as i32;
        let (tid, a) = std::thread::spawn(|| {
            let a = apply_learner_class(LearnerClass::Nice);
            let st = procfs::read_task(std::process::id() as i32, gettid());
            (st, a)
        })
        .join()
        .unwrap();
        assert_eq!(a.applied, "nice 19");
        assert_eq!(tid.map(|s| s.nice), Some(19));
        let mine = affinity(0).unwrap();
        assert!(!mine.is_empty());
        let cpu = mine[0];
        std::thread::spawn(move || {
            set_affinity(0, &[cpu]).unwrap();
            assert_eq!(affinity(0).unwrap(), vec![cpu]);
        })
        .join()
        .unwrap();
        assert_eq!(affinity(pid).unwrap(), mine);
        assert!(set_affinity(0, &[]).is_err(), "an empty set is refused");
    }
}
