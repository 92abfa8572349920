//! A plain folder of PNG/JPEG images played at a fixed rate, and helpers shared by the layouts.

use crate::calib::{CalibrationOrigin, CameraToml};
use crate::error::{require_dir, DatasetError};
use crate::source::{DatasetKind, FrameEntry, IndexedSource, OpenOptions, SourceInfo};
use sol_geometry::PinholeCamera;
use std::path::{Path, PathBuf};

/// True for file names with a PNG or JPEG extension.
pub fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        .unwrap_or(false)
}

/// The image files of `dir`, sorted by name.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let rd = std::fs::read_dir(dir).map_err(|source| DatasetError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_image(p))
        .collect();
    v.sort();
    Ok(v)
}

/// The median frame interval of an index, as a rate (Hz); `None` for fewer than two frames.
pub fn rate_from_timestamps(entries: &[FrameEntry]) -> Option<f64> {
    let mut d: Vec<f64> = entries
        .windows(2)
        .map(|w| w[1].timestamp - w[0].timestamp)
        .filter(|d| *d > 0.0)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(1.0 / d[d.len() / 2])
}

/// The config's intrinsics (if any) as the fallback calibration.
pub(crate) fn config_camera(opts: &OpenOptions) -> (Option<PinholeCamera>, CalibrationOrigin) {
    match opts.config_camera {
        Some(c) => (Some(c), CalibrationOrigin::Config),
        None => (None, CalibrationOrigin::None),
    }
}

/// Opens a folder of images; `camera.toml` (optional) gives intrinsics and `rate_hz`.
/// Timestamps are `index / rate`.
pub fn open(root: &Path, opts: &OpenOptions) -> Result<IndexedSource, DatasetError> {
    require_dir(root, "image folder")?;
    let cam_toml = CameraToml::read(&root.join("camera.toml"))?;
    let images = list_images(root)?;
    if images.is_empty() {
        return Err(DatasetError::Missing {
            what: "PNG/JPEG images in image folder",
            path: root.to_path_buf(),
        });
    }
    if opts.depth {
        return Err(DatasetError::Missing {
            what: "dataset depth (an image folder has none)",
            path: root.to_path_buf(),
        });
    }
    let rate_hz = cam_toml
        .as_ref()
        .and_then(|c| c.rate_hz)
        .unwrap_or(opts.rate_hz);
    let entries: Vec<FrameEntry> = images
        .into_iter()
        .enumerate()
        .map(|(i, image)| FrameEntry {
            timestamp: i as f64 / rate_hz,
            image,
            depth: None,
        })
        .collect();
    let (camera, calibration) = match &cam_toml {
        Some(c) => (
            Some(
                c.camera()
                    .map_err(|e| crate::calib::camera_error(root.join("camera.toml"), e))?,
            ),
            CalibrationOrigin::DatasetFile(root.join("camera.toml")),
        ),
        None => config_camera(opts),
    };
    check_camera_size(camera.as_ref(), &calibration, &entries)?;
    let info = SourceInfo {
        kind: DatasetKind::ImageFolder,
        root: root.to_path_buf(),
        frames: 0,
        camera,
        calibration,
        depth_factor: cam_toml
            .as_ref()
            .map_or(opts.depth_factor, |c| c.depth_factor),
        rate_hz,
        depth: false,
        ground_truth: None,
        gt_times: None,
    };
    Ok(IndexedSource::new(info, entries, opts.format))
}

/// Fails with [`DatasetError::CalibrationKey`] (a calibration file) or
/// [`DatasetError::ConfigCalibration`] (the config's fallback intrinsics) when the intrinsics'
/// image size differs from the images' (checked on the first readable image): the run stops
/// instead of skipping every frame.
pub(crate) fn check_camera_size(
    camera: Option<&PinholeCamera>,
    calibration: &CalibrationOrigin,
    entries: &[FrameEntry],
) -> Result<(), DatasetError> {
    let Some(cam) = camera else {
        return Ok(());
    };
    let Some((w, h, image)) = first_image_size(entries) else {
        return Ok(());
    };
    if (w, h) == (cam.width, cam.height) {
        return Ok(());
    }
    let key = if w != cam.width { "width" } else { "height" };
    let reason = format!(
        "intrinsics are for {}×{} but the images are {w}×{h}",
        cam.width, cam.height
    );
    Err(match calibration {
        CalibrationOrigin::DatasetFile(path) => DatasetError::CalibrationKey {
            path: path.clone(),
            key,
            reason,
        },
        CalibrationOrigin::Config | CalibrationOrigin::None => DatasetError::ConfigCalibration {
            key,
            images: image.to_path_buf(),
            reason,
        },
    })
}

/// Size and path of the first image among the first few entries whose header can be read.
pub(crate) fn first_image_size(entries: &[FrameEntry]) -> Option<(u32, u32, &Path)> {
    entries.iter().take(10).find_map(|e| {
        crate::decode::image_dimensions(&e.image)
            .ok()
            .map(|(w, h)| (w, h, e.image.as_path()))
    })
}
