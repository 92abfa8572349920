//! Calibration that travels with the data: `camera.toml`, KITTI `calib.txt`, a 3×3 `cam.txt`.

use crate::error::{read_text, DatasetError};
use serde::{Deserialize, Serialize};
use sol_geometry::{Distortion, PinholeCamera};
use std::path::{Path, PathBuf};

/// Default depth PNG scale of TUM RGB-D (value / 5000 = metres).
pub const TUM_DEPTH_FACTOR: f64 = 5000.0;

/// The `camera.toml` a TUM-layout or image folder may hold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraToml {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width the intrinsics refer to.
    pub width: u32,
    /// Image height the intrinsics refer to.
    pub height: u32,
    /// Radial distortion k1 (default 0).
    #[serde(default)]
    pub k1: f64,
    /// Radial distortion k2 (default 0).
    #[serde(default)]
    pub k2: f64,
    /// Tangential distortion p1 (default 0).
    #[serde(default)]
    pub p1: f64,
    /// Tangential distortion p2 (default 0).
    #[serde(default)]
    pub p2: f64,
    /// Radial distortion k3 (default 0).
    #[serde(default)]
    pub k3: f64,
    /// Depth PNG value per metre (default 5000, TUM convention).
    #[serde(default = "default_depth_factor")]
    pub depth_factor: f64,
    /// Frame rate for folders without timestamps.
    #[serde(default)]
    pub rate_hz: Option<f64>,
}

fn default_depth_factor() -> f64 {
    TUM_DEPTH_FACTOR
}

impl CameraToml {
    /// Reads `path`; `Ok(None)` when the file does not exist.
    pub fn read(path: &Path) -> Result<Option<Self>, DatasetError> {
        if !path.exists() {
            return Ok(None);
        }
        let text = read_text(path, "camera.toml")?;
        let c: CameraToml = toml::from_str(&text).map_err(|e| DatasetError::Calibration {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let bad = |reason: String| DatasetError::Calibration {
            path: path.to_path_buf(),
            reason,
        };
        if !(c.depth_factor.is_finite() && c.depth_factor > 0.0) {
            return Err(bad(format!(
                "depth_factor = {} must be positive",
                c.depth_factor
            )));
        }
        if let Some(r) = c.rate_hz {
            if !(r.is_finite() && r > 0.0) {
                return Err(bad(format!("rate_hz = {r} must be positive")));
            }
        }
        c.camera().map_err(|e| bad(e.to_string()))?;
        Ok(Some(c))
    }

    /// The pinhole camera described by the file.
    pub fn camera(&self) -> Result<PinholeCamera, sol_geometry::CameraError> {
        Ok(
            PinholeCamera::new(self.fx, self.fy, self.cx, self.cy, self.width, self.height)?
                .with_distortion(Distortion {
                    k1: self.k1,
                    k2: self.k2,
                    p1: self.p1,
                    p2: self.p2,
                    k3: self.k3,
                }),
        )
    }
}

/// Where the intrinsics a source reports came from (for the run report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "path")]
pub enum CalibrationOrigin {
    /// A calibration file inside the dataset (`camera.toml`, `calib.txt`, `cam.txt`).
    DatasetFile(PathBuf),
    /// The run configuration's `[camera]` intrinsics (the dataset has none).
    Config,
    /// No intrinsics known.
    None,
}

fn numbers(path: &Path, line_no: usize, s: &str) -> Result<Vec<f64>, DatasetError> {
    s.split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| DatasetError::parse(path, line_no, format!("not a number: {t:?}")))
        })
        .collect()
}

/// Reads the 3×4 projection matrix `key` (e.g. `P0`) from a KITTI `calib.txt`.
pub fn kitti_projection(path: &Path, key: &str) -> Result<[f64; 12], DatasetError> {
    let text = read_text(path, "KITTI calib.txt")?;
    for (i, line) in text.lines().enumerate() {
        if let Some(rest) = line.strip_prefix(key).and_then(|r| r.strip_prefix(':')) {
            let v = numbers(path, i + 1, rest)?;
            return v.try_into().map_err(|v: Vec<f64>| {
                DatasetError::parse(
                    path,
                    i + 1,
                    format!("{key} has {} values, expected 12", v.len()),
                )
            });
        }
    }
    Err(DatasetError::Calibration {
        path: path.to_path_buf(),
        reason: format!("no {key}: line"),
    })
}

/// Builds a camera from a 3×4 projection matrix (row-major) and the image size.
pub fn camera_from_projection(
    p: &[f64; 12],
    width: u32,
    height: u32,
    path: &Path,
) -> Result<PinholeCamera, DatasetError> {
    PinholeCamera::new(p[0], p[5], p[2], p[6], width, height).map_err(|e| {
        DatasetError::Calibration {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    })
}

/// Reads a 3×3 intrinsic matrix K written as three whitespace-separated rows (KITTI raw `cam.txt`).
pub fn read_k_matrix(path: &Path) -> Result<[f64; 9], DatasetError> {
    let text = read_text(path, "intrinsics cam.txt")?;
    let mut v = Vec::with_capacity(9);
    for (i, line) in text.lines().enumerate() {
        v.extend(numbers(path, i + 1, line)?);
    }
    v.try_into().map_err(|v: Vec<f64>| {
        DatasetError::parse(path, 0, format!("{} values, expected 9", v.len()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_toml_defaults_and_unknown_keys() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("camera.toml");
        std::fs::write(
            &p,
            "fx=500\nfy=500\ncx=320\ncy=240\nwidth=640\nheight=480\n",
        )
        .unwrap();
        let c = CameraToml::read(&p).unwrap().unwrap();
        assert_eq!(c.depth_factor, 5000.0);
        assert_eq!(c.rate_hz, None);
        std::fs::write(
            &p,
            "fx=500\nfy=500\ncx=320\ncy=240\nwidth=640\nheight=480\nfocal=3\n",
        )
        .unwrap();
        let e = CameraToml::read(&p).unwrap_err().to_string();
        assert!(e.contains("focal") && e.contains("camera.toml"), "{e}");
        std::fs::write(&p, "fx=-1\nfy=500\ncx=320\ncy=240\nwidth=640\nheight=480\n").unwrap();
        assert!(matches!(
            CameraToml::read(&p),
            Err(DatasetError::Calibration { .. })
        ));
        assert!(CameraToml::read(&dir.path().join("none.toml"))
            .unwrap()
            .is_none());
    }
}
