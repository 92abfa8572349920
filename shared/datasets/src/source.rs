//! The [`FrameSource`] trait and the index-backed source every dataset layout produces.

use crate::calib::CalibrationOrigin;
use crate::decode::Decoder;
use crate::error::DatasetError;
use crate::frame::{Frame, OutputFormat};
use crate::npy::NpzReader;
use crate::trajectory::{Trajectory, TrajectoryFormat};
use serde::Serialize;
use sol_geometry::PinholeCamera;
use std::path::PathBuf;

/// A stream of camera frames with stable sequence numbers (kornia-style reader).
///
/// `read_next` fills a caller-owned [`Frame`] so buffers are reused; `next_frame` is the
/// allocating convenience. A per-frame error ([`DatasetError::is_frame_error`]) means that one
/// frame was skipped: the source has already advanced, so calling again yields the next frame.
pub trait FrameSource: Send {
    /// What the source is: layout, calibration, rate, ground truth.
    fn info(&self) -> &SourceInfo;

    /// Sequence number of the frame the next read returns (== number of frames at the end).
    fn position(&self) -> u64;

    /// Moves to frame `seq` (0-based), e.g. to resume after a restart.
    fn seek(&mut self, seq: u64) -> Result<(), DatasetError>;

    /// Reads the next frame into `frame`; `Ok(false)` at the end of the sequence.
    fn read_next(&mut self, frame: &mut Frame) -> Result<bool, DatasetError>;

    /// Reads the next frame into a new [`Frame`]; `Ok(None)` at the end of the sequence.
    fn next_frame(&mut self) -> Result<Option<Frame>, DatasetError> {
        let mut f = Frame::default();
        Ok(self.read_next(&mut f)?.then_some(f))
    }
}

/// Dataset layouts sol understands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DatasetKind {
    /// TUM RGB-D folder (`rgb.txt`, `depth.txt`, `associations.txt`, `groundtruth.txt`).
    Tum,
    /// KITTI odometry sequence (`sequences/NN/image_0|image_2`, `calib.txt`, `times.txt`).
    KittiOdometry,
    /// KITTI raw drive (`image_02/data`, `cam.txt`, projected LiDAR depth `.npz`).
    KittiRaw,
    /// A plain folder of PNG/JPEG images played at a fixed rate.
    ImageFolder,
    /// ASL / EuRoC MAV folder, left camera (`mav0/cam0/data.csv`, `sensor.yaml`).
    Euroc,
    /// Raw frames on a pipe ([`crate::pipe`]): a live stream, no dataset folder.
    Pipe,
    /// A V4L2 camera (`crate::v4l2`): a live stream, no dataset folder.
    V4l2,
}

/// Description of an opened dataset (what the run report records).
#[derive(Debug, Clone, Serialize)]
pub struct SourceInfo {
    /// Layout.
    pub kind: DatasetKind,
    /// The folder that was opened.
    pub root: PathBuf,
    /// Number of frames.
    pub frames: u64,
    /// Intrinsics of the delivered images, if known.
    pub camera: Option<PinholeCamera>,
    /// Where `camera` came from.
    pub calibration: CalibrationOrigin,
    /// Depth PNG value per metre used for dataset depth.
    pub depth_factor: f64,
    /// Nominal frame rate (Hz).
    pub rate_hz: f64,
    /// True when frames carry the dataset's depth.
    pub depth: bool,
    /// Ground-truth trajectory file and its format, if the dataset has one.
    pub ground_truth: Option<(PathBuf, TrajectoryFormat)>,
    /// For KITTI: the per-frame timestamps that go with the ground-truth poses.
    #[serde(skip)]
    pub(crate) gt_times: Option<Vec<f64>>,
}

impl SourceInfo {
    /// Loads the dataset's ground-truth trajectory (`Ok(None)` if it has none).
    /// KITTI poses get the sequence's timestamps.
    pub fn load_ground_truth(&self) -> Result<Option<Trajectory>, DatasetError> {
        let Some((path, fmt)) = &self.ground_truth else {
            return Ok(None);
        };
        match fmt {
            TrajectoryFormat::Tum => crate::trajectory::load_tum(path).map(Some),
            TrajectoryFormat::Kitti => {
                crate::trajectory::load_kitti(path, self.gt_times.as_deref()).map(Some)
            }
            TrajectoryFormat::Euroc => crate::trajectory::load_euroc(path).map(Some),
        }
    }
}

/// Where one frame's dataset depth lives.
#[derive(Debug, Clone, PartialEq)]
pub enum DepthRef {
    /// 16-bit PNG, value / depth_factor = metres.
    Png(PathBuf),
    /// `.npz` archive with a float array `key` in metres.
    Npz {
        /// Archive path.
        path: PathBuf,
        /// Array name inside the archive.
        key: String,
    },
}

/// One entry of a dataset's frame index.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameEntry {
    /// Timestamp in seconds.
    pub timestamp: f64,
    /// Image file.
    pub image: PathBuf,
    /// Dataset depth, when the dataset has it for this frame.
    pub depth: Option<DepthRef>,
}

/// Options for [`crate::open_dataset`].
#[derive(Debug, Clone)]
pub struct OpenOptions {
    /// Pixel format to deliver.
    pub format: OutputFormat,
    /// Load the dataset's depth into [`Frame::depth`] (RGB-D mode); an error if it has none.
    pub depth: bool,
    /// Intrinsics from the run config, used only when the dataset has no calibration file.
    pub config_camera: Option<PinholeCamera>,
    /// Depth factor when the dataset does not say (TUM default 5000).
    pub depth_factor: f64,
    /// Frame rate for image folders without `camera.toml` `rate_hz`.
    pub rate_hz: f64,
    /// KITTI odometry: read the colour camera `image_2` (P2) instead of `image_0` (P0).
    pub kitti_color: bool,
    /// TUM: maximal rgb/depth timestamp difference when associating without `associations.txt`.
    pub max_time_diff: f64,
}

impl Default for OpenOptions {
    fn default() -> Self {
        Self {
            format: OutputFormat::Native,
            depth: false,
            config_camera: None,
            depth_factor: crate::calib::TUM_DEPTH_FACTOR,
            rate_hz: 30.0,
            kitti_color: false,
            max_time_diff: 0.02,
        }
    }
}

/// A [`FrameSource`] over a list of [`FrameEntry`]; every dataset layout opens into one.
#[derive(Debug)]
pub struct IndexedSource {
    info: SourceInfo,
    entries: Vec<FrameEntry>,
    format: OutputFormat,
    pos: usize,
    decoder: Decoder,
    npz: NpzReader,
}

impl IndexedSource {
    /// Builds a source from an index; `info.frames` is set from `entries`.
    pub fn new(mut info: SourceInfo, entries: Vec<FrameEntry>, format: OutputFormat) -> Self {
        info.frames = entries.len() as u64;
        Self {
            info,
            entries,
            format,
            pos: 0,
            decoder: Decoder::default(),
            npz: NpzReader::default(),
        }
    }

    /// The frame index.
    pub fn entries(&self) -> &[FrameEntry] {
        &self.entries
    }

    fn load(&mut self, idx: usize, frame: &mut Frame) -> Result<(), DatasetError> {
        let entry = &self.entries[idx];
        let corrupt = |path: &PathBuf, reason: String| DatasetError::CorruptFrame {
            seq: idx as u64,
            path: path.clone(),
            reason,
        };
        let d = self
            .decoder
            .decode_image(&entry.image, self.format, &mut frame.pixels)
            .map_err(|r| corrupt(&entry.image, r))?;
        if let Some(cam) = &self.info.camera {
            if (cam.width, cam.height) != (d.width, d.height) {
                return Err(corrupt(
                    &entry.image,
                    format!(
                        "image is {}×{} but the calibration is for {}×{}",
                        d.width, d.height, cam.width, cam.height
                    ),
                ));
            }
        }
        frame.seq = idx as u64;
        frame.timestamp = entry.timestamp;
        frame.width = d.width;
        frame.height = d.height;
        frame.format = d.format;
        frame.image_path.clone_from(&entry.image);
        frame.depth.clear();
        if !self.info.depth {
            return Ok(());
        }
        let (dpath, dims) = match &entry.depth {
            None => return Ok(()),
            Some(DepthRef::Png(p)) => (
                p,
                self.decoder
                    .decode_depth_png(p, self.info.depth_factor, &mut frame.depth)
                    .map_err(|r| corrupt(p, r))?,
            ),
            Some(DepthRef::Npz { path, key }) => {
                let s = self
                    .npz
                    .read_f32(path, key, &mut frame.depth)
                    .map_err(|r| corrupt(path, r))?;
                (path, (s.cols as u32, s.rows as u32))
            }
        };
        if dims != (d.width, d.height) {
            frame.depth.clear();
            return Err(corrupt(
                dpath,
                format!(
                    "depth is {}×{} but the image is {}×{}",
                    dims.0, dims.1, d.width, d.height
                ),
            ));
        }
        for v in frame.depth.iter_mut() {
            if !v.is_finite() || *v < 0.0 {
                *v = 0.0;
            }
        }
        Ok(())
    }
}

impl FrameSource for IndexedSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn position(&self) -> u64 {
        self.pos as u64
    }

    fn seek(&mut self, seq: u64) -> Result<(), DatasetError> {
        if seq > self.entries.len() as u64 {
            return Err(DatasetError::SeekOutOfRange {
                seq,
                len: self.entries.len() as u64,
            });
        }
        self.pos = seq as usize;
        Ok(())
    }

    fn read_next(&mut self, frame: &mut Frame) -> Result<bool, DatasetError> {
        if self.pos >= self.entries.len() {
            return Ok(false);
        }
        let idx = self.pos;
        self.pos += 1;
        self.load(idx, frame)?;
        Ok(true)
    }
}
