//! The learning thread of the depth service: it owns a *training copy* of the network, turns
//! keyframe jobs into samples, runs learning steps, and hands back loss reports and refiner
//! snapshots. The inference thread never waits for it: jobs are offered with a bounded
//! `try_send` (dropped when the learner is busy) and snapshots are applied between two
//! inferences by the caller (`set_refiner_state` on R-DepthNet).

use crate::adapter::{Adapter, AdapterParams, StepReport, TrainableDepth};
use crate::sample::{PairInputs, SampleBuilder, SampleOptions};
use crate::sdd::PixelMatch;
use candle_core::Device;
use nalgebra::Isometry3;
use sol_geometry::camera::PinholeCamera;
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;

/// A network whose refiner weights can be exported for the inference copy.
pub trait SnapshotDepth: TrainableDepth {
    /// The exported refiner weights (e.g. `sol_networks::RefinerState`).
    type Snapshot: Send + 'static;
    /// Copies the current refiner weights out.
    fn snapshot(&self) -> candle_core::Result<Self::Snapshot>;
}

/// An owned keyframe pair (network resolution), as the service assembles it from its frame
/// buffer and the SLAM's keyframe event.
#[derive(Debug, Clone, Default)]
pub struct AdaptJob {
    /// Keyframe sequence number.
    pub seq_t: u64,
    /// Neighbour sequence number.
    pub seq_s: u64,
    /// Keyframe RGB8, interleaved.
    pub rgb_t: Vec<u8>,
    /// Neighbour RGB8, interleaved.
    pub rgb_s: Vec<u8>,
    /// Inference depth of the keyframe.
    pub depth_t: Vec<f32>,
    /// Inference depth of the neighbour.
    pub depth_s: Vec<f32>,
    /// Semantic classes of the keyframe (empty = none).
    pub classes_t: Vec<u8>,
    /// Instance ids of the keyframe (empty = none).
    pub instances_t: Vec<u8>,
    /// Instance ids of the neighbour (empty = none).
    pub instances_s: Vec<u8>,
    /// Matches in network-resolution pixels.
    pub matches: Vec<PixelMatch>,
    /// Neighbour camera → keyframe camera (SLAM units).
    pub t_t_from_s: Isometry3<f64>,
}

/// What the learner reports.
#[derive(Debug)]
pub enum AdaptEvent<S> {
    /// One learning step finished.
    Step {
        /// Its losses and timing.
        report: StepReport,
        /// The keyframe whose job triggered it.
        keyframe_seq: u64,
    },
    /// New refiner weights to swap into the inference network.
    Weights {
        /// Learning steps behind these weights.
        step: u64,
        /// The weights.
        snapshot: S,
    },
    /// Learning stopped (stop command); the last `Weights` are final: checkpoint them.
    Stopped {
        /// Steps done.
        steps: u64,
    },
    /// A job failed (bad input); learning continues with the next job.
    Error(String),
}

/// Settings of the learner.
#[derive(Debug, Clone)]
pub struct WorkerParams {
    /// Camera at the network resolution.
    pub camera: PinholeCamera,
    /// Optimiser, schedule and loss.
    pub adapter: AdapterParams,
    /// SDD/DCE variant.
    pub sample: SampleOptions,
    /// Learning steps per accepted job.
    pub steps_per_job: usize,
    /// Jobs waiting at most (further jobs are dropped, never block the caller).
    pub queue: usize,
    /// Jobs with fewer triangulated points are not added to the buffer.
    pub min_points: usize,
}

enum Command {
    Job(Box<AdaptJob>),
    Stop,
}

/// Handle on the learning thread.
pub struct AdaptWorker<S> {
    tx: Option<SyncSender<Command>>,
    rx: Receiver<AdaptEvent<S>>,
    handle: Option<JoinHandle<()>>,
    dropped: u64,
}

impl<S: Send + 'static> AdaptWorker<S> {
    /// Starts the thread; `make_net` builds the training copy of the network on it.
    pub fn spawn<N, F>(params: WorkerParams, make_net: F) -> std::io::Result<Self>
    where
        N: SnapshotDepth<Snapshot = S>,
        F: FnOnce() -> Result<N, String> + Send + 'static,
    {
        let (tx, job_rx) = mpsc::sync_channel(params.queue.max(1));
        let (ev_tx, rx) = mpsc::channel();
        let handle = std::thread::Builder::new()
            .name("sol-adapt".into())
            .spawn(move || learner(params, make_net, job_rx, ev_tx))?;
        Ok(Self {
            tx: Some(tx),
            rx,
            handle: Some(handle),
            dropped: 0,
        })
    }

    /// Offers a job; returns false (and counts it) when the learner is busy or gone.
    pub fn submit(&mut self, job: AdaptJob) -> bool {
        let ok = match &self.tx {
            Some(tx) => match tx.try_send(Command::Job(Box::new(job))) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => false,
            },
            None => false,
        };
        self.dropped += (!ok) as u64;
        ok
    }

    /// Jobs dropped because the learner was busy.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Asks the learner to stop learning (after its current step).
    pub fn stop(&self) {
        if let Some(tx) = &self.tx {
            // A full queue is fine: Stop is sent blocking so it is never lost.
            let _ = tx.send(Command::Stop);
        }
    }

    /// Events available now, without waiting.
    pub fn poll(&self) -> Vec<AdaptEvent<S>> {
        self.rx.try_iter().collect()
    }

    /// Waits up to `timeout` for one event.
    pub fn recv_timeout(&self, timeout: std::time::Duration) -> Option<AdaptEvent<S>> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// Closes the job queue and joins the thread; returns the remaining events.
    pub fn shutdown(mut self) -> Vec<AdaptEvent<S>> {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        self.rx.try_iter().collect()
    }
}

/// `None` for an empty optional map.
fn opt(v: &[u8]) -> Option<&[u8]> {
    (!v.is_empty()).then_some(v)
}

fn learner<N, F, S>(
    params: WorkerParams,
    make_net: F,
    jobs: Receiver<Command>,
    events: mpsc::Sender<AdaptEvent<S>>,
) where
    N: SnapshotDepth<Snapshot = S>,
    F: FnOnce() -> Result<N, String>,
{
    let setup = || -> Result<(N, Adapter, SampleBuilder), String> {
        let net = make_net()?;
        let c = &params.camera;
        let adapter = Adapter::new(
            params.adapter,
            [c.fx, c.fy, c.cx, c.cy],
            c.width as usize,
            c.height as usize,
            net.trainable_vars(),
            &Device::Cpu,
        )
        .map_err(|e| e.to_string())?;
        let builder = SampleBuilder::new(params.sample).map_err(|e| e.to_string())?;
        Ok((net, adapter, builder))
    };
    let (net, mut adapter, mut builder) = match setup() {
        Ok(x) => x,
        Err(e) => {
            let _ = events.send(AdaptEvent::Error(format!("learner setup: {e}")));
            return;
        }
    };
    while let Ok(cmd) = jobs.recv() {
        let job = match cmd {
            Command::Job(j) => j,
            Command::Stop => {
                let _ = events.send(AdaptEvent::Stopped {
                    steps: adapter.steps(),
                });
                return;
            }
        };
        let inputs = PairInputs {
            seq_t: job.seq_t,
            seq_s: job.seq_s,
            camera: &params.camera,
            rgb_t: &job.rgb_t,
            rgb_s: &job.rgb_s,
            depth_t: &job.depth_t,
            depth_s: &job.depth_s,
            classes_t: opt(&job.classes_t),
            instances_t: opt(&job.instances_t),
            instances_s: opt(&job.instances_s),
            matches: &job.matches,
            t_t_from_s: &job.t_t_from_s,
        };
        let result = builder.build(&inputs).and_then(|s| {
            if s.triangulation.accepted >= params.min_points {
                adapter.push(s)?;
            }
            Ok(())
        });
        if let Err(e) = result {
            let _ = events.send(AdaptEvent::Error(format!("keyframe {}: {e}", job.seq_t)));
            continue;
        }
        for _ in 0..params.steps_per_job {
            match adapter.step(&net) {
                Ok(Some(report)) => {
                    let _ = events.send(AdaptEvent::Step {
                        report,
                        keyframe_seq: job.seq_t,
                    });
                }
                Ok(None) => break,
                Err(e) => {
                    let _ = events.send(AdaptEvent::Error(format!("step: {e}")));
                    break;
                }
            }
        }
        if adapter.steps() > 0 {
            match net.snapshot() {
                Ok(snapshot) => {
                    let _ = events.send(AdaptEvent::Weights {
                        step: adapter.steps(),
                        snapshot,
                    });
                }
                Err(e) => {
                    let _ = events.send(AdaptEvent::Error(format!("snapshot: {e}")));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
