//! The map's size for the run report: the local map each frame was tracked against (median
//! over the frames that ran local-map tracking) and the map at the end of the run (points,
//! keyframes, points merged by fusion), as `info` entries of the SLAM service's stats that
//! the report gives under `tracking`.

use sol_runtime::service::ServiceContext;
use sol_slam::Tracker;

/// Per-frame local-map sizes of one SLAM instance.
#[derive(Debug, Default)]
pub struct MapSize {
    local: Vec<u32>,
}

impl MapSize {
    /// Records the local-map size of one tracked frame (0 = no local-map tracking, skipped).
    pub fn record(&mut self, local_map_points: usize) {
        if local_map_points > 0 {
            self.local
                .push(local_map_points.min(u32::MAX as usize) as u32);
        }
    }

    /// Median of the recorded sizes (None without any).
    pub fn local_median(&self) -> Option<u32> {
        let mut v = self.local.clone();
        if v.is_empty() {
            return None;
        }
        v.sort_unstable();
        Some(v[(v.len() - 1) / 2])
    }

    /// Writes `map_points_final`, `map_keyframes_final`, `map_points_fused` and
    /// `local_map_points_p50` into the stats' info (end of the run, mapping idle).
    pub fn finish(&self, ctx: &mut ServiceContext, tracker: &Tracker) {
        let map = tracker.map();
        let Ok(m) = map.lock() else {
            return;
        };
        let info = &mut ctx.stats.info;
        info.insert("map_points_final".into(), m.n_points().to_string());
        info.insert("map_keyframes_final".into(), m.n_keyframes().to_string());
        info.insert("map_points_fused".into(), m.n_replaced().to_string());
        if let Some(p50) = self.local_median() {
            info.insert("local_map_points_p50".into(), p50.to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_skips_frames_without_local_map() {
        let mut s = MapSize::default();
        assert_eq!(s.local_median(), None);
        for n in [0, 300, 100, 0, 200, 400] {
            s.record(n);
        }
        assert_eq!(s.local_median(), Some(200));
    }
}
