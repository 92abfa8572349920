//! The online learning loop: a buffer of prepared keyframe pairs, batches of 4, Adam on the
//! refiner tensors only, the paper's step-decayed learning rate.
//!
//! The network is reached through [`TrainableDepth`] so this crate does not depend on how the
//! depth network is built; the depth service implements it for R-DepthNet (forward on
//! N×3×H×W images in [0, 1], its own input normalisation inside, and its refiner `Var`s).

use crate::error::{AdaptError, Result};
use crate::loss::{median_scale, self_supervised_loss, LossParams, PairBatch, PixelGrid};
use crate::sample::Sample;
use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
pub use sol_messages::LossTerms;
use sol_networks::{Adam, AdamParams, AdamState, DepthTape};
use std::collections::VecDeque;
use std::time::Instant;

/// A depth network whose refiners can be trained.
pub trait TrainableDepth {
    /// Depth (network units, > 0) of N×3×H×W RGB images in [0, 1]: N×1×H×W, in the graph.
    fn forward_train(&self, images: &Tensor) -> candle_core::Result<Tensor>;
    /// The tensors the optimiser updates (the refiners only; the backbone stays frozen).
    fn trainable_vars(&self) -> Vec<Var>;
    /// The values of [`trainable_vars`](Self::trainable_vars) that give the frozen network
    /// (fresh refiners), for the regression guard; `None` = the values the variables hold when
    /// the learner starts (right for a fresh network, not for one with reloaded refiners).
    fn frozen_values(&self) -> Option<Vec<Tensor>> {
        None
    }
    /// Runs `f` where the network's own kernels run (its thread pool), so that the backward
    /// pass uses the learner's threads of the CPU budget as the forward pass does, not
    /// whatever pool the calling thread falls back to. Default: on the calling thread.
    fn in_pool(&self, f: &mut (dyn FnMut() + Send)) {
        f()
    }
    /// [`forward_train`](Self::forward_train) outside candle's graph with the network's own
    /// backward pass: the depth (no graph) and a tape for
    /// [`backward_taped`](Self::backward_taped). `None` (the default): not supported, the
    /// learner then runs candle's backward through `forward_train`'s graph.
    fn forward_taped(&self, _images: &Tensor) -> candle_core::Result<Option<(Tensor, DepthTape)>> {
        Ok(None)
    }
    /// The backward pass of a [`forward_taped`](Self::forward_taped) call for the depth's
    /// gradient `grad`: the trainable variables' gradients go into `grads`, as candle's
    /// `backward` through `forward_train` would give them.
    fn backward_taped(
        &self,
        _tape: DepthTape,
        _grad: &Tensor,
        _grads: &mut GradStore,
    ) -> candle_core::Result<()> {
        Err(candle_core::Error::Msg(
            "this network has no taped backward pass".into(),
        ))
    }
}

/// Optimiser and schedule (paper §IV-A).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdapterParams {
    /// Initial learning rate (1e-4).
    pub lr: f64,
    /// Learning-rate factor (0.1) ...
    pub lr_decay: f64,
    /// ... every this many steps (100).
    pub lr_decay_every: u32,
    /// Adam β1 (0.9).
    pub beta1: f64,
    /// Adam β2 (0.99).
    pub beta2: f64,
    /// Samples per step (4).
    pub batch_size: usize,
    /// Samples kept; the oldest is dropped when full.
    pub buffer_size: usize,
    /// Loss weights and switches.
    pub loss: LossParams,
    /// Bring the network depth to SLAM units with a per-sample detached median factor before
    /// the loss (see `loss` docs). False: the depth is taken to be in SLAM units already, so
    /// the loss also anchors the network's scale to the SLAM's (the paper's direct L_d).
    pub align_scale: bool,
    /// Let gradients flow into the source frames' depth too (through `L_g`), as the paper's
    /// loss does (default). False: the source depth is predicted by the same network but
    /// detached, so the backward pass runs over the B targets only instead of 2B images (about
    /// half the network backward on the CPU); only the source side of the λ2-weighted
    /// geometry term then loses its gradient.
    pub source_depth_grad: bool,
}

impl Default for AdapterParams {
    fn default() -> Self {
        Self {
            lr: 1e-4,
            lr_decay: 0.1,
            lr_decay_every: 100,
            beta1: 0.9,
            beta2: 0.99,
            batch_size: 4,
            buffer_size: 16,
            loss: LossParams::default(),
            align_scale: false,
            source_depth_grad: true,
        }
    }
}

impl From<&sol_config::adapt::AdaptConfig> for AdapterParams {
    fn from(c: &sol_config::adapt::AdaptConfig) -> Self {
        let ab = &c.ablation;
        Self {
            lr: c.optim.lr,
            lr_decay: c.optim.lr_decay,
            lr_decay_every: c.optim.lr_decay_every,
            beta1: c.optim.beta1,
            beta2: c.optim.beta2,
            batch_size: c.optim.batch_size as usize,
            buffer_size: c.optim.buffer_size as usize,
            loss: LossParams {
                alpha: c.loss.alpha,
                lambda_smooth: c.loss.lambda_smooth,
                lambda_geometric: c.loss.lambda_geometric,
                lambda_depth: if ab.sdd { c.loss.lambda_depth } else { 0.0 },
                use_weight: ab.dce,
            },
            align_scale: c.loss.align_scale,
            source_depth_grad: c.loss.source_depth_grad,
        }
    }
}

/// What one learning step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Step number, from 1.
    pub step: u64,
    /// The loss and its terms.
    pub loss: LossTerms,
    /// Learning rate used by this step.
    pub lr: f64,
    /// Wall time of the step (forward, backward, update), milliseconds.
    pub step_ms: f64,
    /// Samples in the batch.
    pub batch: usize,
    /// Distinct images the network ran on (at most 2·`batch`: an image in several pairs of
    /// the batch runs once).
    pub images: usize,
    /// Of `step_ms`: batch assembly and network forward pass (ms).
    pub forward_ms: f64,
    /// Of `step_ms`: loss construction (warp, SSIM, terms) (ms).
    pub loss_ms: f64,
    /// Of `step_ms`: backward pass and Adam update (ms).
    pub backward_ms: f64,
}

/// Fewest triangulated points with a usable prediction for a pair's sparse depth error to
/// count (below it the error is +∞: the pair cannot tell states apart). The sample builder's
/// own acceptance needs 20 triangulated points.
pub const VALIDATION_MIN_POINTS: usize = 20;

/// One refiner state's validation scores on one held-out pair ([`Adapter::validate`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Validation {
    /// The self-supervised loss (the training objective), +∞ when not finite.
    pub loss: f64,
    /// Scale-invariant relative depth error at the pair's triangulated points, +∞ when
    /// there are too few.
    pub sparse_rel: f64,
    /// Photometric error of the pair (`L_p`'s SSIM + L1, unweighted: no `W_s`, which the
    /// state's own depth would set) with the state's depth median-scaled to the pair's SDD
    /// depth, so that neither the depth's scale nor the fit to the points can lower it; +∞
    /// when not finite.
    pub photometric: f64,
}

/// The online learner: owns the sample buffer and the optimiser; borrows the network per step.
pub struct Adapter {
    params: AdapterParams,
    grid: PixelGrid,
    device: Device,
    buffer: VecDeque<Sample>,
    vars: Vec<Var>,
    optimizer: Adam,
    steps: u64,
    cursor: usize,
    width: usize,
    height: usize,
    share_repeats: bool,
}

/// What [`Adapter::batch_loss`] computed.
struct BatchLoss {
    out: crate::loss::LossOutput,
    depth_t: Tensor,
    tape: Option<Taped>,
    images: usize,
    forward_ms: f64,
    loss_ms: f64,
    /// The validation photometric error ([`Validation::photometric`]; only when asked).
    photometric: Option<f64>,
}

/// A taped forward pass in the loss graph: the network's depth as a leaf variable (the loss's
/// backward stops there) and the tape that carries its gradient on through the network.
struct Taped {
    leaf: Tensor,
    tape: DepthTape,
}

/// The depth of `images` in the loss graph: through the network's taped forward pass when it
/// has one (the depth is then a leaf, its tape goes to `tape`), else `forward_train`.
fn tracked(net: &dyn TrainableDepth, images: &Tensor, tape: &mut Option<Taped>) -> Result<Tensor> {
    if let Some((depth, t)) = net.forward_taped(images).map_err(terr("forward"))? {
        let leaf = Var::from_tensor(&depth).map_err(terr("forward"))?;
        let leaf = leaf.as_tensor().clone();
        *tape = Some(Taped {
            leaf: leaf.clone(),
            tape: t,
        });
        return Ok(leaf);
    }
    net.forward_train(images).map_err(terr("forward"))
}

/// The depth of `images` without gradient (no graph or tape kept when the network has a
/// taped forward pass).
fn detached(net: &dyn TrainableDepth, images: &Tensor) -> Result<Tensor> {
    if let Some((depth, _)) = net.forward_taped(images).map_err(terr("forward"))? {
        return Ok(depth);
    }
    Ok(net.forward_train(images).map_err(terr("forward"))?.detach())
}

/// candle's backward of the loss, then (for a taped forward pass) the network's own backward
/// from the depth's gradient; the network's pool runs both.
fn gradients(net: &dyn TrainableDepth, total: &Tensor, tape: Option<Taped>) -> Result<GradStore> {
    let mut grads = None;
    net.in_pool(&mut || grads = Some(total.backward()));
    let mut grads = grads
        .unwrap_or_else(|| Err(candle_core::Error::Msg("backward did not run".into())))
        .map_err(terr("backward"))?;
    if let Some(Taped { leaf, tape }) = tape {
        if let Some(g) = grads.remove(&leaf) {
            net.backward_taped(tape, &g, &mut grads)
                .map_err(terr("backward"))?;
        }
    }
    Ok(grads)
}

/// Image `i` of a batch: the targets first (`i < B`), then the sources.
fn batch_image<'a>(samples: &[&'a Sample], i: usize) -> &'a [f32] {
    let b = samples.len();
    match i < b {
        true => &samples[i].image_t,
        false => &samples[i - b].image_s,
    }
}

/// The repeats among a batch's 2B images (targets, then sources): an image is a repeat of
/// an earlier one with the same frame sequence number and the same pixels.
#[derive(Debug, Clone, PartialEq)]
struct Repeats {
    /// Batch position of each distinct image, in order of first occurrence.
    first: Vec<usize>,
    /// For every batch position, its distinct image (an index into `first`).
    index: Vec<u32>,
    /// Distinct images first seen among the targets (a prefix of `first`).
    unique_targets: usize,
}

impl Repeats {
    fn identity(n: usize) -> Self {
        Self {
            first: (0..n).collect(),
            index: (0..n as u32).collect(),
            unique_targets: n / 2,
        }
    }

    fn of(samples: &[&Sample]) -> Self {
        let b = samples.len();
        let seq = |i: usize| match i < b {
            true => samples[i].seq_t,
            false => samples[i - b].seq_s,
        };
        let mut r = Self {
            first: Vec::with_capacity(2 * b),
            index: Vec::with_capacity(2 * b),
            unique_targets: 0,
        };
        for i in 0..2 * b {
            let img = batch_image(samples, i);
            let found = r
                .first
                .iter()
                .position(|&j| seq(j) == seq(i) && batch_image(samples, j) == img);
            let k = found.unwrap_or_else(|| {
                r.first.push(i);
                r.first.len() - 1
            });
            r.index.push(k as u32);
        }
        r.unique_targets = r.first.iter().filter(|&&j| j < b).count();
        r
    }

    fn is_identity(&self) -> bool {
        self.first.len() == self.index.len()
    }
}

impl std::fmt::Debug for Adapter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Adapter")
            .field("params", &self.params)
            .field("buffered", &self.buffer.len())
            .field("steps", &self.steps)
            .finish()
    }
}

fn terr(op: &'static str) -> impl Fn(candle_core::Error) -> AdaptError {
    move |source| AdaptError::Tensor { op, source }
}

impl Adapter {
    /// A learner for images of `width`×`height` with intrinsics `(fx, fy, cx, cy)` at that size,
    /// optimising `vars` (the network's refiners).
    pub fn new(
        params: AdapterParams,
        intrinsics: [f64; 4],
        width: usize,
        height: usize,
        vars: Vec<Var>,
        device: &Device,
    ) -> Result<Self> {
        if params.batch_size == 0 || params.buffer_size < params.batch_size {
            return Err(AdaptError::InvalidParam {
                name: "batch_size",
                value: format!("{} (buffer {})", params.batch_size, params.buffer_size),
                reason: "need 0 < batch_size <= buffer_size",
            });
        }
        let grid = PixelGrid::new(intrinsics, width, height, DType::F32, device)
            .map_err(terr("pixel grid"))?;
        let optimizer = new_optimizer(&params, &vars)?;
        Ok(Self {
            params,
            grid,
            device: device.clone(),
            buffer: VecDeque::with_capacity(params.buffer_size),
            vars,
            optimizer,
            steps: 0,
            cursor: 0,
            width,
            height,
            share_repeats: true,
        })
    }

    /// Adds a prepared pair; drops the oldest when the buffer is full.
    pub fn push(&mut self, sample: Sample) -> Result<()> {
        let n = self.width * self.height;
        if sample.image_t.len() != 3 * n || sample.dense.len() != n || sample.mask.len() != n {
            return Err(AdaptError::BufferSize {
                name: "sample",
                got: sample.dense.len(),
                expected: n,
                width: self.width as u32,
                height: self.height as u32,
            });
        }
        if self.buffer.len() == self.params.buffer_size {
            self.buffer.pop_front();
        }
        self.buffer.push_back(sample);
        Ok(())
    }

    /// Keyframe sequence number of the newest buffered sample.
    pub fn newest_seq(&self) -> Option<u64> {
        self.buffer.back().map(|s| s.seq_t)
    }

    /// Samples buffered.
    pub fn buffered(&self) -> usize {
        self.buffer.len()
    }

    /// Continues the step count (and so the learning-rate schedule) of an earlier learner
    /// whose refiners were reloaded; the optimiser's moments start afresh unless
    /// [`Adapter::restore_optimizer`] gives them back.
    pub fn resumed_at(mut self, steps: u64) -> Self {
        self.steps = steps;
        self
    }

    /// A deep copy of the optimiser's state (moments, its step, learning rate): what a
    /// checkpoint needs so that a restarted learner continues with the same momentum.
    pub fn optimizer_state(&self) -> Result<AdamState> {
        self.optimizer.state().map_err(AdaptError::from)
    }

    /// Continues with the optimiser state of an earlier learner (its checkpoint); refused,
    /// with the optimiser unchanged, when it does not fit these variables.
    pub fn restore_optimizer(&mut self, state: &AdamState) -> Result<()> {
        self.optimizer.restore(state).map_err(AdaptError::from)
    }

    /// The variables the optimiser updates.
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    /// Forgets the optimiser's moments (after the variables were set back to an earlier
    /// state); the step count and so the learning-rate schedule continue.
    pub fn reset_optimizer(&mut self) -> Result<()> {
        self.optimizer.reset().map_err(AdaptError::from)
    }

    /// The validation scores of `net` on one pair, without a backward pass or an update (the
    /// regression guard's input): the self-supervised loss (non-finite comes back as +∞) and
    /// the scale-invariant relative depth error at the pair's triangulated points
    /// ([`crate::sample::sparse_rel_error`]; +∞ when too few points have a usable prediction).
    pub fn validate(&self, net: &dyn TrainableDepth, sample: &Sample) -> Result<Validation> {
        let BatchLoss {
            out,
            depth_t,
            photometric,
            ..
        } = self.batch_loss(net, &[sample], true)?;
        let total = scalar(&out.total)?;
        let depth: Vec<f32> = depth_t
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .map_err(terr("validation depth"))?;
        let mut ratios = Vec::with_capacity(sample.sparse.len());
        let sparse = crate::sample::sparse_rel_error(
            &depth,
            &sample.sparse,
            VALIDATION_MIN_POINTS,
            &mut ratios,
        );
        Ok(Validation {
            loss: if total.is_finite() {
                total
            } else {
                f64::INFINITY
            },
            sparse_rel: sparse.filter(|e| e.is_finite()).unwrap_or(f64::INFINITY),
            photometric: photometric
                .filter(|p| p.is_finite())
                .unwrap_or(f64::INFINITY),
        })
    }

    /// Learning steps done.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The learning rate of step `step` (from 1): `lr · decay^⌊(step−1)/every⌋`.
    pub fn lr_at(&self, step: u64) -> f64 {
        let k = (step.saturating_sub(1)) / self.params.lr_decay_every.max(1) as u64;
        self.params.lr * self.params.lr_decay.powi(k as i32)
    }

    /// True once enough samples are buffered for a full batch.
    pub fn ready(&self) -> bool {
        self.buffer.len() >= self.params.batch_size
    }

    /// One learning step on a batch: the newest sample plus the others taken round-robin
    /// from the buffer. `None` while the buffer holds fewer than a batch.
    pub fn step(&mut self, net: &dyn TrainableDepth) -> Result<Option<StepReport>> {
        if !self.ready() {
            return Ok(None);
        }
        let t0 = Instant::now();
        let picks = self.pick_batch();
        let step = self.steps + 1;
        let lr = self.lr_at(step);
        self.optimizer.set_lr(lr);
        let out = self.train_on(net, &picks)?;
        self.steps = step;
        Ok(Some(StepReport {
            step,
            lr,
            step_ms: t0.elapsed().as_secs_f64() * 1e3,
            ..out
        }))
    }

    fn pick_batch(&mut self) -> Vec<usize> {
        let n = self.buffer.len();
        let mut picks = vec![n - 1];
        while picks.len() < self.params.batch_size {
            self.cursor = (self.cursor + 1) % (n - 1).max(1);
            let i = self.cursor;
            if !picks.contains(&i) {
                picks.push(i);
            }
        }
        picks
    }

    /// Depth of the targets (in the graph) and of the sources (in the graph or detached).
    ///
    /// An image that occurs more than once in the batch (a keyframe that is the target of one
    /// pair and the source of the next, or the source of several) goes through the network
    /// once; its depth is repeated with `index_select`, whose backward pass sums the repeats'
    /// gradients before the one network backward. Exact up to float rounding: the network maps
    /// every image on its own (bit for bit the same depth whatever else is in the batch), and
    /// only the order in which the refiners' gradients are summed changes.
    fn forward(
        &self,
        net: &dyn TrainableDepth,
        samples: &[&Sample],
        (img_t, img_s): (&Tensor, &Tensor),
        tape: &mut Option<Taped>,
    ) -> Result<(Tensor, Tensor, usize)> {
        let b = img_t.dim(0).map_err(terr("batch"))?;
        let repeats = match self.share_repeats {
            true => Repeats::of(samples),
            false => Repeats::identity(2 * b),
        };
        if repeats.is_identity() {
            return self.forward_all(net, img_t, img_s, tape);
        }
        let images = self.unique_images(samples, &repeats)?;
        let n_t = repeats.unique_targets;
        let depth = if self.params.source_depth_grad {
            tracked(net, &images, tape)?
        } else {
            let t = tracked(net, &images.narrow(0, 0, n_t).map_err(terr("split"))?, tape)?;
            let n_s = repeats.first.len() - n_t;
            if n_s == 0 {
                t
            } else {
                let s = images.narrow(0, n_t, n_s).map_err(terr("split"))?;
                Tensor::cat(&[&t, &detached(net, &s)?], 0).map_err(terr("cat"))?
            }
        };
        let index = Tensor::from_vec(repeats.index.clone(), 2 * b, &self.device)
            .map_err(terr("repeat index"))?;
        let all = depth.index_select(&index, 0).map_err(terr("repeat"))?;
        let t = all.narrow(0, 0, b).map_err(terr("split"))?;
        let mut s = all.narrow(0, b, b).map_err(terr("split"))?;
        if !self.params.source_depth_grad {
            s = s.detach();
        }
        Ok((t, s, repeats.first.len()))
    }

    /// Every image of the batch through the network (no repeats).
    fn forward_all(
        &self,
        net: &dyn TrainableDepth,
        img_t: &Tensor,
        img_s: &Tensor,
        tape: &mut Option<Taped>,
    ) -> Result<(Tensor, Tensor, usize)> {
        let b = img_t.dim(0).map_err(terr("batch"))?;
        if self.params.source_depth_grad {
            let both = Tensor::cat(&[img_t, img_s], 0).map_err(terr("cat"))?;
            let depth = tracked(net, &both, tape)?;
            let t = depth.narrow(0, 0, b).map_err(terr("split"))?;
            let s = depth.narrow(0, b, b).map_err(terr("split"))?;
            return Ok((t, s, 2 * b));
        }
        let t = tracked(net, img_t, tape)?;
        let s = detached(net, img_s)?;
        Ok((t, s, 2 * b))
    }

    /// The distinct images of a batch, in order of first occurrence, as one U×3×H×W tensor.
    fn unique_images(&self, samples: &[&Sample], repeats: &Repeats) -> Result<Tensor> {
        let (h, w) = (self.height, self.width);
        let mut v = Vec::with_capacity(repeats.first.len() * 3 * h * w);
        for &i in &repeats.first {
            v.extend_from_slice(batch_image(samples, i));
        }
        Tensor::from_vec(v, (repeats.first.len(), 3, h, w), &self.device).map_err(terr("stack"))
    }

    /// The loss of a batch (in the graph), the targets' depth and what the forward pass cost.
    /// `validation`: also the unweighted, scale-aligned photometric error of the batch.
    fn batch_loss(
        &self,
        net: &dyn TrainableDepth,
        samples: &[&Sample],
        validation: bool,
    ) -> Result<BatchLoss> {
        let (h, w) = (self.height, self.width);
        let b = samples.len();
        let stack = |f: &dyn Fn(&Sample) -> &Vec<f32>, c: usize| -> Result<Tensor> {
            let mut v = Vec::with_capacity(b * c * h * w);
            for s in samples {
                v.extend_from_slice(f(s));
            }
            Tensor::from_vec(v, (b, c, h, w), &self.device).map_err(terr("stack"))
        };
        let img_t = stack(&|s| &s.image_t, 3)?;
        let img_s = stack(&|s| &s.image_s, 3)?;
        let dense = stack(&|s| &s.dense, 1)?;
        let mask = stack(&|s| &s.mask, 1)?;
        let pose: Vec<f32> = samples
            .iter()
            .flat_map(|s| s.pose_s_from_t.map(|x| x as f32))
            .collect();
        let pose = Tensor::from_vec(pose, (b, 3, 4), &self.device).map_err(terr("pose"))?;
        let t0 = Instant::now();
        let mut tape = None;
        let (depth_t, depth_s, images) = self.forward(net, samples, (&img_t, &img_s), &mut tape)?;
        let hints: Vec<f64> = samples.iter().map(|s| s.scale_hint).collect();
        let scale = if self.params.align_scale {
            median_scale(&depth_t, &dense, &hints)?
        } else {
            Tensor::ones((b, 1, 1, 1), DType::F32, &self.device).map_err(terr("scale"))?
        };
        let batch = PairBatch {
            image_t: &img_t,
            image_s: &img_s,
            depth_t: &depth_t,
            depth_s: &depth_s,
            pose_s_from_t: &pose,
            dense: &dense,
            mask: &mask,
            scale: &scale,
        };
        let t1 = Instant::now();
        let out = self_supervised_loss(&self.grid, &batch, &self.params.loss)?;
        let photometric = match validation {
            false => None,
            true => {
                let aligned = median_scale(&depth_t.detach(), &dense, &hints)?;
                let photo_only = LossParams {
                    use_weight: false,
                    ..self.params.loss
                };
                let batch = PairBatch {
                    scale: &aligned,
                    ..batch
                };
                Some(self_supervised_loss(&self.grid, &batch, &photo_only)?.photometric)
            }
        };
        Ok(BatchLoss {
            out,
            depth_t,
            tape,
            images,
            forward_ms: ms(t1 - t0),
            loss_ms: ms(t1.elapsed()),
            photometric,
        })
    }

    /// The total loss of a batch and its gradients, without an update (tests compare paths).
    #[cfg(test)]
    pub(crate) fn loss_and_gradients(
        &self,
        net: &dyn TrainableDepth,
        samples: &[&Sample],
    ) -> Result<(f64, usize, candle_core::backprop::GradStore)> {
        let bl = self.batch_loss(net, samples, false)?;
        let grads = gradients(net, &bl.out.total, bl.tape)?;
        Ok((scalar(&bl.out.total)?, bl.images, grads))
    }

    /// Off: every image of a batch goes through the network, repeats included (the path
    /// before repeats were shared; for comparisons). On by default.
    pub fn share_repeated_images(mut self, on: bool) -> Self {
        self.share_repeats = on;
        self
    }

    fn train_on(&mut self, net: &dyn TrainableDepth, picks: &[usize]) -> Result<StepReport> {
        let samples: Vec<&Sample> = picks.iter().map(|&i| &self.buffer[i]).collect();
        let BatchLoss {
            out,
            tape,
            images,
            forward_ms,
            loss_ms,
            ..
        } = self.batch_loss(net, &samples, false)?;
        let total = scalar(&out.total)?;
        let t2 = Instant::now();
        if total.is_finite() {
            let grads = gradients(net, &out.total, tape)?;
            self.optimizer.step(&grads)?;
        }
        Ok(StepReport {
            step: 0,
            loss: LossTerms {
                total,
                photometric: out.photometric,
                smoothness: out.smoothness,
                geometric: out.geometric,
                depth: out.depth,
            },
            lr: 0.0,
            step_ms: 0.0,
            batch: picks.len(),
            images,
            forward_ms,
            loss_ms,
            backward_ms: ms(t2.elapsed()),
        })
    }
}

fn scalar(t: &Tensor) -> Result<f64> {
    t.to_dtype(DType::F64)
        .and_then(|t| t.to_scalar::<f64>())
        .map_err(terr("total"))
}

/// Adam over `vars`, named by position (their order is the network's, fixed for a run).
fn new_optimizer(params: &AdapterParams, vars: &[Var]) -> Result<Adam> {
    let named = vars
        .iter()
        .enumerate()
        .map(|(i, v)| (format!("var{i}"), v.clone()))
        .collect();
    Ok(Adam::new(
        named,
        AdamParams {
            lr: params.lr,
            beta1: params.beta1,
            beta2: params.beta2,
            eps: 1e-8,
        },
    )?)
}

fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests;
