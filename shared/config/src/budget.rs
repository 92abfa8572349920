//! `[budget]` section: the CPU budget of a run — the thread count of every pool, the
//! scheduling class of every service and of the learner thread, and optional CPU affinity.
//!
//! The pools of a run and where their size is declared:
//!
//! | pool | service | threads | class |
//! |---|---|---|---|
//! | tracking (the SLAM's main loop and its ORB pool) | slam | `slam.orb.threads` | `budget.nice.slam` |
//! | local mapping, map writer | slam | 1 + 1 | `budget.nice.slam` (event-driven, per keyframe) |
//! | inference kernels (rayon + gemm, depth and segmenter) | depth | `depth.threads` | `budget.nice.depth` |
//! | candle's own CPU threads (`CANDLE_NUM_THREADS`) | depth | `budget.candle_threads` | `budget.nice.depth` |
//! | learner (its kernel pool) | depth | `budget.learner_threads` | `budget.learner_class` |
//! | camera reader | camera | 1 | `budget.nice.camera` (I/O-paced) |
//!
//! [`BudgetConfig::resolve`] checks the budget against the cores of the machine: in realtime
//! mode the two always-busy pools, tracking and inference, must get cores of their own
//! (`slam.orb.threads + depth.threads <= cores`); the learner runs only on cycles nobody else wants, so its
//! pool may take at most every core (`learner_threads <= cores`), as may candle's.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Scheduling class of the learner thread (and the kernel pool it starts).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum LearnerClass {
    /// `SCHED_IDLE`: runs only when a core would otherwise idle; nice 19 where refused.
    #[default]
    Idle,
    /// nice 19 under the normal scheduler.
    Nice,
    /// The depth service's own class (no change).
    Normal,
}

impl LearnerClass {
    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            LearnerClass::Idle => "idle",
            LearnerClass::Nice => "nice",
            LearnerClass::Normal => "normal",
        }
    }
}

/// One value per service process.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct PerService<T> {
    /// The camera reader.
    pub camera: T,
    /// The depth service (inference and the learner).
    pub depth: T,
    /// The SLAM (tracking and mapping).
    pub slam: T,
}

impl<T> PerService<T> {
    /// The value of service `name` (`camera`, `depth`, `slam`); `None` for any other name.
    pub fn get(&self, name: &str) -> Option<&T> {
        match name {
            "camera" => Some(&self.camera),
            "depth" => Some(&self.depth),
            "slam" => Some(&self.slam),
            _ => None,
        }
    }
}

/// Settings of the `[budget]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BudgetConfig {
    /// Cores the budget must fit; 0 = `std::thread::available_parallelism()` of the supervisor
    /// (default 0).
    pub cores: usize,
    /// candle's own CPU threads in the depth service (`CANDLE_NUM_THREADS`, unless already set
    /// in the environment). candle's pool spin-waits between element-wise ops, so more than 1
    /// only steals time from sol's kernels on a small machine (default 1).
    pub candle_threads: usize,
    /// Threads of the learner's kernel pool (its training copy of R-DepthNet); 0 = every core
    /// the depth service may use (the budget's cores, or its affinity list when set). At
    /// `SCHED_IDLE` a wider pool only takes cycles that would otherwise idle. With k ≥ 2
    /// threads a training step runs its batch as k chunks side by side (one per thread).
    ///
    /// Default 0 (every core), by measurement: README main job, realtime, 2 cores, load 1.5–3
    /// (`/work/s14-rt2.sh`, alternating): 72 / 68 learning steps against 55 / 48 with one
    /// thread, CPU per step 501 / 534 against 517 / 571 ms, tracking p99 14.4 / 15.5 ms
    /// against 14.9 / 13.9 without learning, every pose and every keyframe's depth in all
    /// runs. Learner-paced (deterministic) 7-Scenes 300 frames: AbsRel 0.16609 against
    /// 0.16617 with one thread, the same trajectory.
    pub learner_threads: usize,
    /// Scheduling class of the learner thread: `idle` (`SCHED_IDLE`, nice 19 where refused;
    /// default), `nice` (nice 19) or `normal`. Not applied in a learner-paced lockstep run
    /// (`adapt.lockstep_wait_for_learning`), where every frame waits for the learner.
    pub learner_class: LearnerClass,
    /// nice of each service process, applied before its program starts (so every thread
    /// inherits it): tracking first, inference next (defaults camera 0, slam 0, depth 5).
    /// Values below the supervisor's own nice need privileges; a refusal is a warning in
    /// `report.json`, not an error.
    pub nice: PerService<i32>,
    /// CPUs each service may run on (`sched_setaffinity`), as CPU numbers; empty = no
    /// restriction (default: all empty). A refusal is a warning in `report.json`.
    pub affinity: PerService<Vec<usize>>,
}

impl Default for BudgetConfig {
    fn default() -> Self {
        Self {
            cores: 0,
            candle_threads: 1,
            learner_threads: 0,
            learner_class: LearnerClass::Idle,
            nice: PerService {
                camera: 0,
                depth: 5,
                slam: 0,
            },
            affinity: PerService::default(),
        }
    }
}

/// Largest CPU number an affinity list may name (the size of the kernel's `cpu_set_t`).
pub const MAX_CPU: usize = 1023;

/// The budget of one service after [`BudgetConfig::resolve`]: what the supervisor applies.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ServiceBudget {
    /// nice of the process.
    pub nice: i32,
    /// CPUs it may run on (empty = all).
    pub affinity: Vec<usize>,
    /// Declared threads per pool, e.g. `("tracking", 1)`.
    pub threads: Vec<(&'static str, usize)>,
}

/// The checked budget of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Budget {
    /// Cores the budget was checked against.
    pub cores: usize,
    /// Where `cores` came from: `config` or `available_parallelism`.
    pub cores_from: &'static str,
    /// Threads that run at a normal class at the same time: tracking (`slam.orb.threads`) +
    /// inference (`depth.threads`).
    pub busy_threads: usize,
    /// Per service.
    pub camera: ServiceBudget,
    /// Depth service.
    pub depth: ServiceBudget,
    /// SLAM.
    pub slam: ServiceBudget,
    /// The learner thread's class.
    pub learner_class: LearnerClass,
}

impl Budget {
    /// The budget of service `name`.
    pub fn service(&self, name: &str) -> Option<&ServiceBudget> {
        match name {
            "camera" => Some(&self.camera),
            "depth" => Some(&self.depth),
            "slam" => Some(&self.slam),
            _ => None,
        }
    }
}

impl BudgetConfig {
    /// Checks the value ranges that do not depend on the machine.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        use crate::invalid;
        for (key, v) in [
            ("budget.candle_threads", self.candle_threads),
            ("budget.learner_threads", self.learner_threads.max(1)),
        ] {
            if !(1..=64).contains(&v) {
                return Err(invalid(
                    origin,
                    key,
                    v,
                    "must be in 1..=64 (budget.learner_threads: 0 = all cores)",
                ));
            }
        }
        for (name, n) in [
            ("camera", self.nice.camera),
            ("depth", self.nice.depth),
            ("slam", self.nice.slam),
        ] {
            if !(-20..=19).contains(&n) {
                return Err(invalid(
                    origin,
                    &format!("budget.nice.{name}"),
                    n,
                    "must be in -20..=19",
                ));
            }
        }
        for (name, cpus) in [
            ("camera", &self.affinity.camera),
            ("depth", &self.affinity.depth),
            ("slam", &self.affinity.slam),
        ] {
            if let Some(c) = cpus.iter().find(|&&c| c > MAX_CPU) {
                return Err(invalid(
                    origin,
                    &format!("budget.affinity.{name}"),
                    c,
                    "CPU numbers must be in 0..=1023",
                ));
            }
        }
        Ok(())
    }

    /// The cores of the budget: `cores`, or `available` (at least 1) when it is 0.
    pub fn cores_of(&self, available: usize) -> usize {
        match self.cores {
            0 => available.max(1),
            n => n,
        }
    }

    /// Threads of the learner's pool on a machine with `available` cores: `learner_threads`,
    /// or for 0 the cores of the budget ([`BudgetConfig::cores_of`]), at most as many as the
    /// depth service's affinity list names. One definition, used by the supervisor's check
    /// and by the depth service that starts the pool.
    pub fn learner_pool(&self, available: usize) -> usize {
        match self.learner_threads {
            0 => {
                let cores = self.cores_of(available);
                match self.affinity.depth.len() {
                    0 => cores,
                    n => n.min(cores),
                }
            }
            n => n,
        }
    }

    /// Checks the budget against `available` cores (the machine's, or `budget.cores` when set)
    /// and returns what the supervisor applies. `depth_threads` is `depth.threads`,
    /// `tracking_threads` `slam.orb.threads` (the tracker's ORB pool); `realtime`
    /// says whether the run is paced by the clock (a lockstep run waits for its consumers, so
    /// an oversubscribed budget there costs time, not frames, and is not an error).
    pub fn resolve(
        &self,
        origin: &Path,
        depth_threads: usize,
        tracking_threads: usize,
        realtime: bool,
        available: usize,
    ) -> Result<Budget, crate::ConfigError> {
        use crate::invalid;
        let cores = self.cores_of(available);
        let cores_from = match self.cores {
            0 => "available_parallelism",
            _ => "config",
        };
        let learner = self.learner_pool(available);
        let busy = tracking_threads + depth_threads;
        if realtime && busy > cores {
            return Err(invalid(
                origin,
                "depth.threads",
                depth_threads,
                &format!(
                    "tracking (slam.orb.threads = {tracking_threads}) + inference (depth.threads) \
                     = {busy} threads exceed the {cores} cores of the CPU budget (budget.cores, \
                     0 = all available)"
                ),
            ));
        }
        for (key, v) in [
            ("budget.learner_threads", learner),
            ("budget.candle_threads", self.candle_threads),
        ] {
            if v > cores {
                return Err(invalid(
                    origin,
                    key,
                    v,
                    &format!("exceeds the {cores} cores of the CPU budget"),
                ));
            }
        }
        Ok(Budget {
            cores,
            cores_from,
            busy_threads: busy,
            camera: ServiceBudget {
                nice: self.nice.camera,
                affinity: self.affinity.camera.clone(),
                threads: vec![("reader", 1)],
            },
            depth: ServiceBudget {
                nice: self.nice.depth,
                affinity: self.affinity.depth.clone(),
                threads: vec![
                    ("inference", depth_threads),
                    ("candle", self.candle_threads),
                    ("learner", learner),
                ],
            },
            slam: ServiceBudget {
                nice: self.nice.slam,
                affinity: self.affinity.slam.clone(),
                threads: vec![
                    ("tracking", tracking_threads),
                    ("mapping", 1),
                    ("map_writer", 1),
                ],
            },
            learner_class: self.learner_class,
        })
    }
}

/// The cores this process may use (`std::thread::available_parallelism`, 1 when unknown).
pub fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SolConfig;

    fn p() -> &'static Path {
        Path::new("b.toml")
    }

    #[test]
    fn default_budget_fits_two_cores_and_not_one_in_realtime() {
        let b = BudgetConfig::default();
        let r = b.resolve(p(), 1, 1, true, 2).unwrap();
        assert_eq!((r.cores, r.busy_threads), (2, 2));
        assert_eq!(r.cores_from, "available_parallelism");
        assert_eq!(r.depth.nice, 5);
        assert_eq!(r.learner_class, LearnerClass::Idle);
        let e = b.resolve(p(), 1, 1, true, 1).unwrap_err().to_string();
        assert!(e.contains("depth.threads") && e.contains("b.toml"), "{e}");
        assert!(e.contains("exceed the 1 cores"), "{e}");
        // A parallel ORB pool counts as tracking threads.
        let e = b.resolve(p(), 1, 2, true, 2).unwrap_err().to_string();
        assert!(e.contains("slam.orb.threads = 2"), "{e}");
        // Lockstep waits for its consumers: no error.
        assert!(b.resolve(p(), 1, 1, false, 1).is_ok());
    }

    /// `learner_threads = 0`: the pool takes every core of the budget (or of the depth
    /// service's affinity list), on any machine; a fixed count above the cores is refused.
    #[test]
    fn a_learner_pool_of_all_cores_fits_any_machine() {
        let all = BudgetConfig {
            learner_threads: 0,
            ..Default::default()
        };
        for cores in [1, 2, 8] {
            assert_eq!(all.learner_pool(cores), cores);
            let r = all.resolve(p(), 1, 1, false, cores).unwrap();
            assert!(r.depth.threads.contains(&("learner", cores)), "{r:?}");
        }
        let pinned = BudgetConfig {
            affinity: PerService {
                depth: vec![1],
                ..Default::default()
            },
            ..all.clone()
        };
        assert_eq!(pinned.learner_pool(8), 1);
        let declared = BudgetConfig { cores: 3, ..all };
        assert_eq!(declared.learner_pool(8), 3);
        let two = BudgetConfig {
            learner_threads: 2,
            ..Default::default()
        };
        assert_eq!(two.learner_pool(8), 2);
        assert!(two.resolve(p(), 1, 1, false, 1).is_err());
    }

    #[test]
    fn declared_cores_override_the_machine() {
        let b = BudgetConfig {
            cores: 4,
            ..Default::default()
        };
        let r = b.resolve(p(), 3, 1, true, 2).unwrap();
        assert_eq!((r.cores, r.cores_from), (4, "config"));
        assert!(b.resolve(p(), 4, 1, true, 64).is_err());
        let e = BudgetConfig {
            cores: 2,
            learner_threads: 3,
            ..Default::default()
        }
        .resolve(p(), 1, 1, true, 8)
        .unwrap_err()
        .to_string();
        assert!(e.contains("budget.learner_threads"), "{e}");
    }

    #[test]
    fn budget_section_parses_and_rejects_bad_values() {
        let cfg = SolConfig::from_toml_str(
            "[budget]\nlearner_class = \"nice\"\n[budget.nice]\ndepth = 10\n\
             [budget.affinity]\nslam = [0]\ndepth = [1]\n",
            p(),
        )
        .unwrap();
        assert_eq!(cfg.budget.learner_class, LearnerClass::Nice);
        assert_eq!(cfg.budget.nice.depth, 10);
        assert_eq!(cfg.budget.nice.slam, 0);
        assert_eq!(cfg.budget.affinity.get("slam"), Some(&vec![0]));
        assert_eq!(cfg.budget.affinity.get("adapt"), None);
        for (bad, key) in [
            ("[budget]\nlearner_threads = 65\n", "budget.learner_threads"),
            ("[budget.nice]\nslam = 20\n", "budget.nice.slam"),
            (
                "[budget.affinity]\ncamera = [4096]\n",
                "budget.affinity.camera",
            ),
        ] {
            let e = SolConfig::from_toml_str(bad, p()).unwrap_err().to_string();
            assert!(e.contains(key), "{bad}: {e}");
        }
        assert!(SolConfig::from_toml_str("[budget]\nlearner_class = \"rt\"\n", p()).is_err());
    }
}
