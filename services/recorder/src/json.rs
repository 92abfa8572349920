//! JSON message bodies in Foxglove's schemas, written into buffers the caller reuses. Image
//! bytes are base64 (the schemas' `contentEncoding`), written straight into the output.

use serde::Serialize;
use std::io::Write;

/// Foxglove's `time`: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: u64,
    /// Nanoseconds, 0..1e9.
    pub nsec: u32,
}

impl Time {
    /// The time of `ns` nanoseconds.
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// Seconds (a dataset timestamp) as nanoseconds; negative and non-finite times are 0.
pub fn seconds_to_ns(s: f64) -> u64 {
    if s.is_finite() && s > 0.0 {
        (s * 1e9).round() as u64
    } else {
        0
    }
}

const BASE64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Appends the standard (padded) base64 encoding of `data` to `out`.
pub fn push_base64(out: &mut Vec<u8>, data: &[u8]) {
    out.reserve(data.len().div_ceil(3) * 4);
    let mut chunks = data.chunks_exact(3);
    for c in &mut chunks {
        let n = (u32::from(c[0]) << 16) | (u32::from(c[1]) << 8) | u32::from(c[2]);
        out.extend_from_slice(&[
            BASE64[(n >> 18) as usize & 63],
            BASE64[(n >> 12) as usize & 63],
            BASE64[(n >> 6) as usize & 63],
            BASE64[n as usize & 63],
        ]);
    }
    match *chunks.remainder() {
        [a] => {
            let n = u32::from(a) << 16;
            out.extend_from_slice(&[
                BASE64[(n >> 18) as usize & 63],
                BASE64[(n >> 12) as usize & 63],
                b'=',
                b'=',
            ]);
        }
        [a, b] => {
            let n = (u32::from(a) << 16) | (u32::from(b) << 8);
            out.extend_from_slice(&[
                BASE64[(n >> 18) as usize & 63],
                BASE64[(n >> 12) as usize & 63],
                BASE64[(n >> 6) as usize & 63],
                b'=',
            ]);
        }
        _ => {}
    }
}

fn push_time(out: &mut Vec<u8>, ns: u64) {
    let t = Time::from_ns(ns);
    // Writing into a Vec cannot fail.
    let _ = write!(out, r#""timestamp":{{"sec":{},"nsec":{}}}"#, t.sec, t.nsec);
}

/// A `foxglove.CompressedImage` of `data` in `format` (e.g. `jpeg`), replacing `out`.
pub fn compressed_image(out: &mut Vec<u8>, ns: u64, frame_id: &str, format: &str, data: &[u8]) {
    out.clear();
    out.push(b'{');
    push_time(out, ns);
    let _ = write!(
        out,
        r#","frame_id":"{frame_id}","format":"{format}","data":""#
    );
    push_base64(out, data);
    out.extend_from_slice(b"\"}");
}

/// The shape of a `foxglove.RawImage`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawShape<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Foxglove encoding, e.g. `32FC1`, `mono8`.
    pub encoding: &'a str,
    /// Bytes per row.
    pub step: u32,
}

/// A `foxglove.RawImage` of `data` (rows of `shape.step` bytes), replacing `out`.
pub fn raw_image(out: &mut Vec<u8>, ns: u64, frame_id: &str, shape: RawShape<'_>, data: &[u8]) {
    out.clear();
    out.push(b'{');
    push_time(out, ns);
    let _ = write!(
        out,
        r#","frame_id":"{frame_id}","width":{},"height":{},"encoding":"{}","step":{},"data":""#,
        shape.width, shape.height, shape.encoding, shape.step
    );
    push_base64(out, data);
    out.extend_from_slice(b"\"}");
}

/// `foxglove.Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Position.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `foxglove.PoseInFrame`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseInFrame<'a> {
    /// Timestamp.
    pub timestamp: Time,
    /// Frame of reference.
    pub frame_id: &'a str,
    /// The pose.
    pub pose: Pose,
}

impl<'a> PoseInFrame<'a> {
    /// The pose of a 3×4 row-major camera-to-world `[R | t]` in `frame_id` at `ns`; an
    /// error when the twelve numbers are not a rigid pose.
    pub fn from_3x4(
        ns: u64,
        frame_id: &'a str,
        m: &[f64; 12],
    ) -> Result<Self, sol_geometry::PoseBlockError> {
        let iso = sol_geometry::matrix3x4::isometry_from_3x4(m)?;
        let (t, q) = (iso.translation.vector, iso.rotation);
        Ok(Self {
            timestamp: Time::from_ns(ns),
            frame_id,
            pose: Pose {
                position: Vector3 {
                    x: t.x,
                    y: t.y,
                    z: t.z,
                },
                orientation: Quaternion {
                    x: q.i,
                    y: q.j,
                    z: q.k,
                    w: q.w,
                },
            },
        })
    }
}

/// `foxglove.CameraCalibration` of a pinhole camera with radial-tangential distortion
/// (`plumb_bob`, D = k1 k2 p1 p2 k3) or none (D all 0, still `plumb_bob`, which Foxglove
/// reads as undistorted).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CameraCalibration<'a> {
    /// When it applies from.
    pub timestamp: Time,
    /// The frame of the images it calibrates.
    pub frame_id: &'a str,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Distortion model name.
    pub distortion_model: &'a str,
    /// Distortion coefficients.
    #[serde(rename = "D")]
    pub d: [f64; 5],
    /// Intrinsic matrix, row-major 3×3.
    #[serde(rename = "K")]
    pub k: [f64; 9],
    /// Rectification rotation, row-major 3×3 (identity: a monocular camera).
    #[serde(rename = "R")]
    pub r: [f64; 9],
    /// Projection matrix, row-major 3×4 (`[K | 0]`).
    #[serde(rename = "P")]
    pub p: [f64; 12],
}

impl<'a> CameraCalibration<'a> {
    /// The calibration of `info` in `frame_id` at `ns`.
    pub fn of(ns: u64, frame_id: &'a str, info: &sol_messages::CameraInfo) -> Self {
        let (fx, fy, cx, cy) = (info.fx, info.fy, info.cx, info.cy);
        Self {
            timestamp: Time::from_ns(ns),
            frame_id,
            width: info.width,
            height: info.height,
            distortion_model: "plumb_bob",
            d: info.distortion,
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        }
    }
}

/// Serialises `value` into `out`, replacing it.
pub fn to_buffer<T: Serialize>(out: &mut Vec<u8>, value: &T) -> Result<(), serde_json::Error> {
    out.clear();
    serde_json::to_writer(out, value)
}

/// A finite number, or `None` (JSON `null`) for NaN and infinities.
pub fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b64(s: &[u8]) -> String {
        let mut v = Vec::new();
        push_base64(&mut v, s);
        String::from_utf8(v).unwrap()
    }

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (plain, enc) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(b64(plain.as_bytes()), enc);
        }
        assert_eq!(b64(&[0xff, 0xfe, 0x00]), "//4A");
    }

    #[test]
    fn images_are_valid_json_in_foxglove_fields() {
        let mut out = Vec::new();
        compressed_image(&mut out, 1_500_000_001, "camera", "jpeg", b"foo");
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["timestamp"]["sec"], 1);
        assert_eq!(v["timestamp"]["nsec"], 500_000_001);
        assert_eq!(
            (v["format"].as_str(), v["data"].as_str()),
            (Some("jpeg"), Some("Zm9v"))
        );
        let shape = RawShape {
            width: 2,
            height: 1,
            encoding: "32FC1",
            step: 8,
        };
        raw_image(&mut out, 0, "camera", shape, &[0; 8]);
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(
            (v["width"].as_u64(), v["step"].as_u64()),
            (Some(2), Some(8))
        );
        assert_eq!(v["encoding"], "32FC1");
        assert_eq!(v["frame_id"], "camera");
    }

    #[test]
    fn pose_of_a_rotation_about_z_has_its_quaternion() {
        let (s, c) = (0.5f64.sin(), 0.5f64.cos());
        let m = [c, -s, 0.0, 1.0, s, c, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0];
        let p = PoseInFrame::from_3x4(0, "world", &m).unwrap();
        let q = p.pose.orientation;
        assert!((q.z - 0.25f64.sin()).abs() < 1e-12 && (q.w - 0.25f64.cos()).abs() < 1e-12);
        assert_eq!((p.pose.position.x, p.pose.position.z), (1.0, 3.0));
        assert_eq!(seconds_to_ns(1.25), 1_250_000_000);
        assert_eq!(seconds_to_ns(-1.0), 0);
        assert_eq!(finite(f64::NAN), None);
    }
}
