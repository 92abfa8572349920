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
    /// Frames published so far by this run, over all camera instances (what `run.max_frames`
    /// limits; absent in files of older versions).
    #[serde(default)]
    pub published: u64,
}

/// Frames published before this instance: the persisted count of the same run, else 0.
pub fn published_before(state: Option<&CameraState>, run_id: &str) -> u64 {
    match state {
        Some(s) if s.run_id == run_id => s.published,
        _ => 0,
    }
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
            published: 14,
        };
        assert_eq!(resume_point(None, Some(&s), "r1"), 42);
        assert_eq!(resume_point(None, Some(&s), "r2"), 0);
        assert_eq!(resume_point(Some(7), Some(&s), "r1"), 7);
        assert_eq!(resume_point(None, None, "r1"), 0);
        assert_eq!(published_before(Some(&s), "r1"), 14);
        assert_eq!(published_before(Some(&s), "r2"), 0);
        let old: CameraState =
            serde_json::from_str(r#"{"run_id":"r1","last_published_seq":3,"finished":false}"#)
                .unwrap();
        assert_eq!(old.published, 0);
    }
}
