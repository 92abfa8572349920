//! Adam over the refiner variables (β1 = 0.9, β2 = 0.99 as in the paper), with a settable
//! learning rate so the caller can run its own schedule: sol's one optimiser (the online
//! learner in sol-adapt uses it too), whose whole state goes into refiner checkpoints.

use crate::error::{NetError, Result};
use candle_core::{backprop::GradStore, Tensor, Var};

/// Adam hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamParams {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
}

impl Default for AdamParams {
    fn default() -> Self {
        Self {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.99,
            eps: 1e-8,
        }
    }
}

/// Adam optimiser state for a fixed list of named variables.
pub struct Adam {
    params: AdamParams,
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
}

impl Adam {
    /// A fresh optimiser (zero moments) over `vars`.
    pub fn new(vars: Vec<(String, Var)>, params: AdamParams) -> Result<Self> {
        let m = vars
            .iter()
            .map(|(_, v)| v.zeros_like())
            .collect::<candle_core::Result<Vec<_>>>()?;
        let v = vars
            .iter()
            .map(|(_, v)| v.zeros_like())
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Self {
            params,
            vars,
            m,
            v,
            step: 0,
        })
    }

    /// Current learning rate.
    pub fn lr(&self) -> f64 {
        self.params.lr
    }

    /// Sets the learning rate (e.g. ×0.1 every 100 steps).
    pub fn set_lr(&mut self, lr: f64) {
        self.params.lr = lr;
    }

    /// Steps taken so far.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// The optimised variables with their names.
    pub fn vars(&self) -> &[(String, Var)] {
        &self.vars
    }

    /// One update from the gradients in `grads` (variables without a gradient are skipped).
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let p = self.params;
        let bc1 = 1.0 - p.beta1.powi(self.step as i32);
        let bc2 = 1.0 - p.beta2.powi(self.step as i32);
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let m = ((&self.m[i] * p.beta1)? + (g * (1.0 - p.beta1))?)?;
            let v = ((&self.v[i] * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?;
            let denom = ((&v / bc2)?.sqrt()? + p.eps)?;
            let update = ((&m / bc1)? / denom)?;
            var.set(&(var.as_tensor() - (update * p.lr)?)?)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }

    /// Moments as `(name, m, v)` for checkpoints.
    pub fn moments(&self) -> impl Iterator<Item = (&str, &Tensor, &Tensor)> {
        self.vars
            .iter()
            .zip(self.m.iter().zip(&self.v))
            .map(|((n, _), (m, v))| (n.as_str(), m, v))
    }

    /// A deep copy of the whole state (step, learning rate, moments), safe to send to another
    /// thread and to checkpoint while this optimiser goes on.
    pub fn state(&self) -> Result<AdamState> {
        let moments = self
            .moments()
            .map(|(n, m, v)| Ok((n.to_string(), m.copy()?, v.copy()?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(AdamState {
            step: self.step,
            lr: self.params.lr,
            moments,
        })
    }

    /// Continues from `state` (e.g. a checkpoint of an earlier instance): its step count
    /// (bias correction), learning rate and moments. Refused, with this optimiser unchanged,
    /// when the variables' names or shapes differ.
    pub fn restore(&mut self, state: &AdamState) -> Result<()> {
        if state.moments.len() != self.vars.len() {
            return Err(NetError::OptimizerMismatch(format!(
                "{} moment pairs for {} variables",
                state.moments.len(),
                self.vars.len()
            )));
        }
        for ((name, var), (n, m, v)) in self.vars.iter().zip(&state.moments) {
            if name != n || m.dims() != var.dims() || v.dims() != var.dims() {
                return Err(NetError::OptimizerMismatch(format!(
                    "moments of `{n}` {:?} for variable `{name}` {:?}",
                    m.dims(),
                    var.dims()
                )));
            }
        }
        self.step = state.step;
        self.params.lr = state.lr;
        self.m = state.moments.iter().map(|(_, m, _)| m.clone()).collect();
        self.v = state.moments.iter().map(|(_, _, v)| v.clone()).collect();
        Ok(())
    }

    /// Forgets the moments and the step count (after the variables were set back to an
    /// earlier state); the learning rate stays.
    pub fn reset(&mut self) -> Result<()> {
        for (i, (_, var)) in self.vars.iter().enumerate() {
            self.m[i] = var.zeros_like()?;
            self.v[i] = var.zeros_like()?;
        }
        self.step = 0;
        Ok(())
    }
}

/// Everything an [`Adam`] needs to continue exactly where it was: written into refiner
/// checkpoints beside the refiners, so a restarted learner keeps its momentum.
#[derive(Debug, Clone)]
pub struct AdamState {
    /// Updates taken (the bias correction's step).
    pub step: u64,
    /// Learning rate of the last update.
    pub lr: f64,
    /// `(variable name, first moment, second moment)` in the optimiser's order.
    pub moments: Vec<(String, Tensor, Tensor)>,
}
