//! `[camera]` section: the camera-reader service (frame source, pixel format, pacing, RGB-D).

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Prefix of a raw pipe `camera.source`.
pub const PIPE_PREFIX: &str = "pipe:";
/// Prefix of a V4L2 camera `camera.source`.
pub const V4L2_PREFIX: &str = "v4l2:";

/// Pixel format the camera publishes.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum PixelChoice {
    /// As stored: greyscale files as gray8, colour files as rgb8 (default).
    #[default]
    Native,
    /// Always gray8.
    Gray8,
    /// Always rgb8.
    Rgb8,
}

/// Fallback intrinsics, used only when the dataset carries no calibration file
/// (`camera.toml`, KITTI `calib.txt`, `cam.txt`, EuRoC `sensor.yaml` always win; the run report
/// says which was used). The camera service publishes whichever it used as the `CameraInfo` the
/// depth and SLAM services take their camera from, so an image folder runs with these alone.
///
/// Distortion coefficients come as a set: once any of `k1 k2 p1 p2 k3` is given, `k1 k2 p1 p2`
/// must all be (`k3` optional), or parsing fails naming the missing key.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, try_from = "IntrinsicsToml")]
pub struct Intrinsics {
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
    /// Radial distortion k1.
    #[serde(default)]
    pub k1: f64,
    /// Radial distortion k2.
    #[serde(default)]
    pub k2: f64,
    /// Tangential distortion p1.
    #[serde(default)]
    pub p1: f64,
    /// Tangential distortion p2.
    #[serde(default)]
    pub p2: f64,
    /// Radial distortion k3.
    #[serde(default)]
    pub k3: f64,
}

impl Intrinsics {
    /// The camera these intrinsics describe (validated as every calibration is), with their
    /// distortion: the one conversion from the config's `[camera.intrinsics]`.
    pub fn camera(&self) -> Result<sol_geometry::PinholeCamera, sol_geometry::CameraError> {
        let cam = sol_geometry::PinholeCamera::new(
            self.fx,
            self.fy,
            self.cx,
            self.cy,
            self.width,
            self.height,
        )?;
        Ok(cam.with_distortion(sol_geometry::Distortion {
            k1: self.k1,
            k2: self.k2,
            p1: self.p1,
            p2: self.p2,
            k3: self.k3,
        }))
    }
}

/// `[camera.intrinsics]` as written, with the distortion keys optional so a partial set can be
/// told from zeros.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IntrinsicsToml {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: u32,
    height: u32,
    k1: Option<f64>,
    k2: Option<f64>,
    p1: Option<f64>,
    p2: Option<f64>,
    k3: Option<f64>,
}

impl TryFrom<IntrinsicsToml> for Intrinsics {
    type Error = String;

    fn try_from(t: IntrinsicsToml) -> Result<Self, String> {
        let given = |k: &str| match k {
            "k1" => t.k1.is_some(),
            "k2" => t.k2.is_some(),
            "p1" => t.p1.is_some(),
            "p2" => t.p2.is_some(),
            "k3" => t.k3.is_some(),
            _ => false,
        };
        if let Some(missing) = sol_geometry::Distortion::missing_key(given) {
            return Err(format!(
                "camera.intrinsics.{missing} is missing: a radial-tangential lens needs all of \
                 k1, k2, p1, p2 once any distortion coefficient is given (k3 optional)"
            ));
        }
        Ok(Self {
            fx: t.fx,
            fy: t.fy,
            cx: t.cx,
            cy: t.cy,
            width: t.width,
            height: t.height,
            k1: t.k1.unwrap_or(0.0),
            k2: t.k2.unwrap_or(0.0),
            p1: t.p1.unwrap_or(0.0),
            p2: t.p2.unwrap_or(0.0),
            k3: t.k3.unwrap_or(0.0),
        })
    }
}

/// Settings of the `[camera]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Where frames come from: empty = the dataset folder `run.dataset` (default); or a raw
    /// pipe `pipe:WIDTHxHEIGHT@FPS:rgb24|gray8[:PATH]` (stdin when `PATH` is absent or `-`, else
    /// a FIFO); or a V4L2 camera `v4l2:DEVICE[:yuyv|mjpeg]` (size from `[camera.intrinsics]`,
    /// rate from `rate_hz`). Live sources: realtime mode only, intrinsics from
    /// `[camera.intrinsics]`.
    pub source: String,
    /// Live sources (pipe, V4L2): no data for this long is a gap (warned and counted as `stream_gaps`; the
    /// camera reads on), ms (default 1000).
    pub pipe_stall_ms: u64,
    /// Pixel format of published frames (default `native`).
    pub format: PixelChoice,
    /// RGB-D mode: also publish the dataset's own depth on `camera/depth` (default false).
    pub publish_depth: bool,
    /// Realtime pacing: dataset time runs this many times faster than the wall clock
    /// (default 1.0; 2.0 = twice as fast).
    pub speed: f64,
    /// Frame rate of image folders without `camera.toml` `rate_hz`, Hz (default 30).
    pub rate_hz: f64,
    /// Depth PNG value per metre when the dataset's `camera.toml` does not say (default 5000,
    /// the TUM convention).
    pub depth_factor: f64,
    /// TUM: maximal rgb/depth timestamp difference for association without
    /// `associations.txt`, seconds (default 0.02).
    pub max_time_diff: f64,
    /// KITTI odometry: read the colour camera `image_2` instead of `image_0` (default false).
    pub kitti_color: bool,
    /// Camera id stamped into frame headers (default 0).
    pub camera_id: u32,
    /// Lockstep: services whose acknowledgement the camera waits for; empty = every service of
    /// `run.services` except the camera (default empty).
    pub lockstep_consumers: Vec<String>,
    /// Intrinsics for datasets without a calibration file (default none; see [`Intrinsics`]).
    pub intrinsics: Option<Intrinsics>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            source: String::new(),
            pipe_stall_ms: 1000,
            format: PixelChoice::Native,
            publish_depth: false,
            speed: 1.0,
            rate_hz: 30.0,
            depth_factor: 5000.0,
            max_time_diff: 0.02,
            kitti_color: false,
            camera_id: 0,
            lockstep_consumers: Vec::new(),
            intrinsics: None,
        }
    }
}

impl CameraConfig {
    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(crate::invalid(
                    origin,
                    key,
                    v,
                    "must be finite and positive",
                ))
            }
        };
        if !self.source.is_empty()
            && !self.source.starts_with(PIPE_PREFIX)
            && !self.source.starts_with(V4L2_PREFIX)
        {
            return Err(crate::invalid(
                origin,
                "camera.source",
                &self.source,
                "expected empty (the dataset), pipe:WIDTHxHEIGHT@FPS:rgb24|gray8[:PATH] or \
                 v4l2:DEVICE[:yuyv|mjpeg]",
            ));
        }
        if self.pipe_stall_ms == 0 {
            return Err(crate::invalid(
                origin,
                "camera.pipe_stall_ms",
                0,
                "must be >= 1",
            ));
        }
        positive("camera.speed", self.speed)?;
        positive("camera.rate_hz", self.rate_hz)?;
        positive("camera.depth_factor", self.depth_factor)?;
        positive("camera.max_time_diff", self.max_time_diff)?;
        for s in &self.lockstep_consumers {
            if !matches!(s.as_str(), "depth" | "slam" | "adapt") {
                return Err(crate::invalid(
                    origin,
                    "camera.lockstep_consumers",
                    s,
                    "expected depth, slam or adapt",
                ));
            }
        }
        if let Some(k) = &self.intrinsics {
            positive("camera.intrinsics.fx", k.fx)?;
            positive("camera.intrinsics.fy", k.fy)?;
            if k.width == 0 || k.height == 0 {
                return Err(crate::invalid(
                    origin,
                    "camera.intrinsics.width",
                    format!("{}x{}", k.width, k.height),
                    "image size must be positive",
                ));
            }
            if !(0.0..=k.width as f64).contains(&k.cx) {
                return Err(crate::invalid(
                    origin,
                    "camera.intrinsics.cx",
                    k.cx,
                    "outside the image",
                ));
            }
            if !(0.0..=k.height as f64).contains(&k.cy) {
                return Err(crate::invalid(
                    origin,
                    "camera.intrinsics.cy",
                    k.cy,
                    "outside the image",
                ));
            }
            for (key, v) in [
                ("camera.intrinsics.k1", k.k1),
                ("camera.intrinsics.k2", k.k2),
                ("camera.intrinsics.p1", k.p1),
                ("camera.intrinsics.p2", k.p2),
                ("camera.intrinsics.k3", k.k3),
            ] {
                if !v.is_finite() {
                    return Err(crate::invalid(origin, key, v, "must be finite"));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SolConfig;

    #[test]
    fn parses_and_validates() {
        let cfg = SolConfig::from_toml_str(
            "[camera]\nformat = \"gray8\"\npublish_depth = true\nspeed = 2.0\n\
             [camera.intrinsics]\nfx = 500.0\nfy = 500.0\ncx = 320.0\ncy = 240.0\nwidth = 640\nheight = 480\n",
            Path::new("c.toml"),
        )
        .unwrap();
        assert_eq!(cfg.camera.format, PixelChoice::Gray8);
        assert!(cfg.camera.publish_depth);
        assert_eq!(cfg.camera.intrinsics.unwrap().k1, 0.0);
        let e = SolConfig::from_toml_str("[camera]\nspeed = 0\n", Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("camera.speed") && e.contains("c.toml"), "{e}");
        let e = SolConfig::from_toml_str(
            "[camera]\nlockstep_consumers = [\"camera\"]\n",
            Path::new("c.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("lockstep_consumers"), "{e}");
        assert!(SolConfig::from_toml_str("[camera]\nfps = 3\n", Path::new("c.toml")).is_err());
    }

    const K: &str = "[camera.intrinsics]\nfx = 500.0\nfy = 500.0\ncx = 320.0\ncy = 240.0\n\
                     width = 640\nheight = 480\n";

    #[test]
    fn bad_intrinsics_name_the_file_and_key() {
        let e = SolConfig::from_toml_str(&K.replace("fx = 500.0", "fx = 0.0"), Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("camera.intrinsics.fx") && e.contains("c.toml"),
            "{e}"
        );
        let e =
            SolConfig::from_toml_str(&K.replace("fy = 500.0", "fy = -1.0"), Path::new("c.toml"))
                .unwrap_err()
                .to_string();
        assert!(e.contains("camera.intrinsics.fy"), "{e}");
    }

    #[test]
    fn partial_distortion_is_rejected() {
        let e = SolConfig::from_toml_str(&format!("{K}k1 = -0.28\n"), Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("camera.intrinsics.k2") && e.contains("c.toml"),
            "{e}"
        );
        let e = SolConfig::from_toml_str(&format!("{K}k3 = 0.1\n"), Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("camera.intrinsics.k1"), "{e}");
        let ok = SolConfig::from_toml_str(
            &format!("{K}k1 = -0.28\nk2 = 0.07\np1 = 0.0\np2 = 0.0\n"),
            Path::new("c.toml"),
        )
        .unwrap();
        assert_eq!(ok.camera.intrinsics.unwrap().k1, -0.28);
        assert_eq!(ok.camera.intrinsics.unwrap().k3, 0.0);
    }
}
