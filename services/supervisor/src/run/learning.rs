//! Runtime stop-learning rule: loss reports from the adaptation are fed to `sol-adapt`'s
//! `LearningMonitor` (StopRule + `loss.csv`); when it decides to stop, the supervisor sends
//! `Control { StopLearning }` to the depth service.

use serde_json::{json, Value};
use sol_adapt::monitor::{LearningMonitor, LossRow};
use sol_adapt::stop::StopParams;
use sol_ipc::{topics, IpcNode, MsgSubscriber, TopicOptions};
use sol_messages::LossReport;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// Loss subscriber + stop rule.
pub struct Learning {
    sub: MsgSubscriber<LossReport>,
    monitor: LearningMonitor<BufWriter<File>>,
    reports: u64,
    stop_sent_at: Option<u64>,
}

impl Learning {
    /// Subscribes to the loss topic and creates `<out>/loss.csv`.
    pub fn new(
        node: &IpcNode,
        cfg: &sol_config::SolConfig,
        out_dir: &Path,
    ) -> anyhow::Result<Self> {
        let sub = node.msg_subscriber(topics::LOSS, &TopicOptions::control())?;
        let monitor =
            LearningMonitor::create(&out_dir.join("loss.csv"), StopParams::from(&cfg.adapt.stop))?;
        Ok(Self {
            sub,
            monitor,
            reports: 0,
            stop_sent_at: None,
        })
    }

    /// Drains loss reports; returns `Some(step)` once when the rule says stop.
    pub fn poll(&mut self) -> anyhow::Result<Option<u64>> {
        let mut stop = None;
        while let Some(r) = self.sub.try_recv()? {
            self.reports += 1;
            let row = LossRow {
                step: r.step,
                total: r.total,
                photometric: r.photometric,
                smoothness: r.smoothness,
                geometric: r.geometric,
                depth: r.depth,
                lr: r.lr,
                step_ms: r.step_ms,
                keyframe_seq: r.keyframe_seq,
            };
            let d = self.monitor.on_loss(&row)?;
            if d.stop && self.stop_sent_at.is_none() {
                self.stop_sent_at = Some(r.step);
                stop = Some(r.step);
            }
        }
        Ok(stop)
    }

    /// Summary for the report.
    pub fn summary(&self) -> Value {
        json!({
            "loss_reports": self.reports,
            "stop_learning_sent_at_step": self.stop_sent_at,
            "stopped_at_step": self.monitor.stopped_at(),
            "step_time_ms_median_p90": self.monitor.step_time_ms(),
        })
    }
}
