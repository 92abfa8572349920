//! Calibration that travels with the data: `camera.toml`, KITTI `calib.txt`, a 3×3 `cam.txt`.

use crate::error::{read_text, DatasetError};
use serde::{Deserialize, Serialize};
use sol_config::camera::Intrinsics;
use sol_geometry::PinholeCamera;
use std::path::{Path, PathBuf};

/// Default depth PNG scale of TUM RGB-D (value / 5000 = metres).
pub const TUM_DEPTH_FACTOR: f64 = 5000.0;

/// The `camera.toml` a TUM-layout or image folder may hold: the lens, with the same keys,
/// defaults and checks as the run config's `[camera.intrinsics]` (one definition,
/// [`sol_config::camera::Intrinsics`]), plus the folder's depth scale and frame rate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraToml {
    /// `fx fy cx cy width height` and the radial-tangential `k1 k2 p1 p2 k3` (default 0).
    #[serde(flatten)]
    pub intrinsics: Intrinsics,
    /// Depth PNG value per metre (`depth_factor`, default 5000, TUM convention).
    pub depth_factor: f64,
    /// Frame rate for folders without timestamps (`rate_hz`).
    pub rate_hz: Option<f64>,
}

impl CameraToml {
    /// Reads and validates `path`; `Ok(None)` when the file does not exist.
    ///
    /// Fails with [`DatasetError::CalibrationKey`] naming the key for a non-positive focal
    /// length, size or depth factor, a principal point outside the image, a partial set of
    /// distortion coefficients (`k1` without `k2`, …) or a distortion that cannot be inverted
    /// over the image.
    pub fn read(path: &Path) -> Result<Option<Self>, DatasetError> {
        if !path.exists() {
            return Ok(None);
        }
        let text = read_text(path, "camera.toml")?;
        let parse_error = |e: toml::de::Error| DatasetError::Calibration {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let mut table: toml::Table = toml::from_str(&text).map_err(parse_error)?;
        check_distortion_keys(path, &table)?;
        let number = |v: toml::Value, key: &'static str| {
            v.try_into::<f64>()
                .map_err(|e| DatasetError::CalibrationKey {
                    path: path.to_path_buf(),
                    key,
                    reason: format!("must be a number: {e}"),
                })
        };
        let depth_factor = match table.remove("depth_factor") {
            Some(v) => number(v, "depth_factor")?,
            None => TUM_DEPTH_FACTOR,
        };
        let rate_hz = match table.remove("rate_hz") {
            Some(v) => Some(number(v, "rate_hz")?),
            None => None,
        };
        let intrinsics: Intrinsics = toml::Value::Table(table).try_into().map_err(parse_error)?;
        let c = CameraToml {
            intrinsics,
            depth_factor,
            rate_hz,
        };
        c.validate(path)?;
        Ok(Some(c))
    }

    /// Checks every value; `path` names the file in errors.
    pub fn validate(&self, path: &Path) -> Result<(), DatasetError> {
        let bad = |key: &'static str, reason: String| DatasetError::CalibrationKey {
            path: path.to_path_buf(),
            key,
            reason,
        };
        if !(self.depth_factor.is_finite() && self.depth_factor > 0.0) {
            return Err(bad(
                "depth_factor",
                format!("= {} must be positive", self.depth_factor),
            ));
        }
        if let Some(r) = self.rate_hz {
            if !(r.is_finite() && r > 0.0) {
                return Err(bad("rate_hz", format!("= {r} must be positive")));
            }
        }
        let cam = self
            .camera()
            .map_err(|e| camera_error(path.to_path_buf(), e))?;
        cam.undistorted_bounds()
            .map_err(|e| camera_error(path.to_path_buf(), e))?;
        Ok(())
    }

    /// The pinhole camera described by the file.
    pub fn camera(&self) -> Result<PinholeCamera, sol_geometry::CameraError> {
        let cam = self.intrinsics.camera()?;
        cam.validate()?;
        Ok(cam)
    }
}

/// Rejects a partial set of distortion coefficients: once any of `k1 k2 p1 p2 k3` is given,
/// `k1 k2 p1 p2` must all be (a missing one would silently be 0).
fn check_distortion_keys(path: &Path, table: &toml::Table) -> Result<(), DatasetError> {
    let Some(missing) = sol_geometry::Distortion::missing_key(|k| table.contains_key(k)) else {
        return Ok(());
    };
    let given: Vec<&str> = sol_geometry::Distortion::KEYS
        .into_iter()
        .filter(|k| table.contains_key(*k))
        .collect();
    Err(DatasetError::CalibrationKey {
        path: path.to_path_buf(),
        key: missing,
        reason: format!(
            "is missing: {} given, but a radial-tangential lens needs all of k1, k2, p1, p2 \
             (k3 optional; write 0 for a zero coefficient)",
            given.join(", ")
        ),
    })
}

/// The [`DatasetError::CalibrationKey`] for an intrinsics error of the file `path`.
pub fn camera_error(path: PathBuf, e: sol_geometry::CameraError) -> DatasetError {
    use sol_geometry::CameraError as E;
    let (key, reason) = match e {
        E::Invalid {
            field,
            value,
            reason,
        } => (field, format!("= {value}: {reason}")),
        E::DistortionCoefficient { field, value } => (field, format!("= {value} must be finite")),
        e @ E::NotInvertible { .. } => (
            "k1",
            format!(
                "(with k2, p1, p2, k3): {e}; the lens model folds over inside the image — are \
                 the coefficients for this image size?"
            ),
        ),
    };
    DatasetError::CalibrationKey { path, key, reason }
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
            Err(DatasetError::CalibrationKey { key: "fx", .. })
        ));
        assert!(CameraToml::read(&dir.path().join("none.toml"))
            .unwrap()
            .is_none());
        // The folder's own keys beside the lens: integers are numbers too, text is refused.
        let lens = "fx=500\nfy=500\ncx=320\ncy=240\nwidth=640\nheight=480\n";
        std::fs::write(&p, format!("{lens}depth_factor=1000\nrate_hz=30\n")).unwrap();
        let c = CameraToml::read(&p).unwrap().unwrap();
        assert_eq!((c.depth_factor, c.rate_hz), (1000.0, Some(30.0)));
        assert_eq!(c.intrinsics.width, 640);
        std::fs::write(&p, format!("{lens}depth_factor=\"mm\"\n")).unwrap();
        assert!(matches!(
            CameraToml::read(&p),
            Err(DatasetError::CalibrationKey {
                key: "depth_factor",
                ..
            })
        ));
    }

    const BASE: &str = "fx=458.654\nfy=457.296\ncx=367.215\ncy=248.375\nwidth=752\nheight=480\n";

    fn read_err(text: &str) -> DatasetError {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("camera.toml");
        std::fs::write(&p, text).unwrap();
        CameraToml::read(&p).unwrap_err()
    }

    fn key_of(e: &DatasetError) -> &'static str {
        match e {
            DatasetError::CalibrationKey { key, path, .. } => {
                assert!(path.ends_with("camera.toml"), "{e}");
                key
            }
            other => panic!("expected CalibrationKey, got {other}"),
        }
    }

    #[test]
    fn zero_or_negative_focal_length_names_the_key() {
        let e = read_err(&BASE.replace("fx=458.654", "fx=0"));
        assert_eq!(key_of(&e), "fx");
        assert!(
            e.to_string().contains("camera.toml") && e.to_string().contains("`fx`"),
            "{e}"
        );
        let e = read_err(&BASE.replace("fy=457.296", "fy=-457.296"));
        assert_eq!(key_of(&e), "fy");
        let e = read_err(&BASE.replace("width=752", "width=0"));
        assert_eq!(key_of(&e), "width");
        let e = read_err(&BASE.replace("cx=367.215", "cx=900"));
        assert_eq!(key_of(&e), "cx");
    }

    #[test]
    fn partial_distortion_names_the_missing_key() {
        let e = read_err(&format!("{BASE}k1=-0.28\n"));
        assert_eq!(key_of(&e), "k2");
        assert!(e.to_string().contains("k1 given"), "{e}");
        let e = read_err(&format!("{BASE}k1=-0.28\nk2=0.07\np1=0.0\n"));
        assert_eq!(key_of(&e), "p2");
        let e = read_err(&format!("{BASE}k3=0.1\n"));
        assert_eq!(key_of(&e), "k1");
    }

    #[test]
    fn complete_distortion_is_accepted() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("camera.toml");
        for extra in [
            "k1=-0.2834\nk2=0.0740\np1=1.9e-4\np2=1.8e-5\n",
            "k1=-0.2834\nk2=0.0740\np1=1.9e-4\np2=1.8e-5\nk3=0.0\n",
        ] {
            std::fs::write(&p, format!("{BASE}{extra}")).unwrap();
            let c = CameraToml::read(&p).unwrap().unwrap();
            assert_eq!(c.camera().unwrap().distortion.k1, -0.2834);
        }
    }

    #[test]
    fn a_lens_that_folds_over_is_rejected() {
        let e = read_err(&format!("{BASE}k1=-2.0\nk2=0\np1=0\np2=0\n"));
        assert_eq!(key_of(&e), "k1");
        assert!(e.to_string().contains("cannot be inverted"), "{e}");
    }
}
