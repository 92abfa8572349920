//! Learning progress persisted beside the run's outputs, so a depth service that dies and is
//! restarted keeps what it learned: the refiners with the learner's Adam moments
//! (`<out>/refiners.safetensors`) and the step they belong to (`<out>/state/depth.json`, scoped by run id so a new run in the same folder
//! starts fresh). Both files are replaced atomically (write to a temporary file, then rename),
//! so a kill in the middle of a write leaves the previous checkpoint intact.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use sol_networks::{AdamState, DepthNet};
use std::path::{Path, PathBuf};

/// Learning steps between two periodic checkpoints: at most this many steps are redone after
/// a crash (each is about a second on this CPU), while a checkpoint costs a few milliseconds.
pub const CHECKPOINT_EVERY_STEPS: u64 = 10;

/// What a restarted depth service needs to continue learning where it left off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnState {
    /// Run the checkpoint belongs to.
    pub run_id: String,
    /// Learning steps the learner had taken when the refiners were checkpointed (the
    /// learning-rate schedule resumes here). With the regression guard the refiners are the
    /// accepted state at that step (possibly from an earlier step, or the frozen network),
    /// never a candidate the guard had not accepted.
    pub step: u64,
    /// Learning had been stopped (stop rule): the restarted service only infers.
    pub stopped: bool,
}

/// Where the refiners and the learning state of a run live.
#[derive(Debug, Clone)]
pub struct CheckpointFiles {
    /// Refiner checkpoint (safetensors).
    pub refiners: PathBuf,
    /// Learning state (JSON).
    pub state: PathBuf,
    /// Current run id.
    pub run_id: String,
}

impl CheckpointFiles {
    /// The files of run `run_id` under `out_dir`.
    pub fn new(out_dir: &Path, run_id: &str) -> Self {
        Self {
            refiners: out_dir.join("refiners.safetensors"),
            state: out_dir.join("state").join("depth.json"),
            run_id: run_id.to_string(),
        }
    }

    /// The state of an earlier instance of this run, when both files are there; `None` for a
    /// fresh run (no state, another run's state, or no refiners file). An unreadable state
    /// file is an error: silently starting over would lose what was learned.
    pub fn resume_state(&self) -> Result<Option<LearnState>> {
        if !self.state.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&self.state)
            .with_context(|| format!("reading {}", self.state.display()))?;
        let st: LearnState = serde_json::from_str(&text)
            .with_context(|| format!("parsing {}", self.state.display()))?;
        Ok((st.run_id == self.run_id && self.refiners.exists()).then_some(st))
    }

    /// Writes `net`'s refiners with the learner's optimiser state (`optimizer`, when it
    /// belongs to them) and the state for `step`, each atomically, refiners first (a state
    /// never names steps its refiners file does not hold).
    pub fn save(
        &self,
        net: &DepthNet,
        optimizer: Option<&AdamState>,
        step: u64,
        stopped: bool,
    ) -> Result<()> {
        let tmp = self.refiners.with_extension("safetensors.tmp");
        net.save_refiners(&tmp, optimizer)
            .with_context(|| format!("checkpointing {}", tmp.display()))?;
        std::fs::rename(&tmp, &self.refiners).with_context(|| {
            format!("renaming {} to {}", tmp.display(), self.refiners.display())
        })?;
        let state = LearnState {
            run_id: self.run_id.clone(),
            step,
            stopped,
        };
        if let Some(dir) = self.state.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let tmp = self.state.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_vec_pretty(&state)?)
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &self.state)
            .with_context(|| format!("renaming {} to {}", tmp.display(), self.state.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_of_another_run_or_without_refiners_is_not_resumed() {
        let dir = tempfile::tempdir().unwrap();
        let files = CheckpointFiles::new(dir.path(), "r1");
        assert!(files.resume_state().unwrap().is_none());
        std::fs::create_dir_all(dir.path().join("state")).unwrap();
        let st = LearnState {
            run_id: "r1".into(),
            step: 20,
            stopped: false,
        };
        std::fs::write(&files.state, serde_json::to_vec(&st).unwrap()).unwrap();
        // No refiners file yet: nothing to resume.
        assert!(files.resume_state().unwrap().is_none());
        std::fs::write(&files.refiners, b"x").unwrap();
        assert_eq!(files.resume_state().unwrap(), Some(st));
        // Another run in the same folder starts fresh.
        let other = CheckpointFiles::new(dir.path(), "r2");
        assert!(other.resume_state().unwrap().is_none());
        // A corrupt state file is an error, not a silent fresh start.
        std::fs::write(&files.state, b"{not json").unwrap();
        assert!(files.resume_state().is_err());
    }
}
