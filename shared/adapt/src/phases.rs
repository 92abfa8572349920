//! Where the learner's time goes: CPU time, run-queue wait and wall time of the learner's
//! threads per phase of its loop (sample preparation, learning steps, the regression guard's
//! checks, weight snapshots, and waiting for a keyframe job).
//!
//! The learner's threads are the thread that runs the loop and the kernel pool its network
//! built on it (rayon names no threads, so they inherit the learner thread's name); their
//! times come from `/proc/self/task/<tid>/schedstat` (time on a CPU and time runnable but
//! waiting for one, in nanoseconds, kept by the scheduler). A phase is charged what every one
//! of those threads ran and waited between its start and its end, so the CPU time of a pool
//! thread spinning for work counts in the phase that made it spin.
//!
//! Where `/proc` is not readable (not Linux) the CPU and run-queue figures stay zero and the
//! wall times are still counted.

use std::fs;
use std::io::Read as _;
use std::time::Instant;

/// One phase of the learner's loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for a keyframe job (nothing to replay, or replay off).
    Idle,
    /// Building a job's sample (triangulation, SDD, DCE), routing it past the guard,
    /// buffering it.
    Sample,
    /// Learning steps (batch assembly, forward, loss, backward, Adam).
    Step,
    /// The regression guard's checks (validation of the held-out pairs) and the snapshot of
    /// the accepted refiners that follows one.
    Guard,
    /// Anything else: snapshots of unguarded learning, events, the loop itself.
    Other,
}

impl Phase {
    /// Every phase, in report order.
    pub const ALL: [Phase; 5] = [
        Phase::Idle,
        Phase::Sample,
        Phase::Step,
        Phase::Guard,
        Phase::Other,
    ];

    /// Its name in counters and reports.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Idle => "idle",
            Phase::Sample => "sample",
            Phase::Step => "step",
            Phase::Guard => "guard",
            Phase::Other => "other",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Time spent in one phase, nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PhaseTime {
    /// CPU time of the learner's threads.
    pub cpu_ns: u64,
    /// Time the learner's threads were runnable but waited for a CPU (summed over threads).
    pub runqueue_ns: u64,
    /// Wall time.
    pub wall_ns: u64,
}

/// Cumulative times of every phase since the learner started ([`Phase::ALL`] order).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PhaseTimes(pub [PhaseTime; 5]);

impl PhaseTimes {
    /// The time of `phase`.
    pub fn get(&self, phase: Phase) -> PhaseTime {
        self.0[phase.index()]
    }
}

/// Run and run-queue time of a set of threads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Sched {
    run_ns: u64,
    wait_ns: u64,
}

/// Parses a schedstat line: `run_ns wait_ns timeslices`.
fn parse_schedstat(s: &str) -> Option<Sched> {
    let mut it = s.split_whitespace().map(|f| f.parse::<u64>().ok());
    Some(Sched {
        run_ns: it.next()??,
        wait_ns: it.next()??,
    })
}

/// The learner's threads and the phase clock over them.
#[derive(Debug)]
pub struct PhaseClock {
    /// `/proc/self/task/<tid>/schedstat` of every learner thread.
    paths: Vec<String>,
    buf: String,
    last: Sched,
    last_wall: Instant,
    current: Phase,
    totals: PhaseTimes,
}

impl PhaseClock {
    /// A clock over the threads of this process named like the calling thread (the learner
    /// and the pool it built); call it once they all exist. The calling thread's phase
    /// starts as [`Phase::Other`].
    pub fn for_this_thread() -> Self {
        let name = fs::read_to_string("/proc/thread-self/comm").unwrap_or_default();
        let mut paths = Vec::new();
        if let Ok(dir) = fs::read_dir("/proc/self/task") {
            for e in dir.flatten() {
                let task = e.path();
                let comm = fs::read_to_string(task.join("comm")).unwrap_or_default();
                if !name.is_empty() && comm == name {
                    paths.push(task.join("schedstat").to_string_lossy().into_owned());
                }
            }
        }
        paths.sort();
        let mut clock = Self {
            paths,
            buf: String::new(),
            last: Sched::default(),
            last_wall: Instant::now(),
            current: Phase::Other,
            totals: PhaseTimes::default(),
        };
        clock.last = clock.read();
        clock
    }

    /// Learner threads found.
    pub fn threads(&self) -> usize {
        self.paths.len()
    }

    fn read(&mut self) -> Sched {
        let mut sum = Sched::default();
        for p in &self.paths {
            self.buf.clear();
            // A thread that ended is simply no longer counted.
            let read = fs::File::open(p).and_then(|mut f| f.read_to_string(&mut self.buf));
            if read.is_err() {
                continue;
            }
            if let Some(t) = parse_schedstat(&self.buf) {
                sum.run_ns += t.run_ns;
                sum.wait_ns += t.wait_ns;
            }
        }
        sum
    }

    /// Ends the current phase (charging it the time since it began) and starts `next`.
    pub fn enter(&mut self, next: Phase) {
        let now = self.read();
        let wall = Instant::now();
        let t = &mut self.totals.0[self.current.index()];
        t.cpu_ns += now.run_ns.saturating_sub(self.last.run_ns);
        t.runqueue_ns += now.wait_ns.saturating_sub(self.last.wait_ns);
        t.wall_ns += wall.duration_since(self.last_wall).as_nanos() as u64;
        self.last = now;
        self.last_wall = wall;
        self.current = next;
    }

    /// The phase now running.
    pub fn current(&self) -> Phase {
        self.current
    }

    /// Cumulative times, the running phase up to its last [`enter`](Self::enter).
    pub fn totals(&self) -> PhaseTimes {
        self.totals
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedstat_lines_parse() {
        assert_eq!(
            parse_schedstat("138544162 733037573 51\n"),
            Some(Sched {
                run_ns: 138544162,
                wait_ns: 733037573
            })
        );
        assert_eq!(parse_schedstat("12"), None);
        assert_eq!(parse_schedstat(""), None);
    }

    #[test]
    fn busy_time_is_charged_to_the_phase_that_ran_it() {
        // A uniquely named thread so that only it is measured.
        let h = std::thread::Builder::new()
            .name("sol-phase-test".into())
            .spawn(|| {
                let mut c = PhaseClock::for_this_thread();
                if cfg!(target_os = "linux") {
                    assert_eq!(c.threads(), 1);
                }
                c.enter(Phase::Step);
                let t = Instant::now();
                let mut x = 0u64;
                while t.elapsed().as_millis() < 60 {
                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                }
                std::hint::black_box(x);
                c.enter(Phase::Idle);
                std::thread::sleep(std::time::Duration::from_millis(40));
                c.enter(Phase::Other);
                c.totals()
            })
            .unwrap();
        let t = h.join().unwrap();
        let (step, idle) = (t.get(Phase::Step), t.get(Phase::Idle));
        assert!(step.wall_ns >= 60_000_000, "{step:?}");
        assert!(idle.wall_ns >= 40_000_000, "{idle:?}");
        if cfg!(target_os = "linux") {
            // Busy: its wall time was spent running or waiting to run.
            assert!(step.cpu_ns + step.runqueue_ns >= 50_000_000, "{step:?}");
            // Asleep: hardly any CPU.
            assert!(idle.cpu_ns < 10_000_000, "{idle:?}");
        }
        assert_eq!(t.get(Phase::Sample), PhaseTime::default());
    }
}
