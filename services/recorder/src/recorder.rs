//! The recorder's main loop: receive ([`crate::receive`]), hand to the writer
//! ([`crate::sink`]), report counts in the service's stats.

use crate::channels::Channel;
use crate::receive::Ports;
use crate::sink::Sink;
use anyhow::Context;
use serde::{Deserialize, Serialize};
use sol_runtime::service::ServiceContext;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Items the writer thread may have queued: poses, keyframes, loss and latency rows are a
/// few hundred bytes each, so the queue holds seconds of them.
const QUEUE: usize = 512;

/// How many of those may be images (frames, depth maps, masks): at 30 Hz about half a second
/// of frames with their depth, ~20 MB of raw 640×480 data at most. A writer further behind
/// than that drops images (counted) instead of growing memory, and what is queued at shutdown
/// is written well within `run.shutdown_grace_ms`.
const QUEUE_IMAGES: usize = 32;

/// Longest wait for a frame before the other topics are drained: 10 ms, a third of a 30 Hz
/// frame period, so a pose or depth map (one-sample buffers in realtime) is taken before the
/// next one replaces it.
const RECEIVE_WAIT: Duration = Duration::from_millis(10);

/// How often the counts are copied into the stats (written every second by the runtime).
const STATS_EVERY: Duration = Duration::from_millis(500);

/// What a recorder instance leaves for the next one of the same run.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
struct RecorderState {
    run_id: String,
    instances: u32,
}

/// The file an instance writes: the configured one for the first instance of a run, then
/// `<stem>.<n>.mcap` for the n-th restart (a restarted recorder must not overwrite the
/// recording of the instance before it).
fn instance_path(path: &Path, instance: u32) -> PathBuf {
    if instance == 0 {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map_or_else(|| "run".to_string(), |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(|| "mcap".to_string(), |e| e.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}.{instance}.{ext}"))
}

/// A running recording.
pub struct Recorder {
    ports: Ports,
    sink: Sink,
    last_stats: Instant,
}

impl Recorder {
    /// Opens the file of `run.record` (`None` when the config names none) and subscribes.
    pub fn start(ctx: &mut ServiceContext) -> anyhow::Result<Option<Self>> {
        let Some(configured) = ctx.config.run.record.clone() else {
            return Ok(None);
        };
        let run_id = ctx.node.run_id().to_string();
        let instance = ctx
            .load_state::<RecorderState>()
            .ok()
            .flatten()
            .filter(|s| s.run_id == run_id)
            .map_or(0, |s| s.instances);
        ctx.save_state(&RecorderState {
            run_id,
            instances: instance + 1,
        })?;
        let path = instance_path(&configured, instance);
        if instance > 0 {
            tracing::warn!(file = %path.display(), "restarted recorder: recording into a new file");
        }
        let sink = Sink::start(&path, QUEUE, QUEUE_IMAGES)
            .with_context(|| format!("cannot record into {}", path.display()))?;
        let cfg = &ctx.config;
        let ports = Ports::open(
            &ctx.node,
            sol_runtime::options::data(cfg),
            sol_runtime::options::events(cfg),
        )?;
        ctx.stats
            .info
            .insert("file".into(), path.display().to_string());
        for c in Channel::ALL {
            ctx.stats.info.insert(
                format!("channel.{}", c.key()),
                format!("{} {} <- {}", c.topic(), c.schema_name(), c.source()),
            );
        }
        tracing::info!(file = %path.display(), "recording");
        Ok(Some(Self {
            ports,
            sink,
            last_stats: Instant::now(),
        }))
    }

    /// One turn: receive for at most [`RECEIVE_WAIT`], hand everything to the writer.
    pub fn step(&mut self, ctx: &mut ServiceContext) -> anyhow::Result<()> {
        self.ports.drain(&self.sink, RECEIVE_WAIT)?;
        if let Some(seq) = self.ports.newest_frame_seq() {
            ctx.set_last_seq(seq);
        }
        if self.last_stats.elapsed() >= STATS_EVERY {
            self.last_stats = Instant::now();
            self.update_stats(ctx);
        }
        Ok(())
    }

    /// Takes what is still queued, finishes the file and reports the final counts.
    pub fn finish(mut self, ctx: &mut ServiceContext) -> anyhow::Result<()> {
        self.ports.drain(&self.sink, Duration::ZERO)?;
        let finished = self.sink.finish();
        self.update_stats(ctx);
        finished?;
        let c = self.sink.counts();
        tracing::info!(
            frames = c.recorded(Channel::Image),
            poses = c.recorded(Channel::Pose),
            dropped = Channel::ALL.iter().map(|&ch| c.dropped(ch)).sum::<u64>(),
            "recording finished"
        );
        Ok(())
    }

    fn update_stats(&self, ctx: &mut ServiceContext) {
        let counts = self.sink.counts();
        let st = &mut ctx.stats.counters;
        for c in Channel::ALL {
            st.insert(format!("received_{}", c.key()), self.ports.received(c));
            st.insert(format!("recorded_{}", c.key()), counts.recorded(c));
            st.insert(format!("dropped_{}", c.key()), counts.dropped(c));
        }
        st.insert("untracked_pose".into(), self.ports.untracked());
        st.insert(
            "repeated_calibration".into(),
            self.ports.calibration_repeats(),
        );
        st.insert(
            "encode_errors".into(),
            counts
                .encode_errors
                .load(std::sync::atomic::Ordering::Relaxed),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restarted_instance_writes_a_file_of_its_own() {
        let p = Path::new("out/run.mcap");
        assert_eq!(instance_path(p, 0), PathBuf::from("out/run.mcap"));
        assert_eq!(instance_path(p, 2), PathBuf::from("out/run.2.mcap"));
        assert_eq!(
            instance_path(Path::new("rec"), 1),
            PathBuf::from("rec.1.mcap")
        );
    }
}
