//! Per-frame timing of the SLAM service for the run report: tracking time and its stages,
//! the lockstep wait for local mapping (apart from the tracking time), glass-to-pose latency
//! (the camera's publish stamp → this pose's publish, so it includes that wait) and whether
//! the pose was out within one frame period (the frame's deadline).

use sol_ipc::clock::monotonic_ns;
use sol_ipc::stats::{histogram, SharedHistogram};
use sol_runtime::service::ServiceContext;

use sol_messages::slam_histograms::{
    GLASS_TO_POSE, LOCKSTEP_MAPPING_WAIT, TRACKING_STAGES, TRACKING_TIME,
};
use sol_slam::{TrackResult, TrackTimings};

/// Names of the tracker's spans in a trace: the whole frame, then its stages in
/// [`TRACKING_STAGES`] order.
const TRACKING_SPAN: &str = "tracking";
/// Name of the lockstep wait for local mapping in a trace (right after the `tracking` span).
const MAPPING_WAIT_SPAN: &str = "lockstep mapping wait";
const STAGE_SPANS: [&str; 4] = ["extract", "prepare", "pose", "keyframe"];

/// What the trace needs of one tracked frame (`sol run --trace`).
#[derive(Debug, Clone, Copy)]
pub struct Traced {
    /// The frame.
    pub seq: u64,
    /// [`sol_trace::now_ns`] when tracking started (0 = not tracing).
    pub start_ns: u64,
    /// The frame became a keyframe.
    pub keyframe: bool,
}

/// The two times of one tracked frame, nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackTimes {
    /// The tracker's own time ([`TrackResult::tracking_s`]).
    pub tracking_ns: u64,
    /// Lockstep: the wait for local mapping after it ([`TrackResult::mapping_wait_s`]);
    /// `None` in realtime, where there is no such wait.
    pub mapping_wait_ns: Option<u64>,
}

impl TrackTimes {
    /// The times of `r`, a frame of a lockstep run when `lockstep`.
    pub fn of(r: &TrackResult, lockstep: bool) -> Self {
        Self {
            tracking_ns: (r.tracking_s * 1e9) as u64,
            mapping_wait_ns: lockstep.then_some((r.mapping_wait_s * 1e9) as u64),
        }
    }
}

/// The histograms and the deadline of one SLAM instance.
pub struct FrameTiming {
    glass: SharedHistogram,
    tracking: SharedHistogram,
    /// Created on the first lockstep frame, so a realtime run's stats have no such histogram.
    mapping_wait: Option<SharedHistogram>,
    /// One per [`TRACKING_STAGES`] entry, in its order.
    stages: [SharedHistogram; 4],
    period_ns: u64,
}

impl FrameTiming {
    /// Timing for a camera publishing at `rate_hz` / `stride`; records the period in the
    /// stats (`info.frame_period_ms`).
    pub fn new(ctx: &mut ServiceContext, rate_hz: f64, stride: u64) -> Self {
        let period_s = if rate_hz > 0.0 {
            stride.max(1) as f64 / rate_hz
        } else {
            0.0
        };
        ctx.stats
            .info
            .insert("frame_period_ms".into(), format!("{:.3}", period_s * 1e3));
        Self {
            glass: histogram(GLASS_TO_POSE),
            tracking: histogram(TRACKING_TIME),
            mapping_wait: None,
            stages: TRACKING_STAGES.map(|(name, _)| histogram(name)),
            period_ns: (period_s * 1e9) as u64,
        }
    }

    /// Records one frame after its pose was published: `frame_publish_ns` is the camera's
    /// stamp, `times` the tracker's time on it (and the lockstep wait after it, kept apart)
    /// and `stages` how the tracker's time divided. A
    /// frame within one period of its publication counts as `frames_within_deadline` (no
    /// deadline when the rate is unknown). When tracing, the same times become spans: the
    /// frame's `tracking` span (with the frame's flow) and its stages laid end to end from its
    /// start (the stages' own timers; the keyframe stage carries the flow of a new keyframe).
    pub fn record(
        &mut self,
        ctx: &mut ServiceContext,
        frame_publish_ns: u64,
        times: TrackTimes,
        stages: &TrackTimings,
        traced: Traced,
    ) {
        let tracking_ns = times.tracking_ns;
        let glass = monotonic_ns().saturating_sub(frame_publish_ns);
        if let Ok(mut h) = self.glass.lock() {
            h.record(glass);
        }
        if let Ok(mut h) = self.tracking.lock() {
            h.record(tracking_ns);
        }
        let stage_s = [
            stages.extract_s,
            stages.prepare_s,
            stages.pose_s,
            stages.keyframe_s,
        ];
        let mut stage_start = traced.start_ns;
        for ((hist, s), name) in self.stages.iter().zip(stage_s).zip(STAGE_SPANS) {
            let ns = (s * 1e9) as u64;
            if let Ok(mut h) = hist.lock() {
                h.record(ns);
            }
            if traced.keyframe && name == "keyframe" {
                sol_trace::record_with_flow(name, traced.seq, stage_start, ns, traced.seq);
            } else {
                sol_trace::record(name, traced.seq, stage_start, ns);
            }
            if traced.start_ns != 0 {
                stage_start += ns;
            }
        }
        let seq = traced.seq;
        sol_trace::record_with_flow(TRACKING_SPAN, seq, traced.start_ns, tracking_ns, seq);
        if let Some(wait_ns) = times.mapping_wait_ns {
            let hist = self
                .mapping_wait
                .get_or_insert_with(|| histogram(LOCKSTEP_MAPPING_WAIT));
            if let Ok(mut h) = hist.lock() {
                h.record(wait_ns);
            }
            let start = if traced.start_ns == 0 {
                0
            } else {
                traced.start_ns + tracking_ns
            };
            sol_trace::record(MAPPING_WAIT_SPAN, seq, start, wait_ns);
        }
        if self.period_ns == 0 || glass <= self.period_ns {
            ctx.stats.add("frames_within_deadline", 1);
        }
    }
}
