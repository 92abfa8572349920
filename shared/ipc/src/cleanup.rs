//! Dead-node cleanup and removal of a run's leftover files.

use crate::error::IpcError;
use iceoryx2::prelude::*;
use std::path::{Path, PathBuf};

/// Removes the stale resources of every dead node visible under `config` (one run's nodes, as
/// the run prefix scopes the node list); returns how many nodes were cleaned.
pub fn cleanup_dead_nodes(config: &Config) -> u64 {
    let mut dead = Vec::new();
    let listed = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::debug!(error = ?e, "listing nodes failed");
    }
    let mut cleaned = 0;
    for view in dead {
        match view.try_remove_stale_resources() {
            Ok(()) => cleaned += 1,
            Err(e) => tracing::debug!(error = ?e, "dead node cleanup failed"),
        }
    }
    cleaned
}

/// Counts the nodes of a run by state: (alive, dead).
pub fn count_nodes(run_id: &str) -> Result<(usize, usize), IpcError> {
    let config = crate::node::run_config(run_id)?;
    let (mut alive, mut dead) = (0, 0);
    Node::<ipc::Service>::list(&config, |state| {
        match state {
            NodeState::Alive(_) => alive += 1,
            NodeState::Dead(_) => dead += 1,
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Cleanup {
        run_id: run_id.to_string(),
        message: format!("{e:?}"),
    })?;
    Ok((alive, dead))
}

/// Directories iceoryx2 writes to: the POSIX shared-memory mount (segments) and the root path
/// of iceoryx2's config (service, node and connection files), taken from iceoryx2 itself so a
/// changed root path is followed.
pub fn resource_dirs() -> [PathBuf; 2] {
    let root = iceoryx2::config::Config::default();
    [
        PathBuf::from(POSIX_SHM_DIR),
        PathBuf::from(root.global.root_path().as_str()),
    ]
}

/// Where Linux exposes POSIX shared-memory objects (`shm_open` names).
const POSIX_SHM_DIR: &str = "/dev/shm";

/// Every file or directory below the iceoryx2 directories whose name carries the run prefix.
pub fn list_run_files(run_id: &str) -> Vec<PathBuf> {
    let prefix = crate::node::run_prefix(run_id);
    let mut out = Vec::new();
    for dir in resource_dirs() {
        collect(&dir, &prefix, 0, &mut out);
    }
    out
}

fn collect(dir: &Path, prefix: &str, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name();
        if name.to_string_lossy().starts_with(prefix) {
            out.push(path);
        } else if depth < 3 && e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
            collect(&path, prefix, depth + 1, out);
        }
    }
}

/// Removes what a run left behind once all its processes are gone: first iceoryx2's own
/// dead-node cleanup, then any remaining file carrying the run prefix. Returns the number of
/// dead nodes cleaned and files removed. Call only when no process of the run is alive.
pub fn remove_run_resources(run_id: &str) -> Result<(u64, usize), IpcError> {
    let config = crate::node::run_config(run_id)?;
    let cleaned = cleanup_dead_nodes(&config);
    let mut removed = 0;
    for path in list_run_files(run_id) {
        let r = if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        match r {
            Ok(()) => removed += 1,
            Err(e) => tracing::warn!(path = %path.display(), error = %e, "cannot remove leftover"),
        }
    }
    Ok((cleaned, removed))
}

/// Run ids that have files in the iceoryx2 directories (from the `sol_<run_id>_` prefix).
pub fn list_runs() -> Vec<String> {
    let mut runs = std::collections::BTreeSet::new();
    for dir in resource_dirs() {
        let mut files = Vec::new();
        collect(&dir, "sol_", 0, &mut files);
        for f in files {
            let name = f.file_name().map(|n| n.to_string_lossy().into_owned());
            if let Some(rest) = name.as_deref().and_then(|n| n.strip_prefix("sol_")) {
                if let Some((id, _)) = rest.split_once('_') {
                    if crate::node::validate_run_id(id).is_ok() {
                        runs.insert(id.to_string());
                    }
                }
            }
        }
    }
    runs.into_iter().collect()
}

/// Removes the leftovers of runs that have no live node any more and whose files are older
/// than `min_age` (so a run that is just starting is never touched) — e.g. after a supervisor
/// was killed with SIGKILL. Returns the run ids cleaned.
pub fn remove_stale_runs(min_age: std::time::Duration) -> Vec<String> {
    let mut cleaned = Vec::new();
    for run in list_runs() {
        let alive = count_nodes(&run).map(|(a, _)| a).unwrap_or(1);
        if alive > 0 {
            continue;
        }
        let young = list_run_files(&run).iter().any(|p| {
            std::fs::metadata(p)
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_none_or(|age| age < min_age)
        });
        if young {
            continue;
        }
        if remove_run_resources(&run).is_ok() {
            tracing::info!(run_id = run, "removed leftovers of a dead run");
            cleaned.push(run);
        }
    }
    cleaned
}

/// A run id whose resources are removed ([`remove_run_resources`]) when it is dropped: for a
/// test or tool that creates nodes under a run id of its own. Declare it before the nodes so
/// it drops after them, and the run leaves nothing in `/dev/shm`.
pub struct RemoveOnDrop(pub String);

impl std::ops::Deref for RemoveOnDrop {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        if let Err(e) = remove_run_resources(&self.0) {
            tracing::warn!(run = %self.0, error = %e, "could not remove the run's resources");
        }
    }
}
