//! The one line `sol run` prints at the end: did the machine keep up with the camera?

use serde_json::Value;

/// Poses for at least this share of the published frames (issue 12's floor).
pub const MIN_POSES_PCT: f64 = 99.0;
/// At most this share of frames may miss their deadline (one frame period).
pub const MAX_MISS_PCT: f64 = 1.0;
/// Glass-to-pose p99 at most this, ms.
pub const MAX_GLASS_P99_MS: f64 = 50.0;

/// Whether the figures of `report.json`'s `realtime` section meet the floors above.
pub fn kept_up(rt: &Value) -> bool {
    let f = |p: &str| rt.pointer(p).and_then(Value::as_f64).unwrap_or(f64::NAN);
    f("/poses_pct") >= MIN_POSES_PCT
        && f("/deadline/miss_pct") <= MAX_MISS_PCT
        && f("/glass_to_pose_ms/p99") <= MAX_GLASS_P99_MS
}

/// The summary line, e.g. `sol: kept up: no — poses 75.7 % of 1000 frames, …`.
pub fn summary_line(report: &Value) -> String {
    let rt = &report["realtime"];
    let num = |p: &str| rt.pointer(p).cloned().unwrap_or(Value::Null);
    let ms = |v: Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.1} ms"));
    let verdict = if report["mode"] == "realtime" {
        if kept_up(rt) {
            "kept up: yes"
        } else {
            "kept up: no"
        }
    } else {
        "lockstep (paced by its consumers)"
    };
    format!(
        "sol: {verdict} — poses {} % of {} frames, deadline misses {} ({} %, period {}), \
         learning {} steps ({}/s), glass-to-pose p99 {}, tracking p99 {}, CPU {} cores",
        num("/poses_pct"),
        num("/frames_published"),
        num("/deadline/misses"),
        num("/deadline/miss_pct"),
        ms(num("/deadline/frame_period_ms")),
        num("/learning/steps"),
        num("/learning/steps_per_s"),
        ms(num("/glass_to_pose_ms/p99")),
        ms(report
            .pointer("/tracking/time_ms/p99")
            .cloned()
            .unwrap_or(Value::Null)),
        num("/cpu_cores_used"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn verdict_follows_the_floors() {
        let mut r = json!({
            "mode": "realtime",
            "realtime": {
                "poses_pct": 99.5, "frames_published": 1000,
                "deadline": { "misses": 3, "miss_pct": 0.3, "frame_period_ms": 33.333 },
                "learning": { "steps": 120, "steps_per_s": 3.5 },
                "glass_to_pose_ms": { "p99": 41.0 }, "cpu_cores_used": 1.9,
            },
            "tracking": { "time_ms": { "p99": 20.0 } },
        });
        let line = summary_line(&r);
        assert!(line.starts_with("sol: kept up: yes"), "{line}");
        assert!(line.contains("glass-to-pose p99 41.0 ms"), "{line}");
        assert!(line.contains("period 33.3 ms"), "{line}");
        r["realtime"]["glass_to_pose_ms"]["p99"] = json!(51.0);
        assert!(summary_line(&r).starts_with("sol: kept up: no"));
        r["realtime"]["glass_to_pose_ms"]["p99"] = json!(41.0);
        r["realtime"]["poses_pct"] = json!(98.0);
        assert!(!kept_up(&r["realtime"]));
        r["mode"] = json!("lockstep");
        assert!(summary_line(&r).starts_with("sol: lockstep"));
        assert!(!kept_up(&json!({})));
    }
}
