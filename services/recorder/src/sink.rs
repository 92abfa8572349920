//! The writer thread: owns the MCAP file, encodes what the receive loop hands it (JPEG,
//! base64 JSON) and writes it. The receive loop never waits for it: a full queue drops the
//! item and counts it ([`Sink::push`]). Images (frames, depth, labels) may fill only part of
//! the queue, so a writer busy encoding frames still takes every pose, keyframe and loss row.
//! Buffers travel back for reuse, so a steady run allocates nothing per frame.

use crate::channels::{self, Channel, COUNT};
use crate::json::{self, RawShape};
use serde::Serialize;
use sol_messages::{
    CameraInfo, DepthHeader, FrameHeader, KeyframeHeader, LabelKind, LabelsHeader, LossReport,
    PixelFormat, PoseMsg, TrackingState,
};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

/// nice of the writer thread.
const WRITER_NICE: i32 = 19;

/// JPEG quality of the recorded frames.
const JPEG_QUALITY: u8 = 85;

/// Errors of the recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("cannot write recording {path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The MCAP writer failed.
    #[error("MCAP error in {path}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The writer's error.
        source: mcap::McapError,
    },
    /// The writer thread panicked or could not start.
    #[error("recorder writer thread: {0}")]
    Thread(String),
}

/// Foxglove encoding of the depth channels: 16-bit millimetres, as ROS' `16UC1` depth images
/// (and 7-Scenes' depth PNGs) are. Half the bytes of `32FC1` metres: depth was 82 % of a recorded
/// 7-Scenes run (333 of 406 MB, 1.64 MB of base64 JSON per 640 × 480 map); 1 mm steps up to
/// 65.535 m, 0 = no depth.
pub const DEPTH_ENCODING: &str = "16UC1";

/// Depth in metres → `u16` little-endian millimetres appended to `out` (cleared first):
/// rounded, values ≥ 65.535 m saturate at 65535, NaN and values ≤ 0 become 0 (no depth).
pub fn depth_to_mm_bytes(depth: &[f32], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(depth.len() * 2);
    for &d in depth {
        // `as` saturates (and maps NaN to 0): exactly the clamp wanted.
        let mm = if d > 0.0 {
            (d * 1000.0).round() as u16
        } else {
            0
        };
        out.extend_from_slice(&mm.to_le_bytes());
    }
}

/// One item for the writer thread; byte buffers come from [`Sink::buffer`].
#[derive(Debug)]
pub enum Item {
    /// A frame, pixels packed (`stride = width × channels`).
    Frame(FrameHeader, Vec<u8>),
    /// A depth map on `channel`, millimetres as `u16` little-endian bytes
    /// ([`depth_to_mm_bytes`]).
    Depth(Channel, DepthHeader, Vec<u8>),
    /// A label image.
    Labels(LabelsHeader, Vec<u8>),
    /// A pose; `log_ns` is its frame's dataset time.
    Pose(PoseMsg),
    /// A keyframe event.
    Keyframe(KeyframeHeader),
    /// A loss row at `log_ns` (the dataset time of the newest frame when it came).
    Loss(LossReport, u64),
    /// A latency row.
    Latency(LatencyRow),
    /// The camera's calibration at `log_ns` (the dataset time of the frame it came with).
    Calibration(Box<CameraInfo>, u64),
}

impl Item {
    /// The channel the item is written to.
    pub fn channel(&self) -> Channel {
        match self {
            Item::Frame(..) => Channel::Image,
            Item::Depth(c, ..) => *c,
            Item::Labels(..) => Channel::Labels,
            Item::Pose(..) => Channel::Pose,
            Item::Keyframe(..) => Channel::Keyframes,
            Item::Loss(..) => Channel::Loss,
            Item::Latency(..) => Channel::Latency,
            Item::Calibration(..) => Channel::Calibration,
        }
    }

    /// Whether the item is an image (a large buffer, slow to encode).
    pub fn is_image(&self) -> bool {
        matches!(self, Item::Frame(..) | Item::Depth(..) | Item::Labels(..))
    }

    fn into_buffer(self) -> Option<Vec<u8>> {
        match self {
            Item::Frame(_, b) | Item::Depth(_, _, b) | Item::Labels(_, b) => Some(b),
            _ => None,
        }
    }
}

/// `sol.Latency` of one pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyRow {
    /// The frame's dataset time.
    pub timestamp: json::Time,
    /// The frame.
    pub frame_seq: u64,
    /// Tracking state of the pose.
    pub state: &'static str,
    /// Camera publish → pose publish, ms.
    pub frame_to_pose_ms: Option<f64>,
    /// Camera publish → depth publish of the same frame, ms.
    pub frame_to_depth_ms: Option<f64>,
}

/// Per-channel counts, shared by the receive loop and the writer thread.
#[derive(Debug, Default)]
pub struct Counts {
    /// Messages written, per channel.
    pub recorded: [AtomicU64; COUNT],
    /// Items dropped because the writer's queue was full, per channel.
    pub dropped: [AtomicU64; COUNT],
    /// Items the writer could not encode (e.g. a frame whose size does not match its payload).
    pub encode_errors: AtomicU64,
    /// Images handed to the writer and not written yet.
    images_queued: AtomicUsize,
}

impl Counts {
    /// Messages written on `c`.
    pub fn recorded(&self, c: Channel) -> u64 {
        self.recorded[c.index()].load(Ordering::Relaxed)
    }

    /// Items dropped on `c`.
    pub fn dropped(&self, c: Channel) -> u64 {
        self.dropped[c.index()].load(Ordering::Relaxed)
    }
}

/// The receive loop's handle on the writer thread.
pub struct Sink {
    tx: Option<SyncSender<Item>>,
    image_capacity: usize,
    free: Receiver<Vec<u8>>,
    counts: Arc<Counts>,
    thread: Option<JoinHandle<Result<(), RecordError>>>,
}

impl Sink {
    /// Creates `path` (and its folder), writes the schemas and channels and starts the writer
    /// thread with a queue of `capacity` items, at most `image_capacity` of them images.
    pub fn start(path: &Path, capacity: usize, image_capacity: usize) -> Result<Self, RecordError> {
        let file_err = |e: std::io::Error| RecordError::File {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(file_err)?;
        }
        let file = File::create(path).map_err(file_err)?;
        let mcap_err = |source| RecordError::Mcap {
            path: path.to_path_buf(),
            source,
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library("sol-recorder")
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let mut ids = [0u16; COUNT];
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        for c in Channel::ALL {
            let schema = match schemas.get(c.schema_name()) {
                Some(&id) => id,
                None => {
                    let id = writer
                        .add_schema(
                            c.schema_name(),
                            channels::SCHEMA_ENCODING,
                            c.schema().as_bytes(),
                        )
                        .map_err(mcap_err)?;
                    schemas.insert(c.schema_name(), id);
                    id
                }
            };
            ids[c.index()] = writer
                .add_channel(
                    schema,
                    c.topic(),
                    channels::MESSAGE_ENCODING,
                    &BTreeMap::new(),
                )
                .map_err(mcap_err)?;
        }
        let (tx, rx) = mpsc::sync_channel::<Item>(capacity.max(1));
        let image_capacity = image_capacity.clamp(1, capacity.max(1));
        let (free_tx, free) = mpsc::sync_channel::<Vec<u8>>(image_capacity + 4);
        let counts = Arc::new(Counts::default());
        let mut w = Writer {
            path: path.to_path_buf(),
            mcap: writer,
            ids,
            seq: [0; COUNT],
            counts: counts.clone(),
            free: free_tx,
            body: Vec::new(),
            jpeg: Vec::new(),
        };
        let thread = std::thread::Builder::new()
            .name("sol-record".into())
            .spawn(move || w.run(rx))
            .map_err(|e| RecordError::Thread(e.to_string()))?;
        Ok(Self {
            tx: Some(tx),
            image_capacity,
            free,
            counts,
            thread: Some(thread),
        })
    }

    /// An empty byte buffer, reused from an item already written when there is one.
    pub fn buffer(&self) -> Vec<u8> {
        let mut b = self.free.try_recv().unwrap_or_default();
        b.clear();
        b
    }

    /// Hands `item` to the writer without waiting; false (counted as a drop on its channel)
    /// when the queue, or for an image its image share, is full, or the writer has stopped.
    pub fn push(&self, item: Item) -> bool {
        let c = item.channel();
        let image = item.is_image();
        let drop = |counts: &Counts| {
            if image {
                counts.images_queued.fetch_sub(1, Ordering::Relaxed);
            }
            counts.dropped[c.index()].fetch_add(1, Ordering::Relaxed);
            false
        };
        if image && self.counts.images_queued.fetch_add(1, Ordering::Relaxed) >= self.image_capacity
        {
            return drop(&self.counts);
        }
        let Some(tx) = &self.tx else {
            return drop(&self.counts);
        };
        match tx.try_send(item) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => drop(&self.counts),
        }
    }

    /// The shared counts.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// Lets the writer write what is queued, finish the file (summary, index) and stop.
    pub fn finish(&mut self) -> Result<(), RecordError> {
        self.tx = None;
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| RecordError::Thread("panicked".into()))?,
            None => Ok(()),
        }
    }
}

impl Drop for Sink {
    fn drop(&mut self) {
        if let Err(e) = self.finish() {
            tracing::warn!(error = %e, "recording not finished");
        }
    }
}

/// The writer thread's state.
struct Writer {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    ids: [u16; COUNT],
    seq: [u32; COUNT],
    counts: Arc<Counts>,
    free: SyncSender<Vec<u8>>,
    /// The message body being built (reused).
    body: Vec<u8>,
    /// The JPEG of the frame being written (reused).
    jpeg: Vec<u8>,
}

impl Writer {
    fn run(&mut self, rx: Receiver<Item>) -> Result<(), RecordError> {
        // The encoding is nearly all of the recorder's CPU: the lowest class for it, whatever
        // the receive loop runs at (raising one's own nice needs no privilege).
        if let Err(e) = sol_runtime::sched::set_thread_nice(WRITER_NICE) {
            tracing::warn!(error = %e, "recorder writer keeps the process's nice");
        }
        let mut result = Ok(());
        while let Ok(item) = rx.recv() {
            if result.is_err() {
                // The file is broken: count what cannot be written any more.
                self.counts.dropped[item.channel().index()].fetch_add(1, Ordering::Relaxed);
                self.recycle(item);
                continue;
            }
            result = self.write(item);
            if let Err(e) = &result {
                tracing::error!(error = %e, "recording stopped");
            }
        }
        result?;
        self.mcap.finish().map_err(|source| RecordError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        Ok(())
    }

    fn write(&mut self, item: Item) -> Result<(), RecordError> {
        let c = item.channel();
        let log_ns = match self.encode(&item) {
            Ok(ns) => ns,
            Err(why) => {
                self.counts.encode_errors.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(channel = c.key(), why, "not recorded");
                self.recycle(item);
                return Ok(());
            }
        };
        self.recycle(item);
        let i = c.index();
        let header = mcap::records::MessageHeader {
            channel_id: self.ids[i],
            sequence: self.seq[i],
            log_time: log_ns,
            publish_time: log_ns,
        };
        self.seq[i] = self.seq[i].wrapping_add(1);
        self.mcap
            .write_to_known_channel(&header, &self.body)
            .map_err(|source| RecordError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        self.counts.recorded[i].fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    fn recycle(&self, item: Item) {
        if item.is_image() {
            self.counts.images_queued.fetch_sub(1, Ordering::Relaxed);
        }
        if let Some(b) = item.into_buffer() {
            let _ = self.free.try_send(b);
        }
    }

    /// Builds the item's JSON body into `self.body`; returns its log time (ns).
    fn encode(&mut self, item: &Item) -> Result<u64, String> {
        let body = &mut self.body;
        match item {
            Item::Frame(h, pixels) => {
                let ns = json::seconds_to_ns(h.dataset_time_s);
                let color = match h.format {
                    PixelFormat::Gray8 => image::ExtendedColorType::L8,
                    PixelFormat::Rgb8 => image::ExtendedColorType::Rgb8,
                };
                let want = h.width as usize * h.height as usize * h.format.channels();
                if pixels.len() != want || want == 0 {
                    return Err(format!(
                        "{} bytes for {}x{}",
                        pixels.len(),
                        h.width,
                        h.height
                    ));
                }
                self.jpeg.clear();
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut self.jpeg, JPEG_QUALITY)
                    .encode(pixels, h.width, h.height, color)
                    .map_err(|e| e.to_string())?;
                json::compressed_image(body, ns, "camera", "jpeg", &self.jpeg);
                Ok(ns)
            }
            Item::Depth(_, h, bytes) => {
                let ns = json::seconds_to_ns(h.dataset_time_s);
                let shape = RawShape {
                    width: h.width,
                    height: h.height,
                    encoding: DEPTH_ENCODING,
                    step: h.width * 2,
                };
                json::raw_image(body, ns, "camera", shape, bytes);
                Ok(ns)
            }
            Item::Labels(h, bytes) => {
                let ns = json::seconds_to_ns(h.dataset_time_s);
                let shape = RawShape {
                    width: h.width,
                    height: h.height,
                    encoding: "mono8",
                    step: h.width,
                };
                json::raw_image(body, ns, "camera", shape, bytes);
                Ok(ns)
            }
            Item::Pose(p) => {
                let ns = json::seconds_to_ns(p.dataset_time_s);
                let pose = json::PoseInFrame::from_3x4(ns, "world", &p.camera_to_world)
                    .map_err(|e| e.to_string())?;
                json::to_buffer(body, &pose).map_err(|e| e.to_string())?;
                Ok(ns)
            }
            Item::Keyframe(k) => {
                let ns = json::seconds_to_ns(k.keyframe_time_s);
                let t = &k.t_kf_from_neighbour;
                let row = KeyframeRow {
                    timestamp: json::Time::from_ns(ns),
                    keyframe_seq: k.keyframe_seq,
                    neighbour_seq: k.neighbour_seq,
                    matches: k.n_matches,
                    state: state_name(k.state),
                    inliers: k.inliers,
                    reproj_rmse_px: k.reproj_rmse_px,
                    baseline_m: (t[3] * t[3] + t[7] * t[7] + t[11] * t[11]).sqrt(),
                };
                json::to_buffer(body, &row).map_err(|e| e.to_string())?;
                Ok(ns)
            }
            Item::Loss(l, ns) => {
                let row = LossRow {
                    timestamp: json::Time::from_ns(*ns),
                    step: l.step,
                    keyframe_seq: l.keyframe_seq,
                    total: l.loss.total,
                    photometric: l.loss.photometric,
                    smoothness: l.loss.smoothness,
                    geometric: l.loss.geometric,
                    depth: l.loss.depth,
                    lr: l.lr,
                    step_ms: l.step_ms,
                    guard: l.guard,
                    holdout: l.holdout,
                    val_candidate: json::finite(l.val_candidate),
                    val_accepted: json::finite(l.val_accepted),
                    val_frozen: json::finite(l.val_frozen),
                    evidence: l.evidence,
                    scored: l.scored,
                    held_out: l.held_out,
                    expired: l.expired,
                    stale: l.stale,
                };
                json::to_buffer(body, &row).map_err(|e| e.to_string())?;
                Ok(*ns)
            }
            Item::Latency(row) => {
                json::to_buffer(body, row).map_err(|e| e.to_string())?;
                Ok(row.timestamp.sec * 1_000_000_000 + u64::from(row.timestamp.nsec))
            }
            Item::Calibration(info, ns) => {
                let cal = json::CameraCalibration::of(*ns, "camera", info);
                json::to_buffer(body, &cal).map_err(|e| e.to_string())?;
                Ok(*ns)
            }
        }
    }
}

/// Prepares a label image for viewing: a dynamic mask's 1s become 255 (class ids stay).
pub fn label_pixels_for_viewing(kind: LabelKind, bytes: &mut [u8]) {
    if kind == LabelKind::DynamicMask {
        for b in bytes.iter_mut() {
            *b = if *b != 0 { 255 } else { 0 };
        }
    }
}

/// The name of a tracking state in the JSON channels.
pub fn state_name(s: TrackingState) -> &'static str {
    match s {
        TrackingState::NotInitialised => "not_initialised",
        TrackingState::Ok => "ok",
        TrackingState::RecentlyLost => "recently_lost",
        TrackingState::Lost => "lost",
        TrackingState::Recovering => "recovering",
    }
}

/// `sol.Keyframe`.
#[derive(Serialize)]
struct KeyframeRow {
    timestamp: json::Time,
    keyframe_seq: u64,
    neighbour_seq: u64,
    matches: u32,
    state: &'static str,
    inliers: u32,
    reproj_rmse_px: f32,
    baseline_m: f64,
}

/// `sol.Loss`.
#[derive(Serialize)]
struct LossRow {
    timestamp: json::Time,
    step: u64,
    keyframe_seq: u64,
    total: f64,
    photometric: f64,
    smoothness: f64,
    geometric: f64,
    depth: f64,
    lr: f64,
    step_ms: f64,
    guard: u32,
    holdout: u32,
    val_candidate: Option<f64>,
    val_accepted: Option<f64>,
    val_frozen: Option<f64>,
    evidence: u32,
    scored: u32,
    held_out: u32,
    expired: u32,
    stale: u32,
}

#[cfg(test)]
mod depth_mm_tests {
    use super::depth_to_mm_bytes;

    #[test]
    fn depth_is_rounded_millimetres_and_no_depth_is_zero() {
        let mut out = vec![9u8; 3];
        depth_to_mm_bytes(
            &[1.2344, 0.0, -1.0, f32::NAN, 70.0, 0.0005, 65.535],
            &mut out,
        );
        let mm: Vec<u16> = out
            .chunks_exact(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
            .collect();
        assert_eq!(mm, vec![1234, 0, 0, 0, 65535, 1, 65535]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field a `sol.Loss` message carries is declared in its schema (and the other way
    /// round), so a viewer can plot the guard's running counts, not only the losses.
    #[test]
    fn the_loss_rows_fields_are_exactly_its_schemas_properties() {
        let row = LossRow {
            timestamp: json::Time::from_ns(1),
            step: 1,
            keyframe_seq: 2,
            total: 0.1,
            photometric: 0.1,
            smoothness: 0.0,
            geometric: 0.0,
            depth: 0.0,
            lr: 1e-4,
            step_ms: 300.0,
            guard: 2,
            holdout: 3,
            val_candidate: Some(0.2),
            val_accepted: None,
            val_frozen: Some(0.3),
            evidence: 4,
            scored: 5,
            held_out: 6,
            expired: 7,
            stale: 8,
        };
        let v = serde_json::to_value(&row).unwrap();
        let schema: serde_json::Value = serde_json::from_str(Channel::Loss.schema()).unwrap();
        let mut fields: Vec<&String> = v.as_object().unwrap().keys().collect();
        let mut props: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
        fields.sort();
        props.sort();
        assert_eq!(fields, props);
        assert_eq!(v["scored"], 5);
        assert_eq!(v["evidence"], 4);
    }

    /// A writer that cannot keep up with images still takes every pose: images fill only
    /// their share of the queue; everything is counted, and the file is a valid MCAP.
    #[test]
    fn images_fill_only_their_share_and_every_item_is_counted() {
        let dir = std::env::temp_dir().join(format!("sol-sink-{}", std::process::id()));
        let path = dir.join("t.mcap");
        let mut sink = Sink::start(&path, 64, 2).unwrap();
        let h = FrameHeader {
            width: 16,
            height: 8,
            stride: 16,
            format: PixelFormat::Gray8,
            dataset_time_s: 1.0,
            ..Default::default()
        };
        let mut pushed_frames = 0;
        for _ in 0..20 {
            let mut b = sink.buffer();
            b.resize(16 * 8, 7);
            pushed_frames += u64::from(sink.push(Item::Frame(h, b)));
        }
        let pose = PoseMsg {
            state: TrackingState::Ok,
            dataset_time_s: 1.0,
            ..Default::default()
        };
        for _ in 0..20 {
            assert!(sink.push(Item::Pose(pose)), "a pose was refused");
        }
        sink.finish().unwrap();
        let c = sink.counts();
        assert_eq!(c.recorded(Channel::Image), pushed_frames);
        assert_eq!(c.recorded(Channel::Image) + c.dropped(Channel::Image), 20);
        assert_eq!(
            (c.recorded(Channel::Pose), c.dropped(Channel::Pose)),
            (20, 0)
        );
        let bytes = std::fs::read(&path).unwrap();
        let n = mcap::MessageStream::new(&bytes).unwrap().count() as u64;
        assert_eq!(n, pushed_frames + 20);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
