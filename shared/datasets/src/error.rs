//! Typed errors of the dataset readers.

use std::path::PathBuf;

/// Everything that can go wrong while opening a dataset or reading one of its frames.
///
/// Errors split into two classes: *fatal* errors (a missing index file or folder, a malformed
/// calibration) stop a run, while *per-frame* errors ([`DatasetError::is_frame_error`]: an
/// unreadable or corrupt image) let the caller skip the frame, count it and go on — the source
/// has already advanced past the bad frame when it returns one.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A required file or folder does not exist.
    #[error("missing {what}: {path}")]
    Missing {
        /// What was expected there (e.g. "TUM index rgb.txt").
        what: &'static str,
        /// The path that does not exist.
        path: PathBuf,
    },
    /// A file exists but could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// A text file (index, calibration, poses) has a malformed line.
    #[error("{path}:{line}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 when the whole file is at fault).
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The folder does not look like any supported dataset layout.
    #[error("{path} is not a recognised dataset (expected TUM rgb.txt, KITTI sequences/, KITTI raw image_02/, EuRoC mav0/cam0/ or an image folder)")]
    UnknownLayout {
        /// The folder.
        path: PathBuf,
    },
    /// The calibration is present but invalid.
    #[error("invalid calibration in {path}: {reason}")]
    Calibration {
        /// The calibration file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// One key of a calibration file is missing, out of range or inconsistent with the images
    /// (a zero focal length, a size that is not the images', a partial set of distortion
    /// coefficients).
    #[error("invalid calibration in {path}: `{key}` {reason}")]
    CalibrationKey {
        /// The calibration file.
        path: PathBuf,
        /// The offending key (e.g. `fx`, `width`, `k2`).
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The run configuration's fallback intrinsics (`[camera.intrinsics]`) do not fit the
    /// dataset's images.
    #[error("the run config's `camera.intrinsics.{key}` does not fit {images}: {reason}")]
    ConfigCalibration {
        /// The offending key (`width` or `height`).
        key: &'static str,
        /// The first image of the dataset.
        images: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// One frame's image or depth could not be decoded; the source moved past it.
    #[error("frame {seq}: cannot decode {path}: {reason}")]
    CorruptFrame {
        /// Sequence number of the skipped frame.
        seq: u64,
        /// The unreadable file.
        path: PathBuf,
        /// Decoder message.
        reason: String,
    },
    /// A live source string (`pipe:WIDTHxHEIGHT@FPS:rgb24|gray8[:PATH]`,
    /// `v4l2:DEVICE[:yuyv|mjpeg]`) that does not parse, a device that cannot deliver what it
    /// names, or a live source used where it cannot be.
    #[error("invalid live source {spec:?}: {reason}")]
    PipeSpec {
        /// The source string.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// A live stream delivered nothing for a while (a gap, not the end): the frame that did
    /// not come is counted, reading goes on.
    #[error("frame {seq}: no data from {source_name} for {waited_ms} ms ({buffered} bytes of a frame buffered)")]
    StreamGap {
        /// Sequence number given to the missing frame.
        seq: u64,
        /// The pipe (`stdin` or its path).
        source_name: String,
        /// How long nothing came.
        waited_ms: u64,
        /// Bytes of the next frame already read.
        buffered: usize,
    },
    /// `seek` beyond the end of the sequence.
    #[error("seek to frame {seq} but the sequence has {len} frames")]
    SeekOutOfRange {
        /// Requested sequence number.
        seq: u64,
        /// Number of frames.
        len: u64,
    },
    /// Writing an output file (trajectory, depth PNG) failed.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// Target file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

impl DatasetError {
    /// True for errors confined to one frame: skip it, count it, continue.
    pub fn is_frame_error(&self) -> bool {
        matches!(
            self,
            DatasetError::CorruptFrame { .. } | DatasetError::StreamGap { .. }
        )
    }

    /// Builds a [`DatasetError::Parse`].
    pub(crate) fn parse(path: &std::path::Path, line: usize, reason: impl Into<String>) -> Self {
        DatasetError::Parse {
            path: path.to_path_buf(),
            line,
            reason: reason.into(),
        }
    }
}

/// Reads a whole text file, mapping "not found" to [`DatasetError::Missing`].
pub(crate) fn read_text(
    path: &std::path::Path,
    what: &'static str,
) -> Result<String, DatasetError> {
    std::fs::read_to_string(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            DatasetError::Missing {
                what,
                path: path.to_path_buf(),
            }
        } else {
            DatasetError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    })
}

/// Fails with [`DatasetError::Missing`] unless `path` is an existing directory.
pub(crate) fn require_dir(path: &std::path::Path, what: &'static str) -> Result<(), DatasetError> {
    if path.is_dir() {
        Ok(())
    } else {
        Err(DatasetError::Missing {
            what,
            path: path.to_path_buf(),
        })
    }
}
