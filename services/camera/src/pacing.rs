//! Realtime pacing: frame `i` is due at `wall0 + (t_i − t0) / speed`.

use std::time::{Duration, Instant};

/// Maps dataset timestamps to wall-clock deadlines.
#[derive(Debug, Clone)]
pub struct RealtimeClock {
    speed: f64,
    base: Option<(f64, Instant)>,
}

impl RealtimeClock {
    /// A clock running dataset time `speed` times faster than the wall clock.
    pub fn new(speed: f64) -> Self {
        Self { speed, base: None }
    }

    /// The wall-clock instant frame time `t` is due; the first call anchors the clock at now
    /// (also after a restart, so a resumed camera does not try to catch up lost time).
    pub fn due(&mut self, t: f64) -> Instant {
        let (t0, w0) = *self.base.get_or_insert((t, Instant::now()));
        let dt = ((t - t0) / self.speed).max(0.0);
        w0 + Duration::from_secs_f64(dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_follow_timestamps_and_speed() {
        let mut c = RealtimeClock::new(2.0);
        let a = c.due(100.0);
        let b = c.due(101.0);
        let d = b.duration_since(a).as_secs_f64();
        assert!((d - 0.5).abs() < 1e-6, "{d}");
        // Time never runs backwards for out-of-order stamps.
        assert_eq!(c.due(99.0), a);
    }
}
