//! Inference-time layers: a frozen conv with its refiner folded into the weights, run straight
//! on caller-owned buffers (no candle tensors, no autograd, no allocation once warm).
//!
//! For inference a LoRA refiner is folded once into an effective weight `W0 + (α/r)·B·A` and a
//! depthwise scale-and-shift into `s·w`, `s·b + t` — with the same functions the fused training
//! ops use, so both paths run on identical weights. The fold is redone only when the refiner
//! values change (checked by comparing against a snapshot of the values it was computed from:
//! a refiner swap or an optimiser step is picked up before the next inference). A refiner that
//! is the identity (`B = 0`, or `s = 1, t = 0`) is not folded at all: the layer then runs on
//! the frozen weights themselves, bit for bit like the network without refiners.

use crate::error::{NetError, Result};
use crate::kernels::{
    activation::Activation,
    depthwise::{self, DwShape},
    im2col::{self, DenseShape},
    pointwise, Window,
};
use crate::layers::{Conv, ConvKind};
use crate::ops::FrozenWeights;
use crate::refined_ops::{fold_lora, fold_scale_shift};
use crate::refiner::{RefinedConv, Refiner};
use candle_core::{Storage, Tensor};
use std::sync::Arc;

/// One conv layer of the inference path.
pub(crate) struct FoldedConv {
    /// Shape class.
    pub kind: ConvKind,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Window geometry.
    pub win: Window,
    /// Fused activation.
    pub act: Activation,
    frozen: Arc<FrozenWeights>,
    merged: Option<FrozenWeights>,
    snapshot: Vec<u32>,
    folded_once: bool,
}

/// Runs `f` on the contiguous CPU data of `t` without copying it.
fn with_slice<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let (st, l) = t.storage_and_layout();
    let Storage::Cpu(c) = &*st else {
        return Err(NetError::Input(
            "refiner tensors must live on the CPU".into(),
        ));
    };
    let d = c.as_slice::<f32>()?;
    let Some((a, b)) = l.contiguous_offsets() else {
        return Err(NetError::Input("refiner tensor is not contiguous".into()));
    };
    Ok(f(&d[a..b]))
}

/// Whether `snap` holds exactly the bits of `parts`, in order.
fn same_bits(snap: &[u32], parts: [&[f32]; 2]) -> bool {
    snap.len() == parts[0].len() + parts[1].len()
        && parts[0]
            .iter()
            .chain(parts[1])
            .zip(snap)
            .all(|(v, &s)| v.to_bits() == s)
}

impl FoldedConv {
    /// The frozen layer, not yet folded.
    pub fn new(conv: &Conv) -> Self {
        Self {
            kind: conv.kind,
            cin: conv.cin,
            cout: conv.cout,
            win: conv.win,
            act: conv.act,
            frozen: conv.frozen(),
            merged: None,
            snapshot: Vec::new(),
            folded_once: false,
        }
    }

    /// The weights the layer runs on (folded, or the frozen ones).
    pub fn weights(&self) -> &FrozenWeights {
        self.merged.as_ref().unwrap_or(&self.frozen)
    }

    /// Re-folds the refiner of `layer` if its values changed since the last fold.
    pub fn refresh(&mut self, layer: &RefinedConv) -> Result<()> {
        let Some(refiner) = &layer.refiner else {
            self.merged = None;
            return Ok(());
        };
        let (p, q) = match refiner {
            Refiner::LowRank(lr) => (lr.a.as_tensor(), lr.b.as_tensor()),
            Refiner::ScaleShift(ss) => (ss.scale.as_tensor(), ss.shift.as_tensor()),
        };
        let unchanged = with_slice(p, |p| {
            with_slice(q, |q| self.folded_once && same_bits(&self.snapshot, [p, q]))
        })??;
        if unchanged {
            return Ok(());
        }
        let fold = with_slice(p, |p| {
            with_slice(q, |q| {
                self.snapshot.clear();
                self.snapshot.extend(p.iter().chain(q).map(|v| v.to_bits()));
                self.fold(refiner, p, q)
            })
        })??;
        // A failed fold leaves the layer marked unfolded, so the next call retries it.
        self.folded_once = false;
        self.merged = fold?;
        self.folded_once = true;
        Ok(())
    }

    /// The folded weights for refiner values `p`, `q` (`None` = identity refiner).
    fn fold(&self, refiner: &Refiner, p: &[f32], q: &[f32]) -> Result<Option<FrozenWeights>> {
        let kk = self.win.kh * self.win.kw;
        match refiner {
            Refiner::LowRank(lr) => {
                if q.iter().all(|&v| v == 0.0) {
                    return Ok(None);
                }
                let k = self.cin * kk;
                let rank = lr.a.dims()[0];
                let mut w = self.frozen.weight.clone();
                if !fold_lora(&mut w, self.cout, k, rank, lr.scale as f32, p, q) {
                    return Err(NetError::Input(
                        "refiner shapes do not match the layer".into(),
                    ));
                }
                Ok(Some(FrozenWeights {
                    weight: w,
                    bias: self.frozen.bias.clone(),
                }))
            }
            Refiner::ScaleShift(ss) => {
                if p.iter().all(|&v| v == 1.0) && q.iter().all(|&v| v == 0.0) {
                    return Ok(None);
                }
                if p.len() != self.cout || q.len() != self.cout {
                    return Err(NetError::Input(
                        "scale-shift refiner size does not match the layer".into(),
                    ));
                }
                let (weight, bias) =
                    fold_scale_shift(&self.frozen.weight, &self.frozen.bias, kk, p, q, ss.gain);
                Ok(Some(FrozenWeights { weight, bias }))
            }
        }
    }

    /// Output size for an `h × w` input.
    pub fn out_hw(&self, (h, w): (usize, usize)) -> (usize, usize) {
        match self.kind {
            ConvKind::Pointwise => (h, w),
            _ => self.win.output_size(h, w),
        }
    }

    /// A dense conv through im2col (into `cols`) + GEMM; `false` on a size mismatch.
    fn run_im2col(
        &self,
        x: &[f32],
        (h, w): (usize, usize),
        o: &mut [f32],
        cols: &mut Vec<f32>,
        residual: Option<&[f32]>,
    ) -> bool {
        let (ho, wo) = self.win.output_size(h, w);
        let s = DenseShape {
            n: 1,
            cin: self.cin,
            cout: self.cout,
            h,
            w,
            win: self.win,
        };
        let k = s.col_rows();
        if cols.len() < k * ho * wo {
            cols.resize(k * ho * wo, 0.0);
        }
        let c = &mut cols[..k * ho * wo];
        im2col::im2col(&s, x, c);
        let wt = self.weights();
        pointwise::conv_gemm(
            self.cout,
            k,
            ho * wo,
            &wt.weight,
            c,
            &wt.bias,
            self.act,
            residual,
            o,
        )
    }

    /// Runs this depthwise layer on `nearest×2(low) + skip` without forming the sum
    /// (`low_hw` is the size of `low`); `false` when the layer or sizes do not allow it (the
    /// caller then materialises the sum and calls [`Self::run`]).
    pub fn run_upsampled_add(
        &self,
        low: &[f32],
        low_hw: (usize, usize),
        skip: &[f32],
        out: &mut Vec<f32>,
    ) -> Result<Option<(usize, usize)>> {
        if self.kind != ConvKind::Depthwise || self.win.stride != 1 {
            return Ok(None);
        }
        let hw = (2 * low_hw.0, 2 * low_hw.1);
        let (ho, wo) = self.out_hw(hw);
        let n_out = self.cout * ho * wo;
        if out.len() < n_out {
            out.resize(n_out, 0.0);
        }
        let s = DwShape {
            planes: self.cin,
            channels: self.cin,
            h: hw.0,
            w: hw.1,
            win: self.win,
        };
        let wt = self.weights();
        let ok = depthwise::forward_upsampled_add(
            &s,
            low,
            skip,
            &wt.weight,
            &wt.bias,
            self.act,
            &mut out[..n_out],
        );
        Ok(ok.then_some((ho, wo)))
    }

    /// Runs the layer on one image `x` (`cin × h × w`) into `out` (`cout × ho × wo`, resized
    /// when short), adding `residual` after the activation when given. `cols` is the im2col
    /// scratch of dense layers. Returns the output size.
    pub fn run(
        &self,
        x: &[f32],
        hw: (usize, usize),
        out: &mut Vec<f32>,
        cols: &mut Vec<f32>,
        residual: Option<&[f32]>,
    ) -> Result<(usize, usize)> {
        let (h, w) = hw;
        let (ho, wo) = self.out_hw(hw);
        let n_out = self.cout * ho * wo;
        if out.len() < n_out {
            out.resize(n_out, 0.0);
        }
        let o = &mut out[..n_out];
        let wt = self.weights();
        let fail = || NetError::Input(format!("layer input {}×{h}×{w} does not fit", self.cin));
        if x.len() < self.cin * h * w {
            return Err(fail());
        }
        let ok = match self.kind {
            ConvKind::Pointwise => pointwise::conv_gemm(
                self.cout,
                self.cin,
                h * w,
                &wt.weight,
                x,
                &wt.bias,
                self.act,
                residual,
                o,
            ),
            ConvKind::Depthwise => {
                if residual.is_some() {
                    return Err(NetError::Input("residual after a depthwise conv".into()));
                }
                let s = DwShape {
                    planes: self.cin,
                    channels: self.cin,
                    h,
                    w,
                    win: self.win,
                };
                depthwise::forward(
                    &s,
                    &x[..self.cin * h * w],
                    &wt.weight,
                    &wt.bias,
                    self.act,
                    o,
                );
                true
            }
            ConvKind::Dense
                if residual.is_none() && depthwise::dense_small_supported(self.cin, &self.win) =>
            {
                depthwise::dense_small_forward(
                    self.cin, self.cout, hw, self.win, x, &wt.weight, &wt.bias, self.act, o,
                )
            }
            ConvKind::Dense => self.run_im2col(x, hw, o, cols, residual),
        };
        if !ok {
            return Err(fail());
        }
        Ok((ho, wo))
    }
}
