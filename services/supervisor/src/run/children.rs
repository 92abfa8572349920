//! Child service processes: spawn (own process group, killed if the supervisor dies), observe
//! exits, stop gracefully (SIGTERM then SIGKILL), reap.

use super::budget::{learner_threads, observe, Applied, Launch};
use super::watchdog::{StallEnd, Watch};
use anyhow::Context;
use sol_messages::ServiceKind;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// Exit code a service uses for bad input (missing dataset, …): not restarted.
pub const EXIT_BAD_INPUT: i32 = 2;

/// The service binary of `kind`: `sol-<name>-service`.
pub fn binary_name(kind: ServiceKind) -> String {
    format!("sol-{}-service", kind.name())
}

/// Where the service binaries are: `$SOL_BIN_DIR`, else next to the running `sol`.
pub fn bin_dir() -> anyhow::Result<PathBuf> {
    if let Some(d) = std::env::var_os("SOL_BIN_DIR") {
        return Ok(PathBuf::from(d));
    }
    let exe = std::env::current_exe().context("cannot locate the sol executable")?;
    Ok(exe
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".")))
}

/// How a child ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Exit {
    /// Exit code 0.
    Finished,
    /// Exit code 2: bad input, do not restart.
    BadInput,
    /// Any other code or a signal.
    Crashed(String),
}

impl Exit {
    fn from_status(s: ExitStatus) -> Self {
        match (s.code(), s.signal()) {
            (Some(0), _) => Exit::Finished,
            (Some(EXIT_BAD_INPUT), _) => Exit::BadInput,
            (Some(c), _) => Exit::Crashed(format!("exit code {c}")),
            (None, Some(sig)) => Exit::Crashed(format!("killed by signal {sig}")),
            (None, None) => Exit::Crashed("unknown exit".into()),
        }
    }
}

/// One supervised service.
pub struct ServiceProc {
    /// Which service.
    pub kind: ServiceKind,
    binary: PathBuf,
    child: Option<Child>,
    /// Pid of the running instance (0 if none).
    pub pid: u32,
    /// When the current instance was spawned.
    pub spawned_at: Instant,
    /// When the last heartbeat of the current instance was sent (its own stamp).
    pub last_heartbeat: Option<Instant>,
    /// Last sequence number reported by heartbeats.
    pub last_seq: u64,
    /// Restarts so far.
    pub restarts: u32,
    /// Restarts in a row whose replaced instance lived less than
    /// `run.restart_backoff_reset_ms` (the backoff exponent and the `max_restarts` count).
    pub crash_streak: u32,
    /// When a pending restart is due.
    pub restart_at: Option<Instant>,
    /// How the previous instances ended.
    pub exits: Vec<String>,
    /// Final state once not running and not restarting.
    pub done: Option<Exit>,
    /// How every instance is started (nice, affinity, environment).
    pub launch: Launch,
    /// What the kernel applied to the newest instance.
    pub applied: Option<Applied>,
    /// Refusals seen over all instances (deduplicated).
    pub warnings: Vec<String>,
    /// CPU time (utime + stime) of every instance.
    pub cpu: CpuAccount,
    /// CPU time of the learner threads (depth service only).
    pub learner_cpu: CpuAccount,
    /// The learner thread's `(policy, nice)` as last observed.
    pub learner_observed: Option<(&'static str, i64)>,
    /// The stall watchdog's state and findings.
    pub watch: Watch,
    last_task_scan: Option<Instant>,
}

/// CPU time over the instances of a service: finished instances' total plus the newest
/// sample of the running one (`/proc/<pid>/stat` utime + stime).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CpuAccount {
    done_s: f64,
    current_s: f64,
}

impl CpuAccount {
    /// Records the running instance's cumulative CPU time.
    pub fn sample(&mut self, cpu_s: f64) {
        self.current_s = self.current_s.max(cpu_s);
    }

    /// The running instance ended: its last sample becomes part of the total.
    pub fn instance_ended(&mut self) {
        self.done_s += self.current_s;
        self.current_s = 0.0;
    }

    /// Seconds of CPU over all instances.
    pub fn total_s(&self) -> f64 {
        self.done_s + self.current_s
    }
}

/// How often the threads of a running service are scanned for the learner.
const TASK_SCAN_EVERY: Duration = Duration::from_millis(500);

impl ServiceProc {
    /// A service whose binary is looked up in `dir`; fails with a build hint if it is missing.
    pub fn new(kind: ServiceKind, dir: &Path, launch: Launch) -> anyhow::Result<Self> {
        let binary = dir.join(binary_name(kind));
        if !binary.is_file() {
            anyhow::bail!(
                "service binary {} not found (set SOL_BIN_DIR or run `cargo build --release --workspace --bins`)",
                binary.display()
            );
        }
        Ok(Self {
            kind,
            binary,
            child: None,
            pid: 0,
            spawned_at: Instant::now(),
            last_heartbeat: None,
            last_seq: sol_messages::NO_SEQ,
            restarts: 0,
            crash_streak: 0,
            restart_at: None,
            exits: Vec::new(),
            done: None,
            launch,
            applied: None,
            warnings: Vec::new(),
            cpu: CpuAccount::default(),
            learner_cpu: CpuAccount::default(),
            learner_observed: None,
            watch: Watch::default(),
            last_task_scan: None,
        })
    }

    /// Starts a new instance with `args`. It gets its own process group (a terminal Ctrl-C
    /// reaches only the supervisor, which stops children in order) and `PR_SET_PDEATHSIG`
    /// SIGKILL, so no child outlives a killed supervisor. Its CPU budget ([`Launch`]: nice and
    /// affinity) is set in the child before `exec`, so every thread of the service inherits
    /// it; what the kernel applied is read back afterwards ([`ServiceProc::applied`]).
    pub fn spawn(&mut self, args: &[String]) -> anyhow::Result<()> {
        let mut cmd = Command::new(&self.binary);
        cmd.args(args).process_group(0);
        cmd.envs(self.launch.env.iter().map(|(k, v)| (k, v)));
        let parent = std::process::id() as libc::pid_t;
        let nice = self.launch.nice;
        let cpus =
            (!self.launch.cpus.is_empty()).then(|| sol_runtime::sched::cpu_set(&self.launch.cpus));
        // SAFETY: the closure runs in the forked child before exec and only calls the
        // async-signal-safe system calls `prctl`, `getppid`, `setpriority`,
        // `sched_setaffinity` and `_exit`; `cpus` was built before the fork. Refusals are
        // ignored here and reported by `observe` after the start.
        unsafe {
            cmd.pre_exec(move || {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                if libc::getppid() != parent {
                    libc::_exit(1);
                }
                if let Some(n) = nice {
                    libc::setpriority(libc::PRIO_PROCESS, 0, n);
                }
                if let Some(set) = &cpus {
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set);
                }
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("cannot start {}", self.binary.display()))?;
        self.pid = child.id();
        self.child = Some(child);
        self.spawned_at = Instant::now();
        self.watch.new_instance(self.spawned_at);
        self.last_heartbeat = None;
        self.restart_at = None;
        self.last_task_scan = None;
        let applied = observe(self.kind, self.pid, &self.launch);
        for w in &applied.warnings {
            tracing::warn!(service = self.kind.name(), "CPU budget: {w}");
            if !self.warnings.contains(w) {
                self.warnings.push(w.clone());
            }
        }
        tracing::info!(service = self.kind.name(), pid = self.pid, nice = ?applied.nice,
            cpus = ?applied.cpus, "started");
        self.applied = Some(applied);
        Ok(())
    }

    /// Samples the running instance's CPU time (and, every [`TASK_SCAN_EVERY`], its learner
    /// threads). Called before every wait, so the last sample of an exited child is taken
    /// while it is a zombie, with its final times.
    pub fn sample_cpu(&mut self) {
        if self.child.is_none() || self.pid == 0 {
            return;
        }
        if let Some(st) = sol_runtime::procfs::read_process(self.pid as i32) {
            self.cpu.sample(st.cpu_s());
        }
        if self.kind == ServiceKind::Depth
            && self
                .last_task_scan
                .is_none_or(|t| t.elapsed() >= TASK_SCAN_EVERY)
        {
            self.last_task_scan = Some(Instant::now());
            if let Some((cpu, policy, nice)) = learner_threads(self.pid) {
                self.learner_cpu.sample(cpu);
                self.learner_observed = Some((policy, nice));
            }
        }
    }

    fn instance_ended(&mut self) {
        self.watch.instance_ended(Instant::now(), StallEnd::Other);
        self.cpu.instance_ended();
        self.learner_cpu.instance_ended();
    }

    /// Whether an instance is running.
    pub fn is_running(&self) -> bool {
        self.child.is_some()
    }

    /// Non-blocking: if the instance exited, reaps it and returns how.
    pub fn poll_exit(&mut self) -> Option<Exit> {
        self.sample_cpu();
        let child = self.child.as_mut()?;
        match child.try_wait() {
            Ok(Some(status)) => {
                self.child = None;
                self.instance_ended();
                let exit = Exit::from_status(status);
                self.exits.push(format!("pid {}: {:?}", self.pid, exit));
                Some(exit)
            }
            Ok(None) => None,
            Err(e) => {
                tracing::warn!(service = self.kind.name(), error = %e, "wait failed");
                None
            }
        }
    }

    /// Sends `sig` to the running instance.
    pub fn signal(&self, sig: libc::c_int) {
        if self.child.is_some() && self.pid > 0 {
            // SAFETY: plain syscall on the pid of our own, not yet reaped child.
            unsafe {
                libc::kill(self.pid as libc::pid_t, sig);
            }
        }
    }

    /// Kills (SIGKILL) and reaps the running instance, if any.
    pub fn kill_and_reap(&mut self) -> Option<Exit> {
        self.sample_cpu();
        if let Some(mut child) = self.child.take() {
            self.instance_ended();
            let _ = child.kill();
            let exit = child
                .wait()
                .map(Exit::from_status)
                .unwrap_or(Exit::Crashed("lost".into()));
            self.exits
                .push(format!("pid {}: {:?} (killed)", self.pid, exit));
            return Some(exit);
        }
        None
    }
}

/// Stops all children: they have already been asked to shut down; wait up to `grace`, then
/// SIGTERM, wait one more second, then SIGKILL. Every child is reaped.
pub fn stop_all(procs: &mut [ServiceProc], grace: Duration) {
    let wait_all = |procs: &mut [ServiceProc], d: Duration| {
        let t0 = Instant::now();
        while procs.iter().any(|p| p.is_running()) && t0.elapsed() < d {
            for p in procs.iter_mut() {
                if let Some(e) = p.poll_exit() {
                    p.done.get_or_insert(e);
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    wait_all(procs, grace);
    for p in procs.iter().filter(|p| p.is_running()) {
        tracing::warn!(service = p.kind.name(), "did not stop in time, SIGTERM");
        p.signal(libc::SIGTERM);
    }
    wait_all(procs, Duration::from_secs(1));
    for p in procs.iter_mut() {
        if let Some(e) = p.kill_and_reap() {
            tracing::warn!(service = p.kind.name(), "killed");
            p.done.get_or_insert(e);
        }
    }
}
