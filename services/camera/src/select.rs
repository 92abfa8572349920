//! Which dataset frames the camera publishes: every `run.frame_stride`-th one from
//! `run.frame_stride_offset`, minus the
//! seeded random drops of `run.drop_fraction`, up to `run.max_frames` published frames.

use sol_config::run::RunConfig;

/// The next frame to publish, found by walking the stride grid from some position.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NextFrame {
    /// Dataset index of the frame, `None` when no further frame is published.
    pub index: Option<u64>,
    /// Grid frames passed over because the random drops dropped them.
    pub dropped: u64,
}

/// The first frame at or after dataset index `from` (of `frames`) that `run` publishes.
pub fn next_frame(run: &RunConfig, from: u64, frames: u64) -> NextFrame {
    let stride = run.frame_stride.max(1);
    let mut dropped = 0;
    let mut i = run.stride_grid_from(from);
    while i < frames {
        if run.publishes(i) {
            return NextFrame {
                index: Some(i),
                dropped,
            };
        }
        dropped += 1;
        i = i.saturating_add(stride);
    }
    NextFrame {
        index: None,
        dropped,
    }
}

/// Whether `published` frames already reach `run.max_frames` (0 = no limit).
pub fn limit_reached(run: &RunConfig, published: u64) -> bool {
    run.max_frames > 0 && published >= run.max_frames
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walk(run: &RunConfig, frames: u64) -> (Vec<u64>, u64) {
        let (mut out, mut dropped, mut from) = (Vec::new(), 0, 0);
        while let NextFrame {
            index: Some(i),
            dropped: d,
        } = next_frame(run, from, frames)
        {
            out.push(i);
            dropped += d;
            from = i + 1;
        }
        (out, dropped + next_frame(run, from, frames).dropped)
    }

    #[test]
    fn stride_grid_and_resume_between_grid_points() {
        let run = RunConfig {
            frame_stride: 4,
            ..Default::default()
        };
        assert_eq!(walk(&run, 10), (vec![0, 4, 8], 0));
        // A camera resumed after frame 4 continues on the grid, not at 5.
        assert_eq!(next_frame(&run, 5, 10).index, Some(8));
        assert_eq!(next_frame(&run, 9, 10).index, None);
        assert!(!limit_reached(&run, 1000));
        let run = RunConfig {
            max_frames: 2,
            ..run
        };
        assert!(limit_reached(&run, 2) && !limit_reached(&run, 1));
    }

    #[test]
    fn stride_offset_shifts_the_grid_and_resume_stays_on_it() {
        let run = RunConfig {
            frame_stride: 4,
            frame_stride_offset: 3,
            ..Default::default()
        };
        assert_eq!(walk(&run, 16), (vec![3, 7, 11, 15], 0));
        assert_eq!(next_frame(&run, 0, 16).index, Some(3));
        // A camera resumed after frame 7 continues at 11, not at 8.
        assert_eq!(next_frame(&run, 8, 16).index, Some(11));
        assert_eq!(next_frame(&run, 16, 16).index, None);
        assert!(!run.publishes(4) && run.publishes(7) && !run.publishes(0));
    }

    #[test]
    fn drops_stay_on_the_grid_and_are_counted() {
        let run = RunConfig {
            frame_stride: 2,
            drop_fraction: 0.3,
            drop_seed: 5,
            ..Default::default()
        };
        let (got, dropped) = walk(&run, 1000);
        assert!(got.iter().all(|i| i % 2 == 0));
        assert_eq!(got.len() as u64 + dropped, 500);
        assert!((100..200).contains(&dropped), "{dropped}");
    }
}
