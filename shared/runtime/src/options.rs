//! Topic options a run configuration asks for (`[ipc]`, `run.mode`).
//!
//! The transport (`sol_ipc::TopicOptions`) knows nothing of the configuration; these are the
//! one place that reads it for topic settings.

use sol_config::ipc::DeliveryChoice;
use sol_config::run::RunMode;
use sol_config::SolConfig;
use sol_ipc::{DeliveryMode, TopicOptions};

/// The data-topic mode a configuration asks for (`[ipc] delivery`, `auto` follows `run.mode`).
pub fn delivery(cfg: &SolConfig) -> DeliveryMode {
    match (cfg.ipc.delivery, cfg.run.mode) {
        (DeliveryChoice::Latest, _) | (DeliveryChoice::Auto, RunMode::Realtime) => {
            DeliveryMode::Latest
        }
        (DeliveryChoice::Lossless, _) | (DeliveryChoice::Auto, RunMode::Lockstep) => {
            DeliveryMode::Lossless {
                buffer: cfg.ipc.lossless_buffer,
            }
        }
    }
}

/// Data-topic options (frames, depth, labels, poses) from a configuration.
pub fn data(cfg: &SolConfig) -> TopicOptions {
    TopicOptions {
        max_subscribers: cfg.ipc.max_subscribers,
        ..TopicOptions::new(delivery(cfg))
    }
}

/// Options of the depth-request topic ([`TopicOptions::requests`] of the data options).
pub fn requests(cfg: &SolConfig) -> TopicOptions {
    TopicOptions::requests(data(cfg))
}

/// Options of an event topic such as keyframes ([`TopicOptions::events`] of the data options).
pub fn events(cfg: &SolConfig) -> TopicOptions {
    TopicOptions::events(data(cfg))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delivery_follows_the_run_mode_unless_set() {
        let p = std::path::Path::new("t.toml");
        let lockstep = SolConfig::from_toml_str("[run]\nmode = \"lockstep\"\n", p).unwrap();
        let realtime = SolConfig::from_toml_str("[run]\nmode = \"realtime\"\n", p).unwrap();
        assert!(matches!(delivery(&lockstep), DeliveryMode::Lossless { .. }));
        assert_eq!(delivery(&realtime), DeliveryMode::Latest);
        assert_eq!(
            events(&realtime).mode,
            DeliveryMode::Queue { buffer: 8 },
            "realtime events queue instead of keeping only the newest"
        );
        assert_eq!(events(&lockstep).mode, data(&lockstep).mode);
        assert_eq!(requests(&lockstep).mode, DeliveryMode::Queue { buffer: 4 });
    }
}
