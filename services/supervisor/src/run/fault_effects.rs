//! What each fault of `sol run --faults` cost, read after the run from the SLAM's
//! `frames.csv` (every tracked frame's state), `trajectory.tum` (poses by time) and the
//! learner's step numbers: frames without pose across the fault's seam, the trajectory jump
//! at the seam, and learning steps redone after a depth-service restart.
//!
//! The seam of a fault runs from the camera frame at injection to the first frame with a pose
//! at or after the frame the camera was at when the service was back (restarted or resumed).
//! A frame of that range the SLAM never tracked (skipped while it was stopped, or never
//! published while the camera was down) counts as without pose: the world moved on and
//! the robot had no pose for it.

use serde_json::{json, Value};
use sol_messages::ServiceKind;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Name of the SLAM's per-frame log in the run folder (written by the SLAM service's
/// `frame_log` module).
pub const FRAME_LOG: &str = "frames.csv";

/// One injected fault, as the fault runner saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seam {
    /// The service it hit.
    pub service: ServiceKind,
    /// When it was injected.
    pub injected_at: Instant,
    /// The camera's frame at injection.
    pub from_seq: u64,
    /// The camera's frame when the service was back (`None`: never seen back).
    pub back_seq: Option<u64>,
}

/// Per-frame outcome: dataset time and whether the frame got a pose (the last line of a
/// frame wins: a frame tracked again after a restart).
pub type FrameStates = BTreeMap<u64, (f64, bool)>;

/// Reads `frames.csv` (`seq,time_s,state`); a missing file is an empty map, a malformed line
/// is skipped.
pub fn read_frame_log(path: &Path) -> FrameStates {
    let mut out = FrameStates::new();
    let Ok(text) = std::fs::read_to_string(path) else {
        return out;
    };
    for line in text.lines().skip(1) {
        let mut it = line.split(',');
        let (Some(seq), Some(t), Some(state)) = (it.next(), it.next(), it.next()) else {
            continue;
        };
        if let (Ok(seq), Ok(t)) = (seq.parse::<u64>(), t.parse::<f64>()) {
            out.insert(seq, (t, matches!(state, "ok" | "recovering")));
        }
    }
    out
}

/// Positions of `trajectory.tum` by time (a missing file or malformed line: skipped).
pub fn read_positions(path: &Path) -> Vec<(f64, [f64; 3])> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    text.lines()
        .filter_map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .filter_map(|s| s.parse().ok())
                .collect();
            (v.len() == 8).then(|| (v[0], [v[1], v[2], v[3]]))
        })
        .collect()
}

/// What one fault cost the trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct SeamEffect {
    /// First and last frame of the seam.
    pub frames: (u64, u64),
    /// Frames of the seam without a pose.
    pub frames_without_pose: u64,
    /// Distance between the first pose after the seam and where the camera's constant
    /// velocity before it (the last two poses) put it, in the trajectory's units (metres for
    /// RGB-D and predicted depth); `None` without two poses before and one after.
    pub jump: Option<f64>,
    /// The same constant-velocity residual over one frame, median over the whole trajectory:
    /// the scale against which `jump` is large or not.
    pub typical_residual: Option<f64>,
}

/// Constant-velocity residual: where `b` is against the extrapolation of `a0 → a` to `b`'s
/// time.
fn residual(a0: (f64, [f64; 3]), a: (f64, [f64; 3]), b: (f64, [f64; 3])) -> Option<f64> {
    let dt0 = a.0 - a0.0;
    if dt0 <= 0.0 {
        return None;
    }
    let k = (b.0 - a.0) / dt0;
    let d2: f64 = (0..3)
        .map(|i| {
            let pred = a.1[i] + (a.1[i] - a0.1[i]) * k;
            (b.1[i] - pred).powi(2)
        })
        .sum();
    Some(d2.sqrt())
}

/// The effect of one seam on the run's frames and trajectory.
pub fn seam_effect(seam: &Seam, frames: &FrameStates, poses: &[(f64, [f64; 3])]) -> SeamEffect {
    let back = seam.back_seq.unwrap_or(seam.from_seq).max(seam.from_seq);
    let end = frames
        .range(back..)
        .find(|(_, &(_, pose))| pose)
        .map(|(&s, _)| s)
        .or_else(|| frames.keys().next_back().copied())
        .unwrap_or(back)
        .max(seam.from_seq);
    let with_pose = frames
        .range(seam.from_seq..=end)
        .filter(|(_, &(_, pose))| pose)
        .count() as u64;
    let frames_without_pose = (end - seam.from_seq + 1).saturating_sub(with_pose);
    let time_of = |s: u64| frames.get(&s).map(|&(t, _)| t);
    let jump = (|| {
        let t_from = frames
            .range(..seam.from_seq)
            .rev()
            .find(|(_, &(_, p))| p)
            .map(|(_, &(t, _))| t)?;
        let t_end = time_of(end)?;
        let ia = poses.iter().rposition(|&(t, _)| t <= t_from + 1e-9)?;
        let ib = poses.iter().position(|&(t, _)| t >= t_end - 1e-9)?;
        if ia == 0 || ib <= ia {
            return None;
        }
        residual(poses[ia - 1], poses[ia], poses[ib])
    })();
    let mut r: Vec<f64> = poses
        .windows(3)
        .filter_map(|w| residual(w[0], w[1], w[2]))
        .collect();
    r.sort_by(f64::total_cmp);
    let typical_residual = r.get(r.len() / 2).copied();
    SeamEffect {
        frames: (seam.from_seq, end),
        frames_without_pose,
        jump,
        typical_residual,
    }
}

/// Learning steps redone after each depth-service fault: a restarted learner continues from
/// its last checkpoint, so steps after it are taken again. `regressions` are the learner's
/// step-number drops (when seen, steps redone); each counts for the last depth fault
/// injected before it.
pub fn steps_redone(seams: &[Option<Seam>], regressions: &[(Instant, u64)]) -> Vec<Option<u64>> {
    seams
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let s = s.as_ref().filter(|s| s.service == ServiceKind::Depth)?;
            let next = seams[i + 1..]
                .iter()
                .flatten()
                .filter(|n| n.service == ServiceKind::Depth)
                .map(|n| n.injected_at)
                .find(|&t| t >= s.injected_at);
            Some(
                regressions
                    .iter()
                    .filter(|(t, _)| *t >= s.injected_at && next.is_none_or(|n| *t < n))
                    .map(|&(_, n)| n)
                    .sum(),
            )
        })
        .collect()
}

/// Adds each fault's effects to the `faults` list of `report.json` (`frames_without_pose`,
/// `seam_frames`, `trajectory_jump`, `typical_step_residual`, and for depth faults
/// `learning_steps_redone` when the run learns).
pub fn annotate(
    faults: &mut Value,
    seams: &[Option<Seam>],
    out_dir: &Path,
    regressions: Option<&[(Instant, u64)]>,
) {
    let frames = read_frame_log(&out_dir.join(FRAME_LOG));
    let poses = read_positions(&out_dir.join("trajectory.tum"));
    let redone = regressions.map(|r| steps_redone(seams, r));
    let Some(list) = faults.as_array_mut() else {
        return;
    };
    for (i, (entry, seam)) in list.iter_mut().zip(seams).enumerate() {
        let (Some(obj), Some(seam)) = (entry.as_object_mut(), seam) else {
            continue;
        };
        let e = seam_effect(seam, &frames, &poses);
        obj.insert("seam_frames".into(), json!([e.frames.0, e.frames.1]));
        obj.insert("frames_without_pose".into(), json!(e.frames_without_pose));
        obj.insert("trajectory_jump".into(), json!(e.jump));
        obj.insert("typical_step_residual".into(), json!(e.typical_residual));
        if let Some(n) = redone.as_ref().and_then(|r| r[i]) {
            obj.insert("learning_steps_redone".into(), json!(n));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn frames(states: &[(u64, bool)]) -> FrameStates {
        states
            .iter()
            .map(|&(s, p)| (s, (s as f64 * 0.1, p)))
            .collect()
    }

    /// Camera moving at 1 unit per frame along x; frames in `gaps` have no pose.
    fn line(n: u64, gaps: &[u64], jump_at: Option<(u64, f64)>) -> Vec<(f64, [f64; 3])> {
        (0..n)
            .filter(|s| !gaps.contains(s))
            .map(|s| {
                let extra = jump_at.filter(|&(j, _)| s >= j).map_or(0.0, |(_, d)| d);
                (s as f64 * 0.1, [s as f64, extra, 0.0])
            })
            .collect()
    }

    fn seam(from: u64, back: Option<u64>) -> Seam {
        Seam {
            service: ServiceKind::Slam,
            injected_at: Instant::now(),
            from_seq: from,
            back_seq: back,
        }
    }

    #[test]
    fn a_stall_costs_the_untracked_frames_and_a_jump_shows_at_the_seam() {
        // Frames 10..=14 never tracked (SLAM stopped), back at 15; the map came back 0.5 off.
        let f: FrameStates = frames(
            &(0..30)
                .filter(|s| !(10..15).contains(s))
                .map(|s| (s, true))
                .collect::<Vec<_>>(),
        );
        let gaps: Vec<u64> = (10..15).collect();
        let e = seam_effect(&seam(10, Some(15)), &f, &line(30, &gaps, Some((15, 0.5))));
        assert_eq!(e.frames, (10, 15));
        assert_eq!(e.frames_without_pose, 5);
        let jump = e.jump.unwrap();
        assert!((jump - 0.5).abs() < 1e-9, "{jump}");
        assert!(e.typical_residual.unwrap() < 1e-9);
        // Without the offset the seam is smooth.
        let e = seam_effect(&seam(10, Some(15)), &f, &line(30, &gaps, None));
        assert!(e.jump.unwrap() < 1e-9);
    }

    #[test]
    fn a_fault_the_tracker_did_not_feel_costs_nothing() {
        let f = frames(&(0..30).map(|s| (s, true)).collect::<Vec<_>>());
        let e = seam_effect(&seam(12, Some(14)), &f, &line(30, &[], None));
        assert_eq!(e.frames_without_pose, 0);
        assert_eq!(e.frames, (12, 14));
        // Tracked but lost frames count too.
        let mut f2 = f.clone();
        f2.insert(15, (1.5, false));
        f2.insert(16, (1.6, false));
        let e = seam_effect(&seam(14, Some(15)), &f2, &line(30, &[15, 16], None));
        assert_eq!((e.frames, e.frames_without_pose), ((14, 17), 2));
    }

    #[test]
    fn redone_steps_go_to_the_last_depth_fault_before_them() {
        let t0 = Instant::now();
        let at = |ms| t0 + Duration::from_millis(ms);
        let d = |ms| {
            Some(Seam {
                service: ServiceKind::Depth,
                injected_at: at(ms),
                from_seq: 0,
                back_seq: None,
            })
        };
        let slam = Some(Seam {
            service: ServiceKind::Slam,
            ..d(500).unwrap()
        });
        let seams = [d(100), slam, d(1000), None];
        let r = steps_redone(
            &seams,
            &[(at(50), 9), (at(300), 3), (at(1200), 4), (at(1300), 1)],
        );
        assert_eq!(r, vec![Some(3), None, Some(5), None]);
    }

    #[test]
    fn frame_log_lines_parse_and_the_last_line_of_a_frame_wins() {
        let dir = std::env::temp_dir().join(format!("sol-fx-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(FRAME_LOG);
        std::fs::write(
            &p,
            "seq,time_s,state\n0,0.0,ok\n1,0.1,lost\nbad\n1,0.1,recovering\n",
        )
        .unwrap();
        let f = read_frame_log(&p);
        assert_eq!(f.get(&0), Some(&(0.0, true)));
        assert_eq!(f.get(&1), Some(&(0.1, true)));
        assert_eq!(f.len(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
