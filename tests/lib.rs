//! Helpers for the cross-process fault tests: locate the built binaries and the shared data,
//! write a test config, start `sol run` with a fixed run id, find and kill processes of a run,
//! and check that a run left no process and no shared memory behind.
//!
//! The tests spawn the real binaries; build them first with
//! `cargo build --release --workspace --bins`.
#![warn(missing_docs)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The workspace root (parent of this crate).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

/// `$SOL_SHARED` or `<workspace>/../shared`, made absolute.
pub fn shared_dir() -> PathBuf {
    let d = std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("../shared"));
    std::fs::canonicalize(&d).unwrap_or(d)
}

/// Folder of the built binaries: `$SOL_BIN_DIR`, else `$CARGO_TARGET_DIR/release` or
/// `<workspace>/target/release`. Panics with the build command if `sol` is missing.
pub fn bin_dir() -> PathBuf {
    let dir = if let Some(d) = std::env::var_os("SOL_BIN_DIR") {
        PathBuf::from(d)
    } else {
        let target = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| workspace_root().join("target"));
        target.join("release")
    };
    for b in ["sol", "sol-camera-service"] {
        assert!(
            dir.join(b).is_file(),
            "{} not found: run `cargo build --release --workspace --bins` first",
            dir.join(b).display()
        );
    }
    dir
}

/// A run id unique to this test process and tag.
pub fn test_run_id(tag: &str) -> String {
    format!("it{tag}{}", std::process::id())
}

/// Writes a config running only the given services on 7-Scenes into `dir/config.toml`.
pub fn write_config(dir: &Path, services: &[&str], extra: &str) -> PathBuf {
    let list = services
        .iter()
        .map(|s| format!("{s:?}"))
        .collect::<Vec<_>>()
        .join(", ");
    let text = format!(
        "[run]\nshared_dir = {:?}\ndataset = \"data/7scenes-redkitchen\"\nout_dir = {:?}\nservices = [{list}]\nadapt = false\n{extra}\n",
        shared_dir().display().to_string(),
        dir.join("out").display().to_string(),
    );
    let path = dir.join("config.toml");
    std::fs::write(&path, text).expect("write test config");
    path
}

/// A running `sol run`, killed on drop if still alive.
pub struct SolRun {
    /// The supervisor process.
    pub child: Child,
    /// Run id (fixed through `SOL_RUN_ID`).
    pub run_id: String,
    /// Output folder.
    pub out: PathBuf,
}

impl SolRun {
    /// Starts `sol run CONFIG ARGS…` with run id `run_id`.
    pub fn start(config: &Path, run_id: &str, args: &[&str]) -> Self {
        let bins = bin_dir();
        let out = config.parent().map(|p| p.join("out")).unwrap_or_default();
        let child = Command::new(bins.join("sol"))
            .arg("run")
            .arg(config)
            .args(args)
            .env("SOL_RUN_ID", run_id)
            .env("SOL_BIN_DIR", &bins)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn sol run");
        Self {
            child,
            run_id: run_id.to_string(),
            out,
        }
    }

    /// Waits up to `timeout` for the supervisor to exit; returns its exit code (or 128+signal).
    pub fn wait(&mut self, timeout: Duration) -> Option<i32> {
        use std::os::unix::process::ExitStatusExt;
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s.code().unwrap_or_else(|| 128 + s.signal().unwrap_or(0)));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// The parsed `report.json`.
    pub fn report(&self) -> serde_json::Value {
        let text = std::fs::read_to_string(self.out.join("report.json")).expect("report.json");
        serde_json::from_str(&text).expect("report.json is JSON")
    }

    /// Sends `sig` to the supervisor.
    pub fn signal(&self, sig: i32) {
        // SAFETY: plain syscall on our own child's pid.
        unsafe {
            libc::kill(self.child.id() as i32, sig);
        }
    }
}

impl Drop for SolRun {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        for pid in pids_of_run(&self.run_id) {
            kill9(pid);
        }
    }
}

/// Pids of live processes whose command line carries `run_id` (the supervisor passes it to
/// every service as `--run-id`).
pub fn pids_of_run(run_id: &str) -> Vec<i32> {
    let mut pids = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return pids;
    };
    for e in entries.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let zombie = std::fs::read_to_string(e.path().join("stat"))
            .map(|s| s.contains(") Z "))
            .unwrap_or(false);
        let cmd = String::from_utf8_lossy(&cmd);
        if !zombie && cmd.split('\0').any(|a| a == run_id) {
            pids.push(pid);
        }
    }
    pids
}

/// Pid of the run's service `service` (e.g. "camera"), if running.
pub fn service_pid(run_id: &str, service: &str) -> Option<i32> {
    let bin = format!("sol-{service}-service");
    pids_of_run(run_id).into_iter().find(|pid| {
        std::fs::read(format!("/proc/{pid}/cmdline"))
            .map(|c| String::from_utf8_lossy(&c).contains(&bin))
            .unwrap_or(false)
    })
}

/// SIGKILL.
pub fn kill9(pid: i32) {
    // SAFETY: plain syscall; the pid belongs to a process of the test's own run.
    unsafe {
        libc::kill(pid, libc::SIGKILL);
    }
}

/// Asserts that no process of the run is alive (waits up to 3 s for them to go).
pub fn assert_no_processes(run_id: &str) {
    let t0 = Instant::now();
    loop {
        let left = pids_of_run(run_id);
        if left.is_empty() {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(3),
            "orphan processes of run {run_id}: {left:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Asserts that no shared-memory segment or iceoryx2 file of the run is left (`/dev/shm`,
/// `/tmp/iceoryx2`).
pub fn assert_no_shm(run_id: &str) {
    let left = sol_ipc::cleanup::list_run_files(run_id);
    assert!(
        left.is_empty(),
        "leftover shared memory of run {run_id}: {left:?}"
    );
}
