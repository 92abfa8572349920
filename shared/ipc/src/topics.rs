//! Topic names (the part after `sol/<run_id>/`) shared by all services.
//!
//! Every side of a topic must open it with the same options: data topics ([`FRAMES`],
//! [`SENSOR_DEPTH`], [`DEPTH`], [`LABELS`], [`POSE`], [`KEYFRAMES`]) with
//! `TopicOptions::from_config(&cfg)` (the payload's `with_max_slice_len` may differ per
//! publisher); [`HEARTBEAT`], [`CONTROL`], [`ACK`] and [`LOSS`] with `TopicOptions::control()`;
//! [`CAMERA_INFO`] with `TopicOptions::camera_info()`.

/// Camera frames: `FrameHeader` + `[u8]`.
pub const FRAMES: &str = "camera/frames";
/// The camera's calibration (`CameraInfo`), published before the first frame and on change;
/// history 1, so a consumer that subscribes later (a restarted service) gets the last sample
/// (`sol_runtime::camera_info`).
pub const CAMERA_INFO: &str = "camera/info";
/// Dataset (sensor) depth from the camera reader in RGB-D mode: `DepthHeader` + `[f32]`.
pub const SENSOR_DEPTH: &str = "camera/depth";
/// Predicted depth: `DepthHeader` + `[f32]`.
pub const DEPTH: &str = "depth/depth";
/// Semantic labels / dynamic masks: `LabelsHeader` + `[u8]`.
pub const LABELS: &str = "depth/labels";
/// Poses: `PoseMsg`.
pub const POSE: &str = "slam/pose";
/// Keyframe bundles for adaptation: `KeyframeHeader` + `[FeatureMatch]`.
pub const KEYFRAMES: &str = "slam/keyframes";
/// Depth wanted for a frame, SLAM → depth service (realtime, `slam.depth_on_demand`): the
/// frame itself, `FrameHeader` + `[u8]`, so the request never depends on the depth service
/// having seen the frame. Opened with `TopicOptions::requests(&cfg)`.
pub const DEPTH_REQUESTS: &str = "slam/depth_requests";
/// Adaptation losses: `LossReport`.
pub const LOSS: &str = "adapt/loss";
/// Heartbeats of every service: `Heartbeat`.
pub const HEARTBEAT: &str = "heartbeat";
/// Supervisor ↔ services commands (Shutdown, StopLearning, EndOfStream, Ready): `Control`.
pub const CONTROL: &str = "control";
/// Lockstep acknowledgements consumer → camera: `Control { command: Ack }`.
pub const ACK: &str = "control/ack";
