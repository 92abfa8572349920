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
        frames: if info.frames == u64::MAX {
            0
        } else {
            info.frames
        },
        source_kind: match info.kind {
            DatasetKind::Tum => SourceKind::Tum,
            DatasetKind::KittiOdometry => SourceKind::KittiOdometry,
            DatasetKind::KittiRaw => SourceKind::KittiRaw,
            DatasetKind::ImageFolder => SourceKind::ImageFolder,
            DatasetKind::Euroc => SourceKind::Euroc,
            DatasetKind::Pipe => SourceKind::Pipe,
            DatasetKind::V4l2 => SourceKind::V4l2,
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
    let frames = if info.frames == u64::MAX {
        "unbounded (live)".to_string()
    } else {
        info.frames.to_string()
    };
    m.insert("frames_total".into(), frames);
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

#[cfg(test)]
mod tests {
    use super::*;
    use sol_config::camera::Intrinsics;
    use sol_datasets::FrameSource;
    use sol_messages::DistortionModel;

    fn seven_scenes() -> std::path::PathBuf {
        let shared = std::env::var_os("SOL_SHARED")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| "../../../shared".into());
        // Absolute: the links below are resolved from the temporary folder.
        std::fs::canonicalize(shared)
            .expect("shared data folder")
            .join("data/7scenes-redkitchen")
    }

    /// Two 7-Scenes images in a folder of their own: no `camera.toml`.
    fn image_folder(dir: &std::path::Path) {
        let rgb = seven_scenes().join("rgb");
        let mut names: Vec<_> = std::fs::read_dir(&rgb)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        names.sort();
        for n in names.iter().take(2) {
            std::os::unix::fs::symlink(rgb.join(n), dir.join(n)).unwrap();
        }
    }

    #[test]
    fn config_intrinsics_of_an_image_folder_become_the_camera_info() {
        let tmp = tempfile::tempdir().unwrap();
        image_folder(tmp.path());
        let cam = CameraConfig {
            rate_hz: 15.0,
            intrinsics: Some(Intrinsics {
                fx: 585.0,
                fy: 584.0,
                cx: 320.0,
                cy: 240.0,
                width: 640,
                height: 480,
                k1: 0.1,
                k2: -0.01,
                p1: 0.001,
                p2: 0.0,
                k3: 0.0,
            }),
            ..Default::default()
        };
        let src = sol_datasets::open_dataset(tmp.path(), &open_options(&cam).unwrap()).unwrap();
        let msg = camera_info(src.info()).expect("calibration from the config");
        assert_eq!(msg.source_kind, SourceKind::ImageFolder);
        assert_eq!((msg.width, msg.height, msg.fy), (640, 480, 584.0));
        assert_eq!(msg.distortion_model, DistortionModel::RadialTangential);
        assert_eq!(msg.distortion, [0.1, -0.01, 0.001, 0.0, 0.0]);
        assert_eq!((msg.rate_hz, msg.frames), (15.0, 2));
        assert_eq!(msg.source(), tmp.path().display().to_string());
        assert_eq!(msg.camera().unwrap(), src.info().camera.unwrap());

        // Without them the folder has no calibration: no message.
        let none = CameraConfig::default();
        let src = sol_datasets::open_dataset(tmp.path(), &open_options(&none).unwrap()).unwrap();
        assert!(camera_info(src.info()).is_none());
    }

    #[test]
    fn invalid_config_intrinsics_are_an_error() {
        let cam = CameraConfig {
            intrinsics: Some(Intrinsics {
                fx: -1.0,
                fy: 500.0,
                cx: 320.0,
                cy: 240.0,
                width: 640,
                height: 480,
                k1: 0.0,
                k2: 0.0,
                p1: 0.0,
                p2: 0.0,
                k3: 0.0,
            }),
            ..Default::default()
        };
        assert!(open_options(&cam).is_err());
    }
}
