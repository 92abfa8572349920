//! A one-line progress display for `sol run` on a terminal: where the camera is in the
//! sequence (a bar when the length is known), the rate, how far tracking and depth have come
//! and the learning steps. Redrawn in place at most every [`REDRAW`]; silent when stderr is not
//! a terminal (logs, CI, `2>file`), so scripts see exactly what they saw before.
//!
//! The supervisor's own log lines go to the same stderr: [`Progress::clear`] wipes the line
//! before the supervisor logs at its end, and a service's log line that lands in between is
//! overwritten by the next redraw's line start only as far as the progress line reaches.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// Shortest time between two redraws.
pub const REDRAW: Duration = Duration::from_millis(250);

/// Width of the bar in characters.
const BAR_WIDTH: usize = 24;

/// What one line shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProgressState {
    /// Dataset index of the camera's newest frame (`None` before the first).
    pub camera_seq: Option<u64>,
    /// One past the last dataset index the run will publish (`None`: a live source or unknown).
    pub end: Option<u64>,
    /// Frames per second published by the camera over the run so far.
    pub fps: f64,
    /// Dataset index of the frame the SLAM finished last.
    pub slam_seq: Option<u64>,
    /// Dataset index of the frame the depth service finished last.
    pub depth_seq: Option<u64>,
    /// Learning steps reported so far (`None` when the run does not learn).
    pub steps: Option<u64>,
    /// Service restarts so far.
    pub restarts: u32,
}

/// The text of one progress line (no line control characters).
pub fn render(s: &ProgressState) -> String {
    let seq = |v: Option<u64>| v.map_or_else(|| "-".to_string(), |x| x.to_string());
    let mut line = String::with_capacity(128);
    match (s.camera_seq, s.end.filter(|&e| e > 0)) {
        (cam, Some(end)) => {
            let done = cam.map_or(0, |c| c + 1).min(end);
            let filled = (done as usize * BAR_WIDTH) / end as usize;
            line.push('[');
            line.extend(std::iter::repeat_n('#', filled));
            line.extend(std::iter::repeat_n('-', BAR_WIDTH - filled));
            line.push_str(&format!("] frame {}/{end}", seq(cam)));
        }
        (cam, None) => line.push_str(&format!("frame {}", seq(cam))),
    }
    line.push_str(&format!(
        " · {:.1} fps · slam {} · depth {}",
        s.fps,
        seq(s.slam_seq),
        seq(s.depth_seq)
    ));
    if let Some(steps) = s.steps {
        line.push_str(&format!(" · learning steps {steps}"));
    }
    if s.restarts > 0 {
        line.push_str(&format!(" · restarts {}", s.restarts));
    }
    line
}

/// The progress line of one run (a no-op unless stderr is a terminal).
#[derive(Debug)]
pub struct Progress {
    enabled: bool,
    last_draw: Option<Instant>,
    /// First camera index seen and when, for the rate.
    first: Option<(u64, Instant)>,
    /// Frames between two published indices (`run.frame_stride`).
    stride: u64,
    drawn: bool,
}

impl Progress {
    /// A display on stderr if it is a terminal; `stride` converts index steps into frames.
    pub fn new(stride: u64) -> Self {
        Self::with_output(std::io::stderr().is_terminal(), stride)
    }

    /// A display that draws only when `enabled` (tests and non-terminals: false).
    pub fn with_output(enabled: bool, stride: u64) -> Self {
        Self {
            enabled,
            last_draw: None,
            first: None,
            stride: stride.max(1),
            drawn: false,
        }
    }

    /// Frames per second between the first camera index seen and `seq` now.
    fn fps(&mut self, seq: Option<u64>, now: Instant) -> f64 {
        let Some(seq) = seq else { return 0.0 };
        let (s0, t0) = *self.first.get_or_insert((seq, now));
        let dt = now.duration_since(t0).as_secs_f64();
        if dt <= 0.0 || seq < s0 {
            return 0.0;
        }
        ((seq - s0) / self.stride) as f64 / dt
    }

    /// Redraws the line when [`REDRAW`] has passed since the last one. `state.fps` is filled
    /// in here from the camera index.
    pub fn tick(&mut self, mut state: ProgressState) {
        let now = Instant::now();
        state.fps = self.fps(state.camera_seq, now);
        if !self.enabled
            || self
                .last_draw
                .is_some_and(|t| now.duration_since(t) < REDRAW)
        {
            return;
        }
        self.last_draw = Some(now);
        let mut err = std::io::stderr().lock();
        let _ = write!(err, "\r\x1b[2K{}", render(&state));
        let _ = err.flush();
        self.drawn = true;
    }

    /// Wipes the line (before the run's summary), so the terminal keeps only real output.
    pub fn clear(&mut self) {
        if self.enabled && self.drawn {
            let mut err = std::io::stderr().lock();
            let _ = write!(err, "\r\x1b[2K");
            let _ = err.flush();
            self.drawn = false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> ProgressState {
        ProgressState {
            camera_seq: Some(499),
            end: Some(1000),
            fps: 29.94,
            slam_seq: Some(497),
            depth_seq: Some(490),
            steps: Some(12),
            restarts: 0,
        }
    }

    #[test]
    fn a_known_length_gets_a_bar_filled_by_the_fraction_done() {
        let line = render(&state());
        assert!(
            line.starts_with(&format!("[{}{}]", "#".repeat(12), "-".repeat(12))),
            "{line}"
        );
        assert!(line.contains("frame 499/1000"), "{line}");
        assert!(line.contains("29.9 fps"), "{line}");
        assert!(line.contains("slam 497 · depth 490"), "{line}");
        assert!(line.contains("learning steps 12"), "{line}");
        assert!(!line.contains("restarts"), "{line}");
        let done = render(&ProgressState {
            camera_seq: Some(999),
            ..state()
        });
        assert!(
            done.starts_with(&format!("[{}]", "#".repeat(BAR_WIDTH))),
            "{done}"
        );
    }

    #[test]
    fn a_live_source_has_no_bar_and_a_run_without_learning_no_steps() {
        let line = render(&ProgressState {
            end: None,
            steps: None,
            restarts: 2,
            camera_seq: None,
            slam_seq: None,
            ..state()
        });
        assert!(line.starts_with("frame - ·"), "{line}");
        assert!(!line.contains('['), "{line}");
        assert!(!line.contains("learning"), "{line}");
        assert!(line.contains("slam -"), "{line}");
        assert!(line.contains("restarts 2"), "{line}");
    }

    #[test]
    fn the_rate_counts_frames_not_indices_and_a_disabled_display_stays_silent() {
        let mut p = Progress::with_output(false, 3);
        let t0 = Instant::now();
        assert_eq!(p.fps(Some(30), t0), 0.0);
        let fps = p.fps(Some(30 + 3 * 20), t0 + Duration::from_secs(2));
        assert!((fps - 10.0).abs() < 1e-9, "{fps}");
        p.tick(state());
        assert!(!p.drawn);
        p.clear();
    }
}
