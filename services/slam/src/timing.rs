//! Per-frame timing of the SLAM service for the run report: tracking time and its stages,
//! glass-to-pose latency (the camera's publish stamp → this pose's publish) and whether the
//! pose was out within one frame period (the frame's deadline).

use sol_ipc::clock::monotonic_ns;
use sol_ipc::service::ServiceContext;
use sol_ipc::stats::{histogram, SharedHistogram};

use sol_messages::slam_histograms::{GLASS_TO_POSE, TRACKING_STAGES, TRACKING_TIME};
use sol_slam::TrackTimings;

/// Names of the tracker's spans in a trace: the whole frame, then its stages in
/// [`TRACKING_STAGES`] order.
const TRACKING_SPAN: &str = "tracking";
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

/// The histograms and the deadline of one SLAM instance.
pub struct FrameTiming {
    glass: SharedHistogram,
    tracking: SharedHistogram,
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
            stages: TRACKING_STAGES.map(|(name, _)| histogram(name)),
            period_ns: (period_s * 1e9) as u64,
        }
    }

    /// Records one frame after its pose was published: `frame_publish_ns` is the camera's
    /// stamp, `tracking_ns` the tracker's time on it and `stages` how that time divided. A
    /// frame within one period of its publication counts as `frames_within_deadline` (no
    /// deadline when the rate is unknown). When tracing, the same times become spans: the
    /// frame's `tracking` span (with the frame's flow) and its stages laid end to end from its
    /// start (the stages' own timers; the keyframe stage carries the flow of a new keyframe).
    pub fn record(
        &self,
        ctx: &mut ServiceContext,
        frame_publish_ns: u64,
        tracking_ns: u64,
        stages: &TrackTimings,
        traced: Traced,
    ) {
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
        if self.period_ns == 0 || glass <= self.period_ns {
            ctx.stats.add("frames_within_deadline", 1);
        }
    }
}
