//! Refiners: the trainable parts of R-DepthNet.
//!
//! * Standard and pointwise convolutions get a **low-rank refiner** (LoRA):
//!   `h = W0 x + (α / r) · B (A x)`, `A ∈ R^{r × Cin·kh·kw}` Gaussian (seeded, std 1/√fan-in),
//!   `B ∈ R^{Cout × r}` zero, so a fresh refiner leaves the network's output unchanged (bit for
//!   bit: `B·(A x)` is exactly zero and adding zero is exact).
//! * Depthwise convolutions get a **per-channel scale-and-shift** `h = s ⊙ (W0 ∗ x + b0) + t`
//!   (`s = 1`, `t = 0` initially), parameterised with a gain `g`
//!   ([`RefinerInit::scale_shift_gain`]): the stored tensors `s̃`, `t̃` give `s = 1 + g·(s̃ − 1)`,
//!   `t = g·t̃`. Adam moves each stored value by about the learning rate per step whatever the
//!   gradient's size, so `g` is the step size of this refiner in the same way α / r is the
//!   LoRA's (g = 1: the plain affine). A depthwise kernel maps each channel to itself through a
//!   k×k filter: its weight is a `C × k²` stack of tiny filters, not a `d × k` linear map between
//!   feature spaces, so a rank-r factorisation `B A` has no meaning there (with k² = 9 or 25 any
//!   rank ≥ k² is full rank, and a low rank couples unrelated channels). A per-channel affine is
//!   the natural low-parameter adapter for such a layer (as in BN-tuning).
//!
//! The refiner is applied to the pre-activation output; the activation follows it. Each
//! refined layer runs as one fused custom op ([`crate::refined_ops`]).

use crate::error::Result;
use crate::kernels::Window;
use crate::layers::{Conv, ConvKind};
use crate::refined_ops::{LoraConvOp, LoraShape, ScaleShiftDwOp};
use candle_core::{DType, Device, Tensor, Var};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// How a refiner is initialised.
#[derive(Debug, Clone, Copy)]
pub struct RefinerInit {
    /// Rank r of the low-rank refiners.
    pub rank: usize,
    /// LoRA α; the update is scaled by α / r.
    pub alpha: f64,
    /// Seed of the Gaussian `A` initialisation.
    pub seed: u64,
    /// Gain g of the depthwise scale-and-shift refiners: the layer applies
    /// `s = 1 + g·(s̃ − 1)`, `t = g·t̃` of its stored `s̃`, `t̃` (1 = the plain affine).
    pub scale_shift_gain: f64,
}

/// Low-rank refiner of a dense or pointwise convolution.
pub struct LowRank {
    /// `[r, Cin·kh·kw]`.
    pub a: Var,
    /// `[Cout, r]`.
    pub b: Var,
    /// α / r.
    pub scale: f64,
    /// `None` for 1×1 convs; the window of a k×k conv (its input is unfolded by im2col).
    pub unfold: Option<Window>,
}

/// Per-channel scale-and-shift refiner of a depthwise convolution.
pub struct ScaleShift {
    /// Stored scale `s̃`, `[C]`, initially ones (the applied scale is `1 + gain·(s̃ − 1)`).
    pub scale: Var,
    /// Stored shift `t̃`, `[C]`, initially zeros (the applied shift is `gain·t̃`).
    pub shift: Var,
    /// Gain g of the parameterisation ([`RefinerInit::scale_shift_gain`]).
    pub gain: f32,
}

/// One layer's refiner.
pub enum Refiner {
    /// LoRA on a dense / pointwise conv.
    LowRank(LowRank),
    /// Scale-and-shift on a depthwise conv.
    ScaleShift(ScaleShift),
}

/// The fused op of a refined layer (see [`crate::refined_ops`]).
pub(crate) enum Fused {
    /// LoRA on a dense / pointwise conv.
    Lora(LoraConvOp),
    /// Scale-and-shift on a depthwise conv.
    ScaleShift(ScaleShiftDwOp),
}

/// A frozen conv with an optional refiner.
pub struct RefinedConv {
    /// The pre-trained layer.
    pub conv: Conv,
    /// Its refiner, if refiners are enabled.
    pub refiner: Option<Refiner>,
}

impl RefinedConv {
    /// Wraps `conv`; `init = None` gives a plain frozen layer. `layer_index` decorrelates the
    /// seeds of different layers.
    pub fn new(conv: Conv, init: Option<&RefinerInit>, layer_index: u64) -> Result<Self> {
        let Some(init) = init else {
            return Ok(Self {
                conv,
                refiner: None,
            });
        };
        let dev = Device::Cpu;
        let refiner = match conv.kind {
            ConvKind::Depthwise => Refiner::ScaleShift(ScaleShift {
                scale: Var::ones(conv.cout, DType::F32, &dev)?,
                shift: Var::zeros(conv.cout, DType::F32, &dev)?,
                gain: init.scale_shift_gain as f32,
            }),
            ConvKind::Pointwise | ConvKind::Dense => {
                let fan_in = conv.cin * conv.win.kh * conv.win.kw;
                let mut rng = rand::rngs::StdRng::seed_from_u64(
                    init.seed ^ (layer_index.wrapping_mul(0x9E37_79B9_7F4A_7C15)),
                );
                let std = 1.0 / (fan_in as f32).sqrt();
                let normal = Normal::new(0.0f32, std)
                    .map_err(|e| crate::NetError::Config(format!("refiner init: {e}")))?;
                let a: Vec<f32> = (0..init.rank * fan_in)
                    .map(|_| normal.sample(&mut rng))
                    .collect();
                let a = Tensor::from_vec(a, (init.rank, fan_in), &dev)?;
                Refiner::LowRank(LowRank {
                    a: Var::from_tensor(&a)?,
                    b: Var::zeros((conv.cout, init.rank), DType::F32, &dev)?,
                    scale: init.alpha / init.rank as f64,
                    unfold: (conv.kind == ConvKind::Dense).then_some(conv.win),
                })
            }
        };
        Ok(Self {
            conv,
            refiner: Some(refiner),
        })
    }

    /// Forward pass: the frozen layer plus the refiner, then the activation (one fused op).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = x.contiguous()?;
        let Some((op, p1, p2)) = self.fused(x.track_op()) else {
            return self.conv.forward(&x);
        };
        let y = match op {
            Fused::ScaleShift(op) => x.apply_op3(p1.as_tensor(), p2.as_tensor(), op)?,
            Fused::Lora(op) => x.apply_op3(p1.as_tensor(), p2.as_tensor(), op)?,
        };
        Ok(y)
    }

    /// The fused op of this layer and its two refiner tensors; `None` without a refiner.
    /// `input_grad`: whether the op's backward computes the input's gradient.
    pub(crate) fn fused(&self, input_grad: bool) -> Option<(Fused, &Var, &Var)> {
        let c = &self.conv;
        Some(match self.refiner.as_ref()? {
            Refiner::ScaleShift(ss) => (
                Fused::ScaleShift(ScaleShiftDwOp {
                    w: c.frozen(),
                    channels: c.cout,
                    win: c.win,
                    act: c.act,
                    gain: ss.gain,
                    input_grad,
                }),
                &ss.scale,
                &ss.shift,
            ),
            Refiner::LowRank(lr) => (
                Fused::Lora(LoraConvOp {
                    w: c.frozen(),
                    shape: lr.unfold.map_or(LoraShape::Pointwise, LoraShape::Dense),
                    cin: c.cin,
                    cout: c.cout,
                    rank: lr.a.dims()[0],
                    scale: lr.scale as f32,
                    act: c.act,
                    input_grad,
                }),
                &lr.a,
                &lr.b,
            ),
        })
    }

    /// Appends this layer's trainable tensors as `(name, var)`.
    pub fn collect_vars(&self, out: &mut Vec<(String, Var)>) {
        let name = &self.conv.name;
        match &self.refiner {
            None => {}
            Some(Refiner::LowRank(lr)) => {
                out.push((format!("{name}.lora_a"), lr.a.clone()));
                out.push((format!("{name}.lora_b"), lr.b.clone()));
            }
            Some(Refiner::ScaleShift(ss)) => {
                out.push((format!("{name}.scale"), ss.scale.clone()));
                out.push((format!("{name}.shift"), ss.shift.clone()));
            }
        }
    }
}
