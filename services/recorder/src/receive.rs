//! The recorder's subscriptions: one per recorded sol topic, opened with the same options as
//! every other side of it. The receive loop only copies samples out of shared memory into
//! the writer's queue ([`crate::sink`]), so a publisher never waits on the encoding.

use crate::channels::{Channel, COUNT};
use crate::json;
use crate::sink::{self, Item, LatencyRow, Sink};
use sol_ipc::{topics, IpcError, IpcNode, MsgSubscriber, Subscriber, TopicOptions};
use sol_messages::{
    CameraInfo, DepthHeader, FeatureMatch, FrameHeader, KeyframeHeader, LabelsHeader, LossReport,
    PoseMsg,
};
use std::time::Duration;

/// Frames remembered for the latency rows (publish times by sequence number).
const RECENT: usize = 64;

/// Publish times of recent frames and of their depth maps, by frame sequence number.
#[derive(Debug, Clone)]
struct Recent {
    slots: [(u64, u64, u64); RECENT],
}

impl Recent {
    fn new() -> Self {
        Self {
            slots: [(u64::MAX, 0, 0); RECENT],
        }
    }

    fn slot(&mut self, seq: u64) -> &mut (u64, u64, u64) {
        &mut self.slots[(seq % RECENT as u64) as usize]
    }

    fn frame(&mut self, seq: u64, publish_ns: u64) {
        *self.slot(seq) = (seq, publish_ns, 0);
    }

    fn depth(&mut self, seq: u64, publish_ns: u64) {
        let s = self.slot(seq);
        if s.0 == seq {
            s.2 = publish_ns;
        }
    }

    /// `(frame publish, depth publish)` of `seq` if still remembered (0 = not seen).
    fn get(&self, seq: u64) -> Option<(u64, u64)> {
        let s = self.slots[(seq % RECENT as u64) as usize];
        (s.0 == seq).then_some((s.1, s.2))
    }
}

/// The recorder's subscribers and what it has received.
pub struct Ports {
    frames: Subscriber<FrameHeader, u8>,
    sensor_depth: Subscriber<DepthHeader, f32>,
    depth: Subscriber<DepthHeader, f32>,
    labels: Subscriber<LabelsHeader, u8>,
    pose: MsgSubscriber<PoseMsg>,
    keyframes: Subscriber<KeyframeHeader, FeatureMatch>,
    loss: MsgSubscriber<LossReport>,
    calibration: MsgSubscriber<CameraInfo>,
    /// A calibration received before any frame: written with the first frame's time, so
    /// it lies on the recording's time line (Foxglove applies the latest one before a frame).
    calibration_pending: Option<CameraInfo>,
    /// The last calibration written (a restarted camera announcing it again is no change).
    calibration_written: Option<CameraInfo>,
    /// Calibrations received and not written: the one written last announced again, or one
    /// replaced by a newer one before the first frame.
    calibration_repeats: u64,
    /// Samples received per channel (the latency channel counts poses).
    received: [u64; COUNT],
    /// Poses without a pose (not tracked): received, not written on the pose channel.
    untracked: u64,
    recent: Recent,
    /// Dataset time of the newest frame (the log time of loss rows), ns.
    newest_frame_ns: u64,
    newest_frame_seq: Option<u64>,
}

impl Ports {
    /// Subscribes to every recorded topic with the options `data` / `events` of the run; the
    /// frames last, so a camera waiting for its consumers starts only once the rest is open.
    pub fn open(
        node: &IpcNode,
        data: TopicOptions,
        events: TopicOptions,
    ) -> Result<Self, IpcError> {
        let sensor_depth = node.subscriber(topics::SENSOR_DEPTH, &data)?;
        let depth = node.subscriber(topics::DEPTH, &data)?;
        let labels = node.subscriber(topics::LABELS, &data)?;
        let pose = node.msg_subscriber(topics::POSE, &data)?;
        let keyframes = node.subscriber(topics::KEYFRAMES, &events)?;
        let loss = node.msg_subscriber(topics::LOSS, &TopicOptions::control())?;
        let calibration = node.msg_subscriber(topics::CAMERA_INFO, &TopicOptions::camera_info())?;
        let frames = node.subscriber(topics::FRAMES, &data)?;
        Ok(Self {
            frames,
            sensor_depth,
            depth,
            labels,
            pose,
            keyframes,
            loss,
            calibration,
            calibration_pending: None,
            calibration_written: None,
            calibration_repeats: 0,
            received: [0; COUNT],
            untracked: 0,
            recent: Recent::new(),
            newest_frame_ns: 0,
            newest_frame_seq: None,
        })
    }

    /// Samples received on `c`.
    pub fn received(&self, c: Channel) -> u64 {
        self.received[c.index()]
    }

    /// Poses received for frames that were not tracked (not on the pose channel).
    pub fn untracked(&self) -> u64 {
        self.untracked
    }

    /// Calibrations received but not written (repeats of the one written, or superseded).
    pub fn calibration_repeats(&self) -> u64 {
        self.calibration_repeats
    }

    /// The newest frame received.
    pub fn newest_frame_seq(&self) -> Option<u64> {
        self.newest_frame_seq
    }

    /// Waits up to `wait` for a frame, then takes everything queued on every topic, frames
    /// first (the latency rows look their frame up), and hands it to `sink`. Returns the
    /// samples taken.
    pub fn drain(&mut self, sink: &Sink, wait: Duration) -> Result<usize, IpcError> {
        let mut next = self.frames.recv_timeout(wait)?;
        let mut n = self.take_calibration()?;
        while let Some(f) = next {
            let h = *f.header();
            let mut pixels = sink.buffer();
            pack_rows(&h, f.payload(), &mut pixels);
            drop(f);
            self.recent.frame(h.seq, h.publish_ns);
            self.newest_frame_ns = json::seconds_to_ns(h.dataset_time_s);
            self.newest_frame_seq = Some(self.newest_frame_seq.map_or(h.seq, |s| s.max(h.seq)));
            self.count(Channel::Image);
            sink.push(Item::Frame(h, pixels));
            self.write_calibration(sink);
            n += 1;
            next = self.frames.try_recv()?;
        }
        for (sub, c) in [
            (&mut self.sensor_depth, Channel::SensorDepth),
            (&mut self.depth, Channel::Depth),
        ] {
            while let Some(d) = sub.try_recv()? {
                let h = *d.header();
                let mut bytes = sink.buffer();
                crate::sink::depth_to_mm_bytes(d.payload(), &mut bytes);
                drop(d);
                if c == Channel::Depth {
                    self.recent.depth(h.frame_seq, h.publish_ns);
                }
                self.received[c.index()] += 1;
                sink.push(Item::Depth(c, h, bytes));
                n += 1;
            }
        }
        while let Some(l) = self.labels.try_recv()? {
            let h = *l.header();
            let mut bytes = sink.buffer();
            bytes.extend_from_slice(l.payload());
            drop(l);
            sink::label_pixels_for_viewing(h.kind, &mut bytes);
            self.count(Channel::Labels);
            sink.push(Item::Labels(h, bytes));
            n += 1;
        }
        while let Some(p) = self.pose.try_recv()? {
            self.on_pose(sink, p);
            n += 1;
        }
        while let Some(k) = self.keyframes.try_recv()? {
            let h = *k.header();
            drop(k);
            self.count(Channel::Keyframes);
            sink.push(Item::Keyframe(h));
            n += 1;
        }
        while let Some(l) = self.loss.try_recv()? {
            self.count(Channel::Loss);
            sink.push(Item::Loss(l, self.newest_frame_ns));
            n += 1;
        }
        n += self.take_calibration()?;
        self.write_calibration(sink);
        Ok(n)
    }

    /// Takes the calibrations received; the newest becomes the pending one.
    fn take_calibration(&mut self) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(info) = self.calibration.try_recv()? {
            self.count(Channel::Calibration);
            if self.calibration_pending.replace(info).is_some() {
                self.calibration_repeats += 1;
            }
            n += 1;
        }
        Ok(n)
    }

    /// Hands a pending calibration to `sink` once a frame gave it a time, unless it is the
    /// calibration written last.
    fn write_calibration(&mut self, sink: &Sink) {
        if self.newest_frame_seq.is_none() {
            return;
        }
        let Some(info) = self.calibration_pending.take() else {
            return;
        };
        if self
            .calibration_written
            .is_some_and(|w| w.same_calibration(&info))
        {
            self.calibration_repeats += 1;
            return;
        }
        if sink.push(Item::Calibration(Box::new(info), self.newest_frame_ns)) {
            self.calibration_written = Some(info);
        } else {
            // The queue was full (counted as a drop): try again on the next turn.
            self.calibration_pending = Some(info);
        }
    }

    fn count(&mut self, c: Channel) {
        self.received[c.index()] += 1;
    }

    fn on_pose(&mut self, sink: &Sink, p: PoseMsg) {
        self.count(Channel::Pose);
        self.count(Channel::Latency);
        let seen = self.recent.get(p.frame_seq);
        let ms = |from: u64, to: u64| (from > 0 && to >= from).then(|| (to - from) as f64 / 1e6);
        let row = LatencyRow {
            timestamp: json::Time::from_ns(json::seconds_to_ns(p.dataset_time_s)),
            frame_seq: p.frame_seq,
            state: sink::state_name(p.state),
            frame_to_pose_ms: seen.and_then(|(f, _)| ms(f, p.publish_ns)),
            frame_to_depth_ms: seen.and_then(|(f, d)| ms(f, d)),
        };
        if p.state.has_pose() {
            sink.push(Item::Pose(p));
        } else {
            self.untracked += 1;
        }
        sink.push(Item::Latency(row));
    }
}

/// Copies a frame's rows into `out` without the stride padding (`width × channels` bytes per
/// row); a payload shorter than the header says is copied as far as it goes.
pub fn pack_rows(h: &FrameHeader, payload: &[u8], out: &mut Vec<u8>) {
    out.clear();
    let row = h.width as usize * h.format.channels();
    let stride = (h.stride as usize).max(row);
    if stride == row {
        out.extend_from_slice(&payload[..payload.len().min(row * h.height as usize)]);
        return;
    }
    for r in payload.chunks(stride).take(h.height as usize) {
        out.extend_from_slice(&r[..r.len().min(row)]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sol_messages::PixelFormat;

    #[test]
    fn rows_are_packed_without_their_padding() {
        let h = FrameHeader {
            width: 2,
            height: 2,
            stride: 4,
            format: PixelFormat::Gray8,
            ..Default::default()
        };
        let mut out = Vec::new();
        pack_rows(&h, &[1, 2, 0, 0, 3, 4, 0, 0], &mut out);
        assert_eq!(out, [1, 2, 3, 4]);
        let packed = FrameHeader { stride: 2, ..h };
        pack_rows(&packed, &[5, 6, 7, 8], &mut out);
        assert_eq!(out, [5, 6, 7, 8]);
    }

    #[test]
    fn recent_frames_are_found_by_seq_until_overwritten() {
        let mut r = Recent::new();
        r.frame(3, 100);
        r.depth(3, 150);
        assert_eq!(r.get(3), Some((100, 150)));
        r.frame(3 + RECENT as u64, 200);
        assert_eq!(r.get(3), None);
        r.depth(3, 999);
        assert_eq!(r.get(3 + RECENT as u64), Some((200, 0)));
    }
}
