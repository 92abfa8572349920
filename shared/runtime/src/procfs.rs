//! Reading `/proc/<pid>/stat` and `/proc/<pid>/task/<tid>/stat`: CPU time, nice and
//! scheduling policy of a process or one of its threads (what the run report measures).

use std::path::Path;

/// `policy` value of `SCHED_IDLE` in a stat line.
pub const SCHED_IDLE_POLICY: u32 = libc::SCHED_IDLE as u32;

/// The fields of a stat line the budget needs.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskStat {
    /// Command name (`comm`, at most 15 bytes; a thread's name).
    pub comm: String,
    /// State letter (`R`, `S`, `Z`, …).
    pub state: char,
    /// User CPU time, clock ticks.
    pub utime_ticks: u64,
    /// System CPU time, clock ticks.
    pub stime_ticks: u64,
    /// nice, -20..=19.
    pub nice: i64,
    /// Scheduling policy (`SCHED_OTHER` 0, `SCHED_IDLE` 5, …).
    pub policy: u32,
}

impl TaskStat {
    /// utime + stime in seconds.
    pub fn cpu_s(&self) -> f64 {
        (self.utime_ticks + self.stime_ticks) as f64 / clock_ticks_per_s() as f64
    }

    /// The policy as a name: `SCHED_OTHER`, `SCHED_IDLE`, ….
    pub fn policy_name(&self) -> &'static str {
        match self.policy as i32 {
            libc::SCHED_OTHER => "SCHED_OTHER",
            libc::SCHED_FIFO => "SCHED_FIFO",
            libc::SCHED_RR => "SCHED_RR",
            libc::SCHED_BATCH => "SCHED_BATCH",
            libc::SCHED_IDLE => "SCHED_IDLE",
            _ => "other",
        }
    }
}

/// Parses one stat line; `None` if it is malformed. `comm` may hold spaces and parentheses,
/// so the fields are counted from the *last* `)`.
pub fn parse_stat(line: &str) -> Option<TaskStat> {
    let open = line.find('(')?;
    let close = line.rfind(')')?;
    let comm = line.get(open + 1..close)?.to_string();
    // Fields from 3 (state) on; field n is at index n - 3.
    let rest: Vec<&str> = line.get(close + 1..)?.split_whitespace().collect();
    let field = |n: usize| rest.get(n - 3).copied();
    Some(TaskStat {
        comm,
        state: field(3)?.chars().next()?,
        utime_ticks: field(14)?.parse().ok()?,
        stime_ticks: field(15)?.parse().ok()?,
        nice: field(19)?.parse().ok()?,
        policy: field(41)?.parse().ok()?,
    })
}

fn read(path: &Path) -> Option<TaskStat> {
    parse_stat(&std::fs::read_to_string(path).ok()?)
}

/// The whole process `pid` (CPU time summed over all its threads, live and ended).
pub fn read_process(pid: i32) -> Option<TaskStat> {
    read(Path::new(&format!("/proc/{pid}/stat")))
}

/// Thread `tid` of process `pid`.
pub fn read_task(pid: i32, tid: i32) -> Option<TaskStat> {
    read(Path::new(&format!("/proc/{pid}/task/{tid}/stat")))
}

/// Every live thread of process `pid` with its stat.
pub fn tasks(pid: i32) -> Vec<(i32, TaskStat)> {
    let Ok(entries) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|e| {
            let tid: i32 = e.file_name().to_str()?.parse().ok()?;
            Some((tid, read_task(pid, tid)?))
        })
        .collect()
}

/// Clock ticks per second of the stat times (`sysconf(_SC_CLK_TCK)`, 100 when unknown).
pub fn clock_ticks_per_s() -> u64 {
    // SAFETY: sysconf only reads a system constant.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as u64
    } else {
        100
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_line_whose_comm_has_spaces_and_parentheses() {
        let line = "1234 (sol (a) b) S 1 2 3 0 -1 4194560 100 0 0 0 250 31 0 0 25 5 3 0 \
                    12345 1000 200 18446744073709551615 1 1 0 0 0 0 0 0 0 0 0 0 17 1 0 5 0 0 0";
        let s = parse_stat(line).unwrap();
        assert_eq!(s.comm, "sol (a) b");
        assert_eq!(s.state, 'S');
        assert_eq!((s.utime_ticks, s.stime_ticks), (250, 31));
        assert_eq!(s.nice, 5);
        assert_eq!(s.policy, SCHED_IDLE_POLICY);
        assert_eq!(s.policy_name(), "SCHED_IDLE");
        assert!(parse_stat("garbage").is_none());
    }

    #[test]
    fn reads_this_process_and_its_threads() {
        let pid = std::process::id() as i32;
        let me = read_process(pid).unwrap();
        assert!(me.cpu_s() >= 0.0);
        let tid = crate::sched::gettid();
        assert!(tasks(pid).iter().any(|(t, _)| *t == tid));
        // The reading thread itself is running (the process line shows the main thread's
        // state, which is the test harness waiting).
        assert_eq!(read_task(pid, tid).map(|s| s.state), Some('R'));
    }
}
