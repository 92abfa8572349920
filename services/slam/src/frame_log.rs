//! `frames.csv`: one line per frame the SLAM tracked (sequence number, dataset time, tracking
//! state), appended and flushed like the trajectory, so a restarted SLAM continues the file.
//!
//! The trajectory files hold poses only; this log says what became of every frame, which is
//! what the supervisor needs to count the frames a fault cost (`report.json` `faults`) and
//! to find the poses on both sides of its seam (by time, in `trajectory.tum`).

use sol_messages::TrackingState;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::Path;

/// File name of the log in the run folder.
pub const FRAME_LOG: &str = "frames.csv";

/// Header line of [`FRAME_LOG`].
pub const FRAME_LOG_HEADER: &str = "seq,time_s,state";

/// Appending writer of [`FRAME_LOG`].
pub struct FrameLog {
    file: File,
    line: String,
}

impl FrameLog {
    /// Opens `<out>/frames.csv` for appending (writing the header into a new file).
    pub fn open(out: &Path) -> anyhow::Result<Self> {
        std::fs::create_dir_all(out)?;
        let path = out.join(FRAME_LOG);
        let fresh = std::fs::metadata(&path)
            .map(|m| m.len() == 0)
            .unwrap_or(true);
        let mut file = OpenOptions::new().create(true).append(true).open(&path)?;
        if fresh {
            writeln!(file, "{FRAME_LOG_HEADER}")?;
        }
        Ok(Self {
            file,
            line: String::with_capacity(64),
        })
    }

    /// Records frame `seq` (dataset time `t`) in `state`, flushed at once.
    pub fn write(&mut self, seq: u64, t: f64, state: TrackingState) -> anyhow::Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        let _ = writeln!(self.line, "{seq},{t:.6},{}", state_name(state));
        self.file.write_all(self.line.as_bytes())?;
        self.file.flush()?;
        Ok(())
    }
}

/// The name of `state` in [`FRAME_LOG`] (snake case, as in `report.json`).
pub fn state_name(state: TrackingState) -> &'static str {
    match state {
        TrackingState::NotInitialised => "not_initialised",
        TrackingState::Ok => "ok",
        TrackingState::RecentlyLost => "recently_lost",
        TrackingState::Lost => "lost",
        TrackingState::Recovering => "recovering",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appends_across_reopen_with_one_header() {
        let dir = std::env::temp_dir().join(format!("sol-frame-log-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut log = FrameLog::open(&dir).unwrap();
        log.write(0, 0.0, TrackingState::Ok).unwrap();
        drop(log);
        let mut log = FrameLog::open(&dir).unwrap();
        log.write(1, 0.033, TrackingState::Lost).unwrap();
        let text = std::fs::read_to_string(dir.join(FRAME_LOG)).unwrap();
        assert_eq!(text, "seq,time_s,state\n0,0.000000,ok\n1,0.033000,lost\n");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
