//! The camera's calibration over the wire (`topics::CAMERA_INFO`, [`CameraInfo`]).
//!
//! The camera publishes the calibration before its first frame ([`CameraInfoPublisher`]); the
//! topic keeps the last sample (history 1), and iceoryx2 hands the history to a subscriber that
//! appeared later only when the publisher updates its connections, so the camera calls
//! [`CameraInfoPublisher::refresh`] in each of its waits. A consumer takes its camera only from
//! here: [`CameraInfoWatch::wait`] at start-up (also after a restart), then
//! [`CameraInfoWatch::poll_change`] to notice a calibration that changed mid-run.

use crate::service::ServiceContext;
use sol_ipc::topics;
use sol_ipc::IpcError;
use sol_ipc::IpcNode;
use sol_ipc::TopicOptions;
use sol_ipc::{MsgPublisher, MsgSubscriber};
use sol_messages::{CameraInfo, Header};
use std::time::{Duration, Instant};

/// How often a waiting consumer looks for the calibration: history arrives without an event.
const WAIT_POLL: Duration = Duration::from_millis(10);

/// The camera's side: publishes a calibration when it is new or changed, and hands the last one
/// to late subscribers.
pub struct CameraInfoPublisher {
    port: MsgPublisher<CameraInfo>,
    last: Option<CameraInfo>,
}

impl CameraInfoPublisher {
    /// Opens the publisher on `topics::CAMERA_INFO`.
    pub fn new(node: &IpcNode) -> Result<Self, IpcError> {
        Ok(Self {
            port: node.msg_publisher(topics::CAMERA_INFO, &TopicOptions::camera_info())?,
            last: None,
        })
    }

    /// Publishes `info` unless it is the calibration published last
    /// ([`CameraInfo::same_calibration`]); the version is the previous one + 1 (1 for the
    /// first). Returns whether a sample was sent.
    pub fn publish(&mut self, mut info: CameraInfo) -> Result<bool, IpcError> {
        if let Some(last) = &self.last {
            if last.same_calibration(&info) {
                return Ok(false);
            }
        }
        info.version = self.last.map_or(1, |l| l.version + 1);
        // As the transport stamps it, so `current` names the sample the consumers got.
        info.set_origin(self.port.origin());
        self.port.send(info)?;
        self.last = Some(info);
        Ok(true)
    }

    /// Delivers the last calibration to subscribers that appeared since the last call (cheap
    /// when none did): call it in every wait of the camera's loop.
    pub fn refresh(&self) -> Result<(), IpcError> {
        self.port.update_connections()
    }

    /// The calibration published last.
    pub fn current(&self) -> Option<&CameraInfo> {
        self.last.as_ref()
    }

    /// Number of subscribers attached.
    pub fn subscriber_count(&self) -> usize {
        self.port.subscriber_count()
    }
}

/// A consumer's side: the calibration it started with, and the topic to notice changes on.
pub struct CameraInfoWatch {
    sub: MsgSubscriber<CameraInfo>,
    current: CameraInfo,
}

impl CameraInfoWatch {
    /// Subscribes and waits (turning the service's main loop, so heartbeats, progress and
    /// shutdown go on) until the camera's calibration arrives. `Ok(None)` when the service is
    /// asked to stop first; [`IpcError::Timeout`] naming the topic after `timeout`.
    pub fn wait(ctx: &mut ServiceContext, timeout: Duration) -> Result<Option<Self>, IpcError> {
        let mut sub = ctx
            .node
            .msg_subscriber::<CameraInfo>(topics::CAMERA_INFO, &TopicOptions::camera_info())?;
        let start = Instant::now();
        loop {
            if !ctx.running() {
                return Ok(None);
            }
            if let Some(info) = sub.recv_timeout(WAIT_POLL)? {
                tracing::info!(
                    waited_ms = start.elapsed().as_millis() as u64,
                    ?info,
                    "camera calibration received"
                );
                return Ok(Some(Self { sub, current: info }));
            }
            if start.elapsed() >= timeout {
                return Err(IpcError::Timeout {
                    topic: sub.topic().to_string(),
                    what: "the camera's calibration (CameraInfo; is the camera service running?)"
                        .to_string(),
                    waited_ms: start.elapsed().as_millis() as u64,
                });
            }
        }
    }

    /// The calibration received at start-up.
    pub fn info(&self) -> &CameraInfo {
        &self.current
    }

    /// Takes the samples that came since the last call; returns the newest one that describes
    /// a calibration other than [`Self::info`] (a restarted camera announcing the same
    /// calibration again is no change). What to do with a change is the caller's decision;
    /// [`Self::info`] stays the start-up calibration.
    pub fn poll_change(&mut self) -> Result<Option<CameraInfo>, IpcError> {
        let mut changed = None;
        while let Some(info) = self.sub.try_recv()? {
            if !info.same_calibration(&self.current) {
                changed = Some(info);
            }
        }
        Ok(changed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sol_ipc::{new_run_id, IpcNode};

    fn sample(fx: f64) -> CameraInfo {
        CameraInfo {
            fx,
            fy: fx,
            cx: 320.0,
            cy: 240.0,
            width: 640,
            height: 480,
            ..Default::default()
        }
    }

    /// A subscriber created after the only publish gets that sample once the publisher
    /// refreshes its connections (iceoryx2 history), and only then.
    #[test]
    fn late_subscriber_gets_the_last_calibration_after_a_refresh() {
        let run = new_run_id();
        let cam = IpcNode::new(&run, "camera").unwrap();
        let mut publisher = CameraInfoPublisher::new(&cam).unwrap();
        assert!(publisher.publish(sample(500.0)).unwrap());
        assert!(
            !publisher.publish(sample(500.0)).unwrap(),
            "same calibration"
        );
        assert!(publisher.publish(sample(510.0)).unwrap(), "changed");
        assert_eq!(publisher.current().unwrap().version, 2);

        let slam = IpcNode::new(&run, "slam").unwrap();
        let mut sub = slam
            .msg_subscriber::<CameraInfo>(topics::CAMERA_INFO, &TopicOptions::camera_info())
            .unwrap();
        assert!(sub.try_recv().unwrap().is_none(), "history before refresh");
        publisher.refresh().unwrap();
        let got = sub.recv_timeout(Duration::from_millis(200)).unwrap();
        let got = got.expect("history after refresh");
        assert_eq!(got.fx, 510.0);
        assert_eq!(got.version, 2);
        assert_eq!(got.origin, publisher.current().unwrap().origin);

        // A restarted camera (new publisher, new origin) with the same calibration is no
        // change to a watcher; a different one is.
        let mut watch = CameraInfoWatch { sub, current: got };
        let cam2 = IpcNode::new(&run, "camera2").unwrap();
        let mut restarted = CameraInfoPublisher::new(&cam2).unwrap();
        restarted.publish(sample(510.0)).unwrap();
        assert!(watch.poll_change().unwrap().is_none());
        publisher.publish(sample(520.0)).unwrap();
        let change = watch.poll_change().unwrap().expect("changed calibration");
        assert_eq!(change.fx, 520.0);
        assert_eq!(watch.info().fx, 510.0);
    }
}
