//! The SLAM map on disk: saved every few keyframes by a writer thread (atomic rename, so a
//! kill mid-write leaves the previous file), reloaded by a restarted instance of the same run
//! (the supervisor clears `<out>/state` when a run starts).

use anyhow::Context;
use sol_runtime::service::ServiceStats;
use sol_slam::map::Map;
use sol_slam::Tracker;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::Instant;

/// Where the map of the run in `out_dir` is kept.
pub fn map_path(out_dir: &Path) -> PathBuf {
    out_dir.join("state").join("slam-map.bin")
}

/// The map a previous instance of this run saved, if there is a usable one. A damaged file is
/// reported (log and `map_restore_failed` in the stats) and ignored: the SLAM then starts a
/// new map as it would without one.
pub fn load(out_dir: &Path, stats: &mut ServiceStats) -> Option<Map> {
    let path = map_path(out_dir);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
        Err(e) => {
            tracing::warn!(path = %path.display(), error = %e, "cannot read the saved map");
            stats.add("map_restore_failed", 1);
            return None;
        }
    };
    match Map::decode(&bytes) {
        Ok(m) => Some(m),
        Err(e) => {
            tracing::warn!(path = %path.display(), error = %e, "saved map unusable; starting a new map");
            stats.add("map_restore_failed", 1);
            None
        }
    }
}

/// A written (or failed) map file, and the buffer to reuse.
type Written = (Vec<u8>, Result<(), String>);

/// Encodes the map every `every` keyframes on the tracking thread (under the map lock) and
/// hands the bytes to a writer thread; never waits for the disk. Buffers are reused. Encoding
/// costs about 0.6 ms per MB (a keyframe is ~0.14 MB with its points), so a big map is saved
/// less often: at least every tenth of its keyframe count, which keeps the total cost of a
/// long run proportional to n log n instead of n².
pub struct MapSaver {
    every: u32,
    since: u32,
    /// Live keyframes at the last save.
    saved_keyframes: usize,
    /// The tracker's new-map count at the last save: a map started since then is saved at its
    /// first keyframe, so a restart never restores the map that was dropped before it.
    saved_epoch: u64,
    to_writer: Option<SyncSender<Vec<u8>>>,
    from_writer: Receiver<Written>,
    spare: Vec<u8>,
    writer: Option<JoinHandle<()>>,
}

impl MapSaver {
    /// A saver for the run in `out_dir`; `None` when `every` is 0 (saving off).
    pub fn start(out_dir: &Path, every: u32) -> anyhow::Result<Option<Self>> {
        if every == 0 {
            return Ok(None);
        }
        let path = map_path(out_dir);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let (to_writer, jobs) = mpsc::sync_channel::<Vec<u8>>(1);
        let (done, from_writer) = mpsc::channel::<Written>();
        let writer = std::thread::Builder::new()
            .name("sol-slam-map-writer".into())
            .spawn(move || {
                for bytes in jobs {
                    let r = write_atomic(&path, &bytes).map_err(|e| format!("{e:#}"));
                    if done.send((bytes, r)).is_err() {
                        return;
                    }
                }
            })
            .context("starting the map writer thread")?;
        Ok(Some(Self {
            every,
            since: 0,
            saved_keyframes: 0,
            saved_epoch: 0,
            to_writer: Some(to_writer),
            from_writer,
            spare: Vec::new(),
            writer: Some(writer),
        }))
    }

    /// Call after each keyframe: every `every`-th one, the map is encoded and queued for
    /// writing (skipped, and counted, while the previous file is still being written).
    pub fn on_keyframe(
        &mut self,
        tracker: &Tracker,
        stats: &mut ServiceStats,
    ) -> anyhow::Result<()> {
        self.collect(stats);
        self.since += 1;
        let due = (self.every as usize).max(self.saved_keyframes / 10);
        let epoch = tracker.counters().new_maps;
        if (self.since as usize) < due && epoch == self.saved_epoch {
            return Ok(());
        }
        let Some(tx) = self.to_writer.as_ref() else {
            return Ok(());
        };
        let t0 = Instant::now();
        let mut buf = std::mem::take(&mut self.spare);
        buf.clear();
        let keyframes = tracker.encode_map(&mut buf)?;
        let encode_us = t0.elapsed().as_micros() as u64;
        stats.add("map_encode_us_total", encode_us);
        match tx.try_send(buf) {
            Ok(()) => {
                self.since = 0;
                self.saved_keyframes = keyframes;
                self.saved_epoch = epoch;
                stats.add("map_saves", 1);
            }
            Err(TrySendError::Full(buf)) => {
                self.spare = buf;
                stats.add("map_saves_skipped", 1);
            }
            Err(TrySendError::Disconnected(_)) => {
                anyhow::bail!("the map writer thread stopped");
            }
        }
        Ok(())
    }

    /// Takes back written buffers; a failed write is logged and counted.
    fn collect(&mut self, stats: &mut ServiceStats) {
        while let Ok((buf, r)) = self.from_writer.try_recv() {
            if let Err(e) = r {
                tracing::warn!(error = %e, "saving the map failed");
                stats.add("map_save_failed", 1);
            }
            if buf.capacity() > self.spare.capacity() {
                self.spare = buf;
            }
        }
    }

    /// Writes whatever is queued and stops the writer thread.
    pub fn finish(mut self, stats: &mut ServiceStats) {
        self.to_writer = None;
        if let Some(h) = self.writer.take() {
            if h.join().is_err() {
                tracing::warn!("the map writer thread panicked");
            }
        }
        self.collect(stats);
    }
}

/// `bytes` to `path` through a temporary file and a rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = path.with_extension("bin.tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}
