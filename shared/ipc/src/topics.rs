//! Topic names (the part after `sol/<run_id>/`) shared by all services.

/// Camera frames: `FrameHeader` + `[u8]`.
pub const FRAMES: &str = "camera/frames";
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
/// Adaptation losses: `LossReport`.
pub const LOSS: &str = "adapt/loss";
/// Heartbeats of every service: `Heartbeat`.
pub const HEARTBEAT: &str = "heartbeat";
/// Supervisor ↔ services commands (Shutdown, StopLearning, EndOfStream, Ready): `Control`.
pub const CONTROL: &str = "control";
/// Lockstep acknowledgements consumer → camera: `Control { command: Ack }`.
pub const ACK: &str = "control/ack";
