//! The channels of a recording: MCAP topic, schema (Foxglove's well-known JSON schemas where
//! one exists, else a small `sol.*` one) and the sol topic each is recorded from.

use sol_ipc::topics;

/// One channel of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// Camera frames as JPEG (`foxglove.CompressedImage`).
    Image,
    /// Dataset (sensor) depth, millimetres (`foxglove.RawImage`, `16UC1`).
    SensorDepth,
    /// Predicted depth, millimetres (`foxglove.RawImage`, `16UC1`).
    Depth,
    /// Dynamic masks (0 / 255) or class ids (`foxglove.RawImage`, `mono8`).
    Labels,
    /// Camera-to-world poses of tracked frames (`foxglove.PoseInFrame`, frame `world`).
    Pose,
    /// Keyframe events (`sol.Keyframe`, JSON).
    Keyframes,
    /// Adaptation loss rows (`sol.Loss`, JSON).
    Loss,
    /// Per-pose latency: camera publish → depth and → pose publish (`sol.Latency`, JSON).
    Latency,
    /// The camera's calibration (`foxglove.CameraCalibration`, frame `camera`): written
    /// once it is known, and again when it changes, so Foxglove's 3D panel can project the
    /// images and depth.
    Calibration,
}

/// Number of channels.
pub const COUNT: usize = 9;

impl Channel {
    /// Every channel, in [`Channel::index`] order.
    pub const ALL: [Channel; COUNT] = [
        Channel::Image,
        Channel::SensorDepth,
        Channel::Depth,
        Channel::Labels,
        Channel::Pose,
        Channel::Keyframes,
        Channel::Loss,
        Channel::Latency,
        Channel::Calibration,
    ];

    /// Position in [`Channel::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Short name used in counters (`recorded_<key>`) and the report.
    pub fn key(self) -> &'static str {
        match self {
            Channel::Image => "image",
            Channel::SensorDepth => "sensor_depth",
            Channel::Depth => "depth",
            Channel::Labels => "labels",
            Channel::Pose => "pose",
            Channel::Keyframes => "keyframes",
            Channel::Loss => "loss",
            Channel::Latency => "latency",
            Channel::Calibration => "calibration",
        }
    }

    /// The MCAP topic.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::Image => "/camera/image",
            Channel::SensorDepth => "/camera/depth",
            Channel::Depth => "/depth/depth",
            Channel::Labels => "/depth/labels",
            Channel::Pose => "/slam/pose",
            Channel::Keyframes => "/slam/keyframes",
            Channel::Loss => "/adapt/loss",
            Channel::Latency => "/latency",
            Channel::Calibration => "/camera/calibration",
        }
    }

    /// The sol topic the channel is recorded from (the latency rows come with the poses).
    pub fn source(self) -> &'static str {
        match self {
            Channel::Image => topics::FRAMES,
            Channel::SensorDepth => topics::SENSOR_DEPTH,
            Channel::Depth => topics::DEPTH,
            Channel::Labels => topics::LABELS,
            Channel::Pose | Channel::Latency => topics::POSE,
            Channel::Keyframes => topics::KEYFRAMES,
            Channel::Loss => topics::LOSS,
            Channel::Calibration => topics::CAMERA_INFO,
        }
    }

    /// The schema name (`foxglove.*` for Foxglove's well-known schemas).
    pub fn schema_name(self) -> &'static str {
        match self {
            Channel::Image => "foxglove.CompressedImage",
            Channel::SensorDepth | Channel::Depth | Channel::Labels => "foxglove.RawImage",
            Channel::Pose => "foxglove.PoseInFrame",
            Channel::Keyframes => "sol.Keyframe",
            Channel::Loss => "sol.Loss",
            Channel::Latency => "sol.Latency",
            Channel::Calibration => "foxglove.CameraCalibration",
        }
    }

    /// The JSON schema text (schema encoding `jsonschema`; messages are `json`).
    pub fn schema(self) -> &'static str {
        match self {
            Channel::Image => COMPRESSED_IMAGE,
            Channel::SensorDepth | Channel::Depth | Channel::Labels => RAW_IMAGE,
            Channel::Pose => POSE_IN_FRAME,
            Channel::Keyframes => KEYFRAME,
            Channel::Loss => LOSS,
            Channel::Latency => LATENCY,
            Channel::Calibration => CAMERA_CALIBRATION,
        }
    }
}

/// Schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";

/// `time` as Foxglove's schemas write it.
macro_rules! time_schema {
    () => {
        r#"{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#
    };
}

/// `foxglove.CompressedImage` (fields as in Foxglove's schema: timestamp, frame_id, data as
/// base64, format).
const COMPRESSED_IMAGE: &str = concat!(
    r#"{"title":"foxglove.CompressedImage","type":"object","properties":{"timestamp":"#,
    time_schema!(),
    r#","frame_id":{"type":"string"},"data":{"type":"string","contentEncoding":"base64"},"format":{"type":"string"}}}"#
);

/// `foxglove.RawImage` (timestamp, frame_id, width, height, encoding, step, data as base64).
const RAW_IMAGE: &str = concat!(
    r#"{"title":"foxglove.RawImage","type":"object","properties":{"timestamp":"#,
    time_schema!(),
    r#","frame_id":{"type":"string"},"width":{"type":"integer","minimum":0},"height":{"type":"integer","minimum":0},"encoding":{"type":"string"},"step":{"type":"integer","minimum":0},"data":{"type":"string","contentEncoding":"base64"}}}"#
);

/// `foxglove.PoseInFrame` (timestamp, frame_id, pose { position, orientation }).
const POSE_IN_FRAME: &str = concat!(
    r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{"timestamp":"#,
    time_schema!(),
    r#","frame_id":{"type":"string"},"pose":{"title":"foxglove.Pose","type":"object","properties":{"position":{"title":"foxglove.Vector3","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"title":"foxglove.Quaternion","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#
);

/// `sol.Keyframe`: one keyframe event of the SLAM (`KeyframeHeader`).
const KEYFRAME: &str = concat!(
    r#"{"title":"sol.Keyframe","type":"object","properties":{"timestamp":"#,
    time_schema!(),
    r#","keyframe_seq":{"type":"integer"},"neighbour_seq":{"type":"integer"},"matches":{"type":"integer"},"state":{"type":"string"},"inliers":{"type":"integer"},"reproj_rmse_px":{"type":"number"},"baseline_m":{"type":"number"}}}"#
);

/// `sol.Loss`: one adaptation step (`LossReport`) with the regression guard's check and its
/// running counts (evidence, scored, held out, expired, stale); NaN validation scores are `null`.
const LOSS: &str = concat!(
    r#"{"title":"sol.Loss","type":"object","properties":{"timestamp":"#,
    time_schema!(),
    r#","step":{"type":"integer"},"keyframe_seq":{"type":"integer"},"total":{"type":"number"},"photometric":{"type":"number"},"smoothness":{"type":"number"},"geometric":{"type":"number"},"depth":{"type":"number"},"lr":{"type":"number"},"step_ms":{"type":"number"},"guard":{"type":"integer"},"holdout":{"type":"integer"},"val_candidate":{"type":["number","null"]},"val_accepted":{"type":["number","null"]},"val_frozen":{"type":["number","null"]},"evidence":{"type":"integer"},"scored":{"type":"integer"},"held_out":{"type":"integer"},"expired":{"type":"integer"},"stale":{"type":"integer"}}}"#
);

/// `sol.Latency`: per pose, camera publish → depth publish and → pose publish, ms (`null` when
/// the recorder did not see that frame or depth).
const LATENCY: &str = concat!(
    r#"{"title":"sol.Latency","type":"object","properties":{"timestamp":"#,
    time_schema!(),
    r#","frame_seq":{"type":"integer"},"state":{"type":"string"},"frame_to_pose_ms":{"type":["number","null"]},"frame_to_depth_ms":{"type":["number","null"]}}}"#
);

/// `foxglove.CameraCalibration` (timestamp, frame_id, width, height, distortion_model, D, K,
/// R, P; K, R row-major 3×3, P row-major 3×4, as in ROS `sensor_msgs/CameraInfo`).
const CAMERA_CALIBRATION: &str = concat!(
    r#"{"title":"foxglove.CameraCalibration","type":"object","properties":{"timestamp":"#,
    time_schema!(),
    r#","frame_id":{"type":"string"},"width":{"type":"integer","minimum":0},"height":{"type":"integer","minimum":0},"distortion_model":{"type":"string"},"D":{"type":"array","items":{"type":"number"}},"K":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"R":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"P":{"type":"array","items":{"type":"number"},"minItems":12,"maxItems":12}}}"#
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_json_with_its_title_and_indices_follow_all() {
        for (i, c) in Channel::ALL.iter().enumerate() {
            assert_eq!(c.index(), i);
            let v: serde_json::Value = serde_json::from_str(c.schema()).unwrap();
            assert_eq!(v["title"], c.schema_name(), "{c:?}");
            assert_eq!(v["properties"]["timestamp"]["title"], "time", "{c:?}");
        }
    }
}
