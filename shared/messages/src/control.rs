//! Supervision topics: heartbeats and control commands.

use crate::impl_header;
use iceoryx2::prelude::ZeroCopySend;

/// Which service a message comes from or is meant for.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, ZeroCopySend)]
#[type_name("sol::ServiceKind")]
pub enum ServiceKind {
    /// Everyone (broadcast target).
    #[default]
    Any = 0,
    /// The `sol run` supervisor.
    Supervisor = 1,
    /// Camera reader.
    Camera = 2,
    /// Depth / segmentation inference (and adaptation).
    Depth = 3,
    /// Pseudo RGB-D SLAM.
    Slam = 4,
    /// Stand-alone adaptation process, if split from depth.
    Adapt = 5,
    /// Test or benchmark tools.
    Tool = 6,
    /// The MCAP recorder (`sol run --record`): a consumer of every data topic that no
    /// publisher waits for (not a lockstep consumer).
    Recorder = 7,
}

impl ServiceKind {
    /// Short lowercase name used in file names, binary names and topics.
    pub fn name(self) -> &'static str {
        match self {
            ServiceKind::Any => "any",
            ServiceKind::Supervisor => "supervisor",
            ServiceKind::Camera => "camera",
            ServiceKind::Depth => "depth",
            ServiceKind::Slam => "slam",
            ServiceKind::Adapt => "adapt",
            ServiceKind::Tool => "tool",
            ServiceKind::Recorder => "recorder",
        }
    }

    /// Parses [`ServiceKind::name`] back.
    pub fn from_name(name: &str) -> Option<Self> {
        [
            ServiceKind::Any,
            ServiceKind::Supervisor,
            ServiceKind::Camera,
            ServiceKind::Depth,
            ServiceKind::Slam,
            ServiceKind::Adapt,
            ServiceKind::Tool,
            ServiceKind::Recorder,
        ]
        .into_iter()
        .find(|k| k.name() == name)
    }

    /// Whether a control message addressed to `target` concerns `self`.
    pub fn is_addressed_by(self, target: ServiceKind) -> bool {
        target == ServiceKind::Any || target == self
    }
}

/// Liveness signal every service sends periodically (fixed size).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("sol::Heartbeat")]
pub struct Heartbeat {
    /// Increments with every heartbeat of this process.
    pub counter: u64,
    /// CLOCK_MONOTONIC ns when the heartbeat was made.
    pub time_ns: u64,
    /// Last sequence number the service finished ([`crate::NO_SEQ`] if none yet).
    pub last_seq: u64,
    /// CLOCK_MONOTONIC ns at publish (stamped by the transport).
    pub publish_ns: u64,
    /// Random id of the publisher instance (stamped by the transport).
    pub origin: u64,
    /// Sending service.
    pub service: ServiceKind,
    /// OS process id of the sender.
    pub pid: u32,
    /// Turns of the service's main loop so far (each call of its `running()` check, each unit
    /// of work in a long loop, each retry while a full subscriber holds a publish back): the
    /// supervisor's progress watchdog sees a hung main loop when this stops moving while a
    /// frame waits for the service. 0 until the main loop starts.
    pub progress: u64,
    /// Where the service is in its life ([`ServicePhase`]).
    pub phase: ServicePhase,
    /// Explicit padding, keep 0.
    pub reserved: u32,
}
impl_header!(Heartbeat, counter);

/// The life phase a service reports in its heartbeats: the supervisor watches a main loop's
/// progress only in [`ServicePhase::Running`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("sol::ServicePhase")]
pub enum ServicePhase {
    /// Started, main loop not begun yet (loading models, maps, opening the dataset).
    #[default]
    Starting = 0,
    /// In its main loop.
    Running = 1,
    /// Main loop over (shutdown requested or stream finished): finishing, checkpointing.
    Stopping = 2,
}

impl ServicePhase {
    /// Parses the number stored by [`ServicePhase`] `as u32` (unknown values are `Starting`).
    pub fn from_u32(v: u32) -> Self {
        match v {
            1 => ServicePhase::Running,
            2 => ServicePhase::Stopping,
            _ => ServicePhase::Starting,
        }
    }
}

/// What a [`Control`] asks for or reports.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("sol::ControlCommand")]
pub enum ControlCommand {
    /// No-op (default value of a fresh loan).
    #[default]
    Nop = 0,
    /// Stop and exit cleanly (supervisor → services).
    Shutdown = 1,
    /// Freeze the network weights (supervisor's stop rule → depth/adapt).
    StopLearning = 2,
    /// A consumer finished frame `arg` (lockstep pacing; consumer → camera).
    Ack = 3,
    /// The camera published its last frame, `arg` = its seq (camera → supervisor).
    EndOfStream = 4,
    /// A service finished its start-up and is ready (service → supervisor), `arg` = pid.
    Ready = 5,
}

/// A command or notification between services (fixed size).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("sol::Control")]
pub struct Control {
    /// Command argument (frame seq for `Ack` / `EndOfStream`).
    pub arg: u64,
    /// CLOCK_MONOTONIC ns at publish (stamped by the transport).
    pub publish_ns: u64,
    /// Random id of the publisher instance (stamped by the transport).
    pub origin: u64,
    /// The command.
    pub command: ControlCommand,
    /// Who it is for ([`ServiceKind::Any`] = everyone).
    pub target: ServiceKind,
    /// Who sent it.
    pub sender: ServiceKind,
    /// Explicit padding, keep 0.
    pub reserved: u32,
}
impl_header!(Control, arg);

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{offset_of, size_of};

    #[test]
    fn layouts_have_no_implicit_padding() {
        assert_eq!(size_of::<ServiceKind>(), 4);
        assert_eq!(size_of::<Heartbeat>(), 64);
        assert_eq!(offset_of!(Heartbeat, pid), 44);
        assert_eq!(offset_of!(Heartbeat, reserved), 60);
        assert_eq!(size_of::<Control>(), 40);
        assert_eq!(offset_of!(Control, reserved), 36);
    }

    #[test]
    fn service_names_round_trip() {
        for k in [ServiceKind::Camera, ServiceKind::Depth, ServiceKind::Slam] {
            assert_eq!(ServiceKind::from_name(k.name()), Some(k));
        }
        assert_eq!(ServiceKind::from_name("nope"), None);
        assert!(ServiceKind::Depth.is_addressed_by(ServiceKind::Any));
        assert!(!ServiceKind::Depth.is_addressed_by(ServiceKind::Slam));
    }
}
