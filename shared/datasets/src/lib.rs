//! sol-datasets: frame sources for the datasets sol runs on, ground-truth trajectories, and
//! the on-disk formats the evaluation reads and writes.
//!
//! * [`open_dataset`] detects the layout of a folder — TUM RGB-D ([`tum`]), KITTI odometry and
//!   KITTI raw ([`kitti`]), the left camera of an ASL / EuRoC folder ([`euroc`]), a plain image
//!   folder ([`folder`]) — and returns a [`FrameSource`]; [`pipe::PipeSource`] reads raw frames
//!   from stdin or a FIFO and [`v4l2::V4l2Source`] from a V4L2 camera (live sources).
//! * Calibration travels with the data ([`calib`]): `camera.toml` / `calib.txt` / `cam.txt`
//!   override the config's intrinsics, and [`SourceInfo::calibration`] says which was used.
//! * Frames decode into caller-owned buffers ([`Frame`], [`FrameSource::read_next`]).
//!   A corrupt image yields a per-frame [`DatasetError::CorruptFrame`]: skip, count, continue.
//! * [`Trajectory`] reads and writes TUM and KITTI pose files; [`write_depth_png`] and
//!   [`read_depth_png`] are the depth-prediction format of `sol eval depth`.
//!
//! ```no_run
//! use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions};
//! let mut src = open_dataset("../shared/data/7scenes-redkitchen".as_ref(), &OpenOptions::default())?;
//! let mut frame = Frame::default();
//! while src.read_next(&mut frame).or_else(|e| if e.is_frame_error() { Ok(true) } else { Err(e) })? {
//!     println!("{} {:.6} {}x{}", frame.seq, frame.timestamp, frame.width, frame.height);
//! }
//! # Ok::<(), sol_datasets::DatasetError>(())
//! ```
#![warn(missing_docs)]

pub mod calib;
pub mod decode;
pub mod error;
pub mod euroc;
pub mod folder;
pub mod frame;
pub mod kitti;
pub mod npy;
pub mod pipe;
pub mod source;
pub mod trajectory;
pub mod tum;
#[cfg(all(target_os = "linux", target_pointer_width = "64"))]
pub mod v4l2;

pub use calib::{CalibrationOrigin, CameraToml};
pub use decode::{write_depth_png, Decoder};
pub use error::DatasetError;
pub use frame::{Frame, OutputFormat, PixelFormat};
pub use source::{
    DatasetKind, DepthRef, FrameEntry, FrameSource, IndexedSource, OpenOptions, SourceInfo,
};
pub use trajectory::{Trajectory, TrajectoryFormat};

use std::path::{Path, PathBuf};

/// Scale of prediction depth PNGs: stored value = metres × 5000 (TUM convention).
pub const PRED_DEPTH_SCALE: f64 = 5000.0;

/// Detects the layout of `root`.
pub fn detect_kind(root: &Path) -> Result<DatasetKind, DatasetError> {
    if !root.exists() {
        return Err(DatasetError::Missing {
            what: "dataset folder",
            path: root.to_path_buf(),
        });
    }
    if !root.is_dir() {
        return Err(DatasetError::UnknownLayout {
            path: root.to_path_buf(),
        });
    }
    if root.join("rgb.txt").exists() || root.join("associations.txt").exists() {
        return Ok(DatasetKind::Tum);
    }
    if root.join("sequences").is_dir() || root.join("times.txt").exists() {
        return Ok(DatasetKind::KittiOdometry);
    }
    if euroc::find_cam0(root).is_some() {
        return Ok(DatasetKind::Euroc);
    }
    if kitti::find_raw_drive(root).is_some() {
        return Ok(DatasetKind::KittiRaw);
    }
    if folder::list_images(root)?.is_empty() {
        Err(DatasetError::UnknownLayout {
            path: root.to_path_buf(),
        })
    } else {
        Ok(DatasetKind::ImageFolder)
    }
}

/// Opens the dataset at `root` (layout detected by [`detect_kind`]).
pub fn open_dataset(root: &Path, opts: &OpenOptions) -> Result<IndexedSource, DatasetError> {
    match detect_kind(root)? {
        DatasetKind::Tum => tum::open(root, opts),
        DatasetKind::KittiOdometry => kitti::open_odometry(root, opts),
        DatasetKind::KittiRaw => kitti::open_raw(root, opts),
        DatasetKind::ImageFolder => folder::open(root, opts),
        DatasetKind::Euroc => euroc::open(root, opts),
        DatasetKind::Pipe | DatasetKind::V4l2 => Err(DatasetError::UnknownLayout {
            path: root.to_path_buf(),
        }),
    }
}

/// File name of a depth prediction for the frame at `timestamp`: `"{timestamp:.6}.png"`.
pub fn depth_png_name(timestamp: f64) -> String {
    format!("{timestamp:.6}.png")
}

/// Path of the depth prediction for `timestamp` inside `dir`.
pub fn depth_png_path(dir: &Path, timestamp: f64) -> PathBuf {
    dir.join(depth_png_name(timestamp))
}

/// Reads a 16-bit depth PNG into metres (`value / scale`, 0 = none); returns (width, height).
pub fn read_depth_png(
    decoder: &mut Decoder,
    path: &Path,
    scale: f64,
    out: &mut Vec<f32>,
) -> Result<(u32, u32), DatasetError> {
    if !path.exists() {
        return Err(DatasetError::Missing {
            what: "depth PNG",
            path: path.to_path_buf(),
        });
    }
    decoder
        .decode_depth_png(path, scale, out)
        .map_err(|reason| DatasetError::CorruptFrame {
            seq: 0,
            path: path.to_path_buf(),
            reason,
        })
}
