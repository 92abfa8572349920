//! The ASL / EuRoC MAV layout, left camera only: `mav0/cam0/data.csv` (`timestamp [ns],filename`),
//! `mav0/cam0/data/<ns>.png` and the calibration `mav0/cam0/sensor.yaml` (`resolution`,
//! `intrinsics: [fu, fv, cu, cv]`, `distortion_model: radial-tangential`,
//! `distortion_coefficients: [k1, k2, p1, p2]`). No depth. Ground truth, when present, is
//! `mav0/state_groundtruth_estimate0/data.csv` ([`TrajectoryFormat::Euroc`]; the micro set
//! has none).
//!
//! `sensor.yaml` is read with a small line parser for exactly these keys (OpenCV-style YAML, flow
//! sequences on one line); a missing or malformed key stops the run naming the file and key.

use crate::calib::{camera_error, CalibrationOrigin};
use crate::error::{read_text, require_dir, DatasetError};
use crate::folder::rate_from_timestamps;
use crate::source::{DatasetKind, FrameEntry, IndexedSource, OpenOptions, SourceInfo};
use crate::trajectory::TrajectoryFormat;
use sol_geometry::{Distortion, PinholeCamera};
use std::path::{Path, PathBuf};

/// The camera folder of an ASL dataset rooted at `root` (`root/mav0/cam0` or `root/cam0`).
pub fn find_cam0(root: &Path) -> Option<PathBuf> {
    [root.join("mav0/cam0"), root.join("cam0")]
        .into_iter()
        .find(|d| d.join("data.csv").is_file())
}

/// The ground-truth CSV of an ASL dataset rooted at `root`, if it has one.
pub fn ground_truth(root: &Path) -> Option<PathBuf> {
    [
        root.join("mav0/state_groundtruth_estimate0/data.csv"),
        root.join("state_groundtruth_estimate0/data.csv"),
    ]
    .into_iter()
    .find(|p| p.is_file())
}

/// Opens the left camera of an ASL / EuRoC folder.
pub fn open(root: &Path, opts: &OpenOptions) -> Result<IndexedSource, DatasetError> {
    let cam0 = find_cam0(root).ok_or_else(|| DatasetError::Missing {
        what: "EuRoC camera index mav0/cam0/data.csv",
        path: root.join("mav0/cam0/data.csv"),
    })?;
    let data = cam0.join("data");
    require_dir(&data, "EuRoC image folder mav0/cam0/data")?;
    if opts.depth {
        return Err(DatasetError::Missing {
            what: "dataset depth (EuRoC has none)",
            path: root.to_path_buf(),
        });
    }
    let entries = read_index(&cam0.join("data.csv"), &data)?;
    let yaml = cam0.join("sensor.yaml");
    let (camera, calibration) = if yaml.exists() {
        (
            Some(read_sensor_yaml(&yaml)?),
            CalibrationOrigin::DatasetFile(yaml),
        )
    } else {
        crate::folder::config_camera(opts)
    };
    crate::folder::check_camera_size(camera.as_ref(), &calibration, &entries)?;
    let rate_hz = rate_from_timestamps(&entries).unwrap_or(opts.rate_hz);
    let info = SourceInfo {
        kind: DatasetKind::Euroc,
        root: root.to_path_buf(),
        frames: 0,
        camera,
        calibration,
        depth_factor: opts.depth_factor,
        rate_hz,
        depth: false,
        ground_truth: ground_truth(root).map(|p| (p, TrajectoryFormat::Euroc)),
        gt_times: None,
    };
    Ok(IndexedSource::new(info, entries, opts.format))
}

/// Reads `data.csv`: `#` comments, then `timestamp_ns,filename` per line.
fn read_index(path: &Path, data: &Path) -> Result<Vec<FrameEntry>, DatasetError> {
    let text = read_text(path, "EuRoC index data.csv")?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (t, file) = line
            .split_once(',')
            .ok_or_else(|| DatasetError::parse(path, i + 1, "expected `timestamp,filename`"))?;
        let ns: u64 = t.trim().parse().map_err(|_| {
            DatasetError::parse(path, i + 1, format!("not a timestamp in ns: {t:?}"))
        })?;
        out.push(FrameEntry {
            timestamp: ns as f64 * 1e-9,
            image: data.join(file.trim()),
            depth: None,
        });
    }
    if out.is_empty() {
        return Err(DatasetError::parse(path, 0, "no frames"));
    }
    Ok(out)
}

/// Parses the camera of an EuRoC `sensor.yaml`.
pub fn read_sensor_yaml(path: &Path) -> Result<PinholeCamera, DatasetError> {
    let text = read_text(path, "EuRoC sensor.yaml")?;
    parse_sensor_yaml(&text, path)
}

/// The value text of top-level `key:` (comment stripped), `None` when absent.
fn value_of<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find_map(|l| {
        let rest = l.strip_prefix(key)?.strip_prefix(':')?;
        Some(rest.split('#').next().unwrap_or("").trim())
    })
}

fn list_of(text: &str, key: &'static str, n: usize, path: &Path) -> Result<Vec<f64>, DatasetError> {
    let bad = |reason: String| DatasetError::CalibrationKey {
        path: path.to_path_buf(),
        key,
        reason,
    };
    let v = value_of(text, key).ok_or_else(|| bad("is missing".into()))?;
    let inner = v
        .strip_prefix('[')
        .and_then(|s| s.strip_suffix(']'))
        .ok_or_else(|| bad(format!("= {v:?} is not a one-line [..] list")))?;
    let nums: Vec<f64> = inner
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad(format!("= {v:?} holds a non-number")))?;
    if nums.len() != n {
        return Err(bad(format!("has {} values, expected {n}", nums.len())));
    }
    Ok(nums)
}

/// Parses the text of a `sensor.yaml` (`path` names it in errors).
pub fn parse_sensor_yaml(text: &str, path: &Path) -> Result<PinholeCamera, DatasetError> {
    let bad = |key: &'static str, reason: String| DatasetError::CalibrationKey {
        path: path.to_path_buf(),
        key,
        reason,
    };
    if let Some(m) = value_of(text, "camera_model") {
        if m != "pinhole" {
            return Err(bad(
                "camera_model",
                format!("= {m:?}: only pinhole is supported"),
            ));
        }
    }
    let res = list_of(text, "resolution", 2, path)?;
    let k = list_of(text, "intrinsics", 4, path)?;
    for (key, v) in [("resolution", res[0]), ("resolution", res[1])] {
        if !(v.fract() == 0.0 && v >= 1.0 && v <= u32::MAX as f64) {
            return Err(bad(key, format!("= {v} is not a positive pixel count")));
        }
    }
    let mut cam = PinholeCamera::new(k[0], k[1], k[2], k[3], res[0] as u32, res[1] as u32)
        .map_err(|e| intrinsics_error(path, e))?;
    let model = value_of(text, "distortion_model");
    let coeffs = value_of(text, "distortion_coefficients");
    match (model, coeffs) {
        (None, None) => {}
        (Some("radial-tangential"), Some(_)) => {
            let d = value_of(text, "distortion_coefficients").unwrap_or("");
            let n = d.split(',').count();
            if n != 4 && n != 5 {
                return Err(bad(
                    "distortion_coefficients",
                    format!("has {n} values, radial-tangential needs [k1, k2, p1, p2(, k3)]"),
                ));
            }
            let c = list_of(text, "distortion_coefficients", n, path)?;
            cam = cam.with_distortion(Distortion {
                k1: c[0],
                k2: c[1],
                p1: c[2],
                p2: c[3],
                k3: c.get(4).copied().unwrap_or(0.0),
            });
            cam.validate()
                .map_err(|e| camera_error(path.to_path_buf(), e))?;
            cam.undistorted_bounds()
                .map_err(|e| camera_error(path.to_path_buf(), e))?;
        }
        (Some(m), Some(_)) => {
            return Err(bad(
                "distortion_model",
                format!("= {m:?}: only radial-tangential is supported"),
            ))
        }
        (None, Some(_)) => return Err(bad("distortion_model", "is missing".into())),
        (Some(_), None) => return Err(bad("distortion_coefficients", "is missing".into())),
    }
    Ok(cam)
}

/// Names the `intrinsics` / `resolution` key for an intrinsics error of `sensor.yaml`.
fn intrinsics_error(path: &Path, e: sol_geometry::CameraError) -> DatasetError {
    let key = match &e {
        sol_geometry::CameraError::Invalid { field, .. } if field.starts_with(['w', 'h']) => {
            "resolution"
        }
        _ => "intrinsics",
    };
    DatasetError::CalibrationKey {
        path: path.to_path_buf(),
        key,
        reason: e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const YAML: &str = "%YAML:1.0\nsensor_type: camera\nrate_hz: 20\nresolution: [752, 480]\n\
        camera_model: pinhole\nintrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv\n\
        distortion_model: radial-tangential\n\
        distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n";

    fn key_of(text: &str) -> &'static str {
        match parse_sensor_yaml(text, Path::new("x/sensor.yaml")) {
            Err(DatasetError::CalibrationKey { key, .. }) => key,
            other => panic!("expected a key error, got {other:?}"),
        }
    }

    #[test]
    fn parses_the_euroc_camera() {
        let c = parse_sensor_yaml(YAML, Path::new("sensor.yaml")).unwrap();
        assert_eq!((c.width, c.height), (752, 480));
        assert_eq!(c.fx, 458.654);
        assert_eq!(c.distortion.k1, -0.28340811);
        assert_eq!(c.distortion.p2, 1.76187114e-05);
        assert_eq!(c.distortion.k3, 0.0);
    }

    #[test]
    fn bad_sensor_yaml_names_the_key() {
        assert_eq!(key_of(&YAML.replace("458.654", "0.0")), "intrinsics");
        assert_eq!(key_of(&YAML.replace("457.296", "-457.296")), "intrinsics");
        assert_eq!(key_of(&YAML.replace("[752, 480]", "[752]")), "resolution");
        assert_eq!(
            key_of(&YAML.replace(", 1.76187114e-05]", "]")),
            "distortion_coefficients"
        );
        assert_eq!(
            key_of(&YAML.replace("radial-tangential", "equidistant")),
            "distortion_model"
        );
        assert_eq!(
            key_of(&YAML.replace("distortion_model: radial-tangential\n", "")),
            "distortion_model"
        );
        let e = parse_sensor_yaml(&YAML.replace("458.654", "0.0"), Path::new("x/sensor.yaml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x/sensor.yaml") && e.contains("intrinsics"),
            "{e}"
        );
    }
}
