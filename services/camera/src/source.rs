//! Opening the configured dataset, describing it for the run report, and its calibration as
//! the `CameraInfo` message the other services take their camera from.

use sol_config::camera::{CameraConfig, PixelChoice};
use sol_datasets::{CalibrationOrigin, DatasetKind, OpenOptions, OutputFormat, SourceInfo};
use sol_geometry::CameraError;
use sol_messages::{CameraInfo, SourceKind};
use std::collections::BTreeMap;

/// The dataset-reader options a `[camera]` section asks for; invalid `[camera.intrinsics]`
/// are an error (the config's own checks catch most of them first).
pub fn open_options(cam: &CameraConfig) -> Result<OpenOptions, CameraError> {
    Ok(OpenOptions {
        format: match cam.format {
            PixelChoice::Native => OutputFormat::Native,
            PixelChoice::Gray8 => OutputFormat::Gray8,
            PixelChoice::Rgb8 => OutputFormat::Rgb8,
        },
        depth: cam.publish_depth,
        config_camera: cam.intrinsics.map(|k| k.camera()).transpose()?,
        depth_factor: cam.depth_factor,
        rate_hz: cam.rate_hz,
        kitti_color: cam.kitti_color,
        max_time_diff: cam.max_time_diff,
    })
}

/// The calibration message of an opened dataset; `None` when it has no calibration.
pub fn camera_info(info: &SourceInfo) -> Option<CameraInfo> {
    let cam = info.camera.as_ref()?;
    let mut msg = CameraInfo {
        depth_factor: info.depth_factor,
        rate_hz: info.rate_hz,
        frames: info.frames,
        source_kind: match info.kind {
            DatasetKind::Tum => SourceKind::Tum,
            DatasetKind::KittiOdometry => SourceKind::KittiOdometry,
            DatasetKind::KittiRaw => SourceKind::KittiRaw,
            DatasetKind::ImageFolder => SourceKind::ImageFolder,
            DatasetKind::Euroc => SourceKind::Euroc,
        },
        ..CameraInfo::from_camera(cam)
    };
    msg.set_source(&info.root.display().to_string());
    Some(msg)
}

/// Facts about the source for `ServiceStats::info` (and so for `report.json`).
pub fn describe(info: &SourceInfo) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("dataset".into(), info.root.display().to_string());
    m.insert(
        "dataset_kind".into(),
        serde_json::to_string(&info.kind)
            .unwrap_or_default()
            .trim_matches('"')
            .to_string(),
    );
    m.insert("frames_total".into(), info.frames.to_string());
    m.insert("rate_hz".into(), format!("{:.6}", info.rate_hz));
    m.insert("depth_factor".into(), info.depth_factor.to_string());
    let calib = match &info.calibration {
        CalibrationOrigin::DatasetFile(p) => format!("dataset file {}", p.display()),
        CalibrationOrigin::Config => "config [camera.intrinsics]".to_string(),
        CalibrationOrigin::None => "none".to_string(),
    };
    m.insert("calibration_source".into(), calib);
    if let Some(c) = &info.camera {
        m.insert(
            "intrinsics".into(),
            format!(
                "fx={} fy={} cx={} cy={} {}x{}",
                c.fx, c.fy, c.cx, c.cy, c.width, c.height
            ),
        );
    }
    if let Some((gt, _)) = &info.ground_truth {
        m.insert("ground_truth".into(), gt.display().to_string());
    }
    m
}
