//! Opening the configured dataset and describing it for the run report.

use sol_config::camera::{CameraConfig, PixelChoice};
use sol_datasets::{CalibrationOrigin, OpenOptions, OutputFormat, SourceInfo};
use sol_geometry::{Distortion, PinholeCamera};
use std::collections::BTreeMap;

/// The dataset-reader options a `[camera]` section asks for.
pub fn open_options(cam: &CameraConfig) -> OpenOptions {
    OpenOptions {
        format: match cam.format {
            PixelChoice::Native => OutputFormat::Native,
            PixelChoice::Gray8 => OutputFormat::Gray8,
            PixelChoice::Rgb8 => OutputFormat::Rgb8,
        },
        depth: cam.publish_depth,
        config_camera: cam.intrinsics.and_then(|k| {
            PinholeCamera::new(k.fx, k.fy, k.cx, k.cy, k.width, k.height)
                .ok()
                .map(|c| {
                    c.with_distortion(Distortion {
                        k1: k.k1,
                        k2: k.k2,
                        p1: k.p1,
                        p2: k.p2,
                        k3: k.k3,
                    })
                })
        }),
        depth_factor: cam.depth_factor,
        rate_hz: cam.rate_hz,
        kitti_color: cam.kitti_color,
        max_time_diff: cam.max_time_diff,
    }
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
