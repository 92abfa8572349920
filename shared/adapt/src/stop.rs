//! The stop-learning rule (paper §IV-A, "SL strategy").
//!
//! Conventions, fixed here because the paper only says "after N learning steps, if the
//! variance of losses (computed with EMA) over L consecutive steps is less than τ, the online
//! learning is terminated; the smoothness constant of EMA is 0.6":
//!
//! * **EMA**: `ema_1 = loss_1`, then `ema_t = s·ema_{t−1} + (1 − s)·loss_t` with `s = 0.6`.
//!   The smoothing constant weighs the *history* (a larger `s` gives a smoother curve), which
//!   is what "smoothness constant" means in the TensorBoard sense the reference code uses.
//! * **Variance**: the population variance (divide by `L`) of the last `L` EMA values,
//!   `ema_{t−L+1} … ema_t`.
//! * **When**: the test runs after every push once `t ≥ N` (t counts pushed losses, from 1) and
//!   at least `L` EMA values exist. The rule fires at the first such `t` whose variance is
//!   `< τ`, and stays stopped afterwards (later pushes return the same decision).
//! * Non-finite losses are not averaged in: they reset nothing, are counted as steps, and the
//!   decision for that step is `Continue` (a NaN loss must never stop learning as "converged").
//!
//! **What the paper's constants amount to here.** Our total loss is ≈ 0.07–0.2 per step, so
//! the EMA moves by a few 0.01 and the variance of 50 EMA values is ~1e-4 — always far below
//! τ = 0.1. With the defaults the rule therefore fires at exactly step N = 300 (measured on
//! 7-Scenes: `stopped_at_step` = 300 in `report.json`); it only tests convergence with a τ
//! matched to the loss magnitude (e.g. ~1e-4). The defaults stay the paper's constants.

use serde::{Deserialize, Serialize};

/// Parameters of the rule; the defaults are the paper's N = 300, L = 50, τ = 0.1, s = 0.6.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StopParams {
    /// N: no stop before this many steps.
    pub min_steps: u32,
    /// L: number of consecutive EMA values whose variance is tested.
    pub window: u32,
    /// τ: variance threshold.
    pub tau: f64,
    /// s: weight of the previous EMA value.
    pub ema_smoothing: f64,
}

impl Default for StopParams {
    fn default() -> Self {
        Self {
            min_steps: 300,
            window: 50,
            tau: 0.1,
            ema_smoothing: 0.6,
        }
    }
}

impl From<&sol_config::adapt::StopConfig> for StopParams {
    fn from(c: &sol_config::adapt::StopConfig) -> Self {
        Self {
            min_steps: c.min_steps,
            window: c.window,
            tau: c.tau,
            ema_smoothing: c.ema_smoothing,
        }
    }
}

/// What the rule says after one loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StopDecision {
    /// Number of losses pushed so far (the step this decision is for, from 1).
    pub step: u64,
    /// EMA after this loss (NaN before the first finite loss).
    pub ema: f64,
    /// Population variance of the last `window` EMA values; `None` while fewer exist.
    pub variance: Option<f64>,
    /// True from the step at which the rule fired on.
    pub stop: bool,
    /// The step at which the rule fired, if it has.
    pub stopped_at: Option<u64>,
}

/// The stop-learning rule as a small pure state machine: feed it one loss per step.
#[derive(Debug, Clone)]
pub struct StopRule {
    params: StopParams,
    step: u64,
    ema: Option<f64>,
    /// Ring of the last `window` EMA values.
    ring: Vec<f64>,
    ring_pos: usize,
    stopped_at: Option<u64>,
}

impl StopRule {
    /// A fresh rule; a zero `window` is treated as 1.
    pub fn new(params: StopParams) -> Self {
        let window = params.window.max(1) as usize;
        Self {
            params,
            step: 0,
            ema: None,
            ring: Vec::with_capacity(window),
            ring_pos: 0,
            stopped_at: None,
        }
    }

    /// The parameters in use.
    pub fn params(&self) -> &StopParams {
        &self.params
    }

    /// True once the rule has fired.
    pub fn stopped(&self) -> bool {
        self.stopped_at.is_some()
    }

    /// The step at which the rule fired, if it has.
    pub fn stopped_at(&self) -> Option<u64> {
        self.stopped_at
    }

    /// Pushes the loss of the next learning step and returns the decision.
    pub fn push(&mut self, loss: f64) -> StopDecision {
        self.step += 1;
        let window = self.params.window.max(1) as usize;
        if loss.is_finite() {
            let s = self.params.ema_smoothing;
            let ema = match self.ema {
                None => loss,
                Some(prev) => s * prev + (1.0 - s) * loss,
            };
            self.ema = Some(ema);
            if self.ring.len() < window {
                self.ring.push(ema);
            } else {
                self.ring[self.ring_pos] = ema;
            }
            self.ring_pos = (self.ring_pos + 1) % window;
        }
        let variance = (self.ring.len() == window).then(|| population_variance(&self.ring));
        if self.stopped_at.is_none()
            && loss.is_finite()
            && self.step >= self.params.min_steps as u64
        {
            if let Some(v) = variance {
                if v < self.params.tau {
                    self.stopped_at = Some(self.step);
                }
            }
        }
        StopDecision {
            step: self.step,
            ema: self.ema.unwrap_or(f64::NAN),
            variance,
            stop: self.stopped_at.is_some(),
            stopped_at: self.stopped_at,
        }
    }
}

fn population_variance(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed: N = 4, L = 3, τ = 0.05, s = 0.5.
    /// losses 4, 0, 0, 0, 0, 0, 0
    /// ema    4, 2, 1, 0.5, 0.25, 0.125, 0.0625
    /// var of last 3 at t=3: {4,2,1}: mean 7/3, var = (25/9+1/9+16/9)/3 = 42/27 = 1.556
    /// t=4 {2,1,.5}: mean 7/6, var = (25/36+1/36+16/36)/3 = 0.3889
    /// t=5 {1,.5,.25}: var = 0.0972 (≥ 0.05)
    /// t=6 {.5,.25,.125}: var = 0.0243 (< 0.05) → fires at t = 6.
    #[test]
    fn fires_exactly_where_hand_computed() {
        let mut r = StopRule::new(StopParams {
            min_steps: 4,
            window: 3,
            tau: 0.05,
            ema_smoothing: 0.5,
        });
        let losses = [4.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let d: Vec<_> = losses.iter().map(|&l| r.push(l)).collect();
        assert_eq!(d[1].ema, 2.0);
        assert!(d[1].variance.is_none());
        assert!((d[2].variance.unwrap() - 42.0 / 27.0).abs() < 1e-12);
        assert!((d[3].variance.unwrap() - 0.388_888_888_9).abs() < 1e-9);
        assert!((d[4].variance.unwrap() - 0.097_222_222_2).abs() < 1e-9);
        assert!(!d[4].stop);
        assert!(d[5].stop, "{:?}", d[5]);
        assert_eq!(d[5].stopped_at, Some(6));
        assert_eq!(d[6].stopped_at, Some(6));
    }

    /// Not before N even when the series is flat from the start.
    #[test]
    fn never_before_min_steps() {
        let mut r = StopRule::new(StopParams::default());
        for t in 1..=300u64 {
            let d = r.push(0.5);
            assert_eq!(d.stop, t == 300, "t={t}");
        }
    }

    /// The smoothing weights history: with s = 0.6 a step from 1 to 0 gives 0.6.
    #[test]
    fn ema_convention() {
        let mut r = StopRule::new(StopParams::default());
        r.push(1.0);
        assert!((r.push(0.0).ema - 0.6).abs() < 1e-12);
    }

    #[test]
    fn nan_loss_never_stops() {
        let mut r = StopRule::new(StopParams {
            min_steps: 1,
            window: 1,
            tau: 1.0,
            ema_smoothing: 0.6,
        });
        assert!(!r.push(f64::NAN).stop);
        assert!(r.push(0.1).stop);
    }
}
