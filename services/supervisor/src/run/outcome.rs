//! Whether a run that ended normally produced anything useful.
//!
//! A run can reach the end of its stream with every service healthy and still be worthless: a
//! sequence whose depth is all zero never initialises a map, so the SLAM service tracks every
//! frame and emits no pose. Such a run must not end "ok"; [`assess`] reads the SLAM service's
//! counters and says so, and it warns when only part of the frames got a pose.

use serde_json::{json, Value};
use sol_runtime::service::ServiceStats;
use std::collections::BTreeMap;

/// Below this fraction of frames with a pose the run ends with a warning in `report.json`
/// (it still ends normally: a short loss is a result, not a failure).
pub const LOW_POSE_FRACTION: f64 = 0.5;

/// What the SLAM service's counters say about a run's output.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Frames the SLAM service tracked (all instances).
    pub frames_tracked: u64,
    /// Frames that got a pose.
    pub poses: u64,
    /// Frames tracked in lockstep without a depth map.
    pub frames_without_depth: u64,
    /// Frames whose depth map held no valid value while the tracker needed depth.
    pub frames_depth_empty: u64,
    /// Set when the run produced nothing useful: the reason, for the exit detail.
    pub useless: Option<String>,
    /// Warnings for `report.json` (a run that is useful but partly so).
    pub warnings: Vec<String>,
}

impl Outcome {
    /// The `outcome` object of `report.json`.
    pub fn to_json(&self) -> Value {
        json!({
            "frames_tracked": self.frames_tracked,
            "poses": self.poses,
            "frames_without_depth": self.frames_without_depth,
            "frames_depth_empty": self.frames_depth_empty,
            "useful": self.useless.is_none(),
            "warnings": self.warnings,
        })
    }
}

fn sum(stats: &[ServiceStats], key: &str) -> u64 {
    stats
        .iter()
        .map(|s| s.counters.get(key).copied().unwrap_or(0))
        .sum()
}

/// Assesses the run from the services' stats; `None` when no SLAM service ran (nothing to
/// judge: a camera-only or depth-only run).
pub fn assess(stats: &BTreeMap<String, Vec<ServiceStats>>, slam_ran: bool) -> Option<Outcome> {
    if !slam_ran {
        return None;
    }
    let slam = stats.get("slam").map(Vec::as_slice).unwrap_or(&[]);
    let frames_tracked = sum(slam, "frames_tracked");
    let without_pose = sum(slam, "frames_without_pose");
    let poses = frames_tracked.saturating_sub(without_pose);
    let frames_without_depth = sum(slam, "frames_without_depth");
    let frames_depth_empty = sum(slam, "frames_depth_empty");
    let hint = if frames_depth_empty > 0 {
        format!(
            "; {frames_depth_empty} frames had a depth map without one valid (positive) value: \
             check the dataset's depth files and depth_factor"
        )
    } else if frames_without_depth > 0 {
        format!("; {frames_without_depth} frames arrived without a depth map")
    } else {
        String::new()
    };
    let mut warnings = Vec::new();
    let useless = if frames_tracked == 0 {
        Some("the SLAM service tracked no frame".to_string())
    } else if poses == 0 {
        Some(format!(
            "no pose in {frames_tracked} tracked frames: the tracker never initialised a \
             map{hint}"
        ))
    } else {
        let fraction = poses as f64 / frames_tracked as f64;
        if fraction < LOW_POSE_FRACTION {
            warnings.push(format!(
                "only {poses} of {frames_tracked} frames got a pose ({:.0} %){hint}",
                100.0 * fraction
            ));
        }
        None
    };
    Some(Outcome {
        frames_tracked,
        poses,
        frames_without_depth,
        frames_depth_empty,
        useless,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slam_stats(counters: &[(&str, u64)]) -> BTreeMap<String, Vec<ServiceStats>> {
        let mut s = ServiceStats {
            service: "slam".into(),
            ..Default::default()
        };
        for (k, v) in counters {
            s.counters.insert(k.to_string(), *v);
        }
        BTreeMap::from([("slam".to_string(), vec![s])])
    }

    #[test]
    fn no_pose_at_all_is_useless_and_names_empty_depth() {
        let st = slam_stats(&[
            ("frames_tracked", 40),
            ("frames_without_pose", 40),
            ("frames_depth_empty", 40),
        ]);
        let o = assess(&st, true).expect("slam ran");
        assert_eq!(o.poses, 0);
        let why = o.useless.expect("useless run");
        assert!(why.contains("no pose in 40"), "{why}");
        assert!(why.contains("depth"), "{why}");
    }

    #[test]
    fn no_frame_tracked_is_useless() {
        let o = assess(&BTreeMap::new(), true).expect("slam ran");
        assert!(o.useless.is_some());
    }

    #[test]
    fn partial_poses_warn_but_stay_useful() {
        let st = slam_stats(&[("frames_tracked", 100), ("frames_without_pose", 70)]);
        let o = assess(&st, true).expect("slam ran");
        assert!(o.useless.is_none());
        assert_eq!(o.warnings.len(), 1, "{:?}", o.warnings);
        let st = slam_stats(&[("frames_tracked", 100), ("frames_without_pose", 3)]);
        let o = assess(&st, true).expect("slam ran");
        assert!(o.useless.is_none() && o.warnings.is_empty());
    }

    #[test]
    fn runs_without_slam_are_not_judged() {
        assert!(assess(&BTreeMap::new(), false).is_none());
    }
}
