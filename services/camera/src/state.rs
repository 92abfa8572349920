//! Persisted progress, so a restarted camera resumes after the last frame it published.

use serde::{Deserialize, Serialize};

/// `<out>/state/camera.json`, rewritten atomically after every published frame.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CameraState {
    /// Run the state belongs to (a new run with the same output folder starts from zero).
    pub run_id: String,
    /// Sequence number of the last frame published.
    pub last_published_seq: u64,
    /// Whether the end of the sequence was reached.
    pub finished: bool,
}

/// The first frame to read: `--resume-from` if given, else one past the persisted state of the
/// same run, else 0.
pub fn resume_point(explicit: Option<u64>, state: Option<&CameraState>, run_id: &str) -> u64 {
    if let Some(seq) = explicit {
        return seq;
    }
    match state {
        Some(s) if s.run_id == run_id => s.last_published_seq + 1,
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_only_within_the_same_run() {
        let s = CameraState {
            run_id: "r1".into(),
            last_published_seq: 41,
            finished: false,
        };
        assert_eq!(resume_point(None, Some(&s), "r1"), 42);
        assert_eq!(resume_point(None, Some(&s), "r2"), 0);
        assert_eq!(resume_point(Some(7), Some(&s), "r1"), 7);
        assert_eq!(resume_point(None, None, "r1"), 0);
    }
}
