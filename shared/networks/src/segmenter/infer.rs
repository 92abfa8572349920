//! The inference path of [`Segmenter`]: the layers run straight on reused buffers (no candle
//! tensors, no allocation once warm).
//!
//! Rewrites (exact up to float rounding): residual adds run in the projection's GEMM epilogue;
//! the ASPP's image-pooling branch is constant over the image, so its share of the projection
//! (`W_pool · pooled`) is folded into the projection bias instead of being broadcast,
//! concatenated and multiplied at every pixel.

use super::{Segmentation, Segmenter};
use crate::error::{NetError, Result};
use crate::folded::FoldedConv;
use crate::kernels::activation::Activation;
use crate::kernels::pointwise::conv_gemm;
use crate::kernels::resize::{bilinear_taps, upsample_argmax_with, ArgmaxScratch, Tap};

/// Layers and buffers of one forward pass.
pub(super) struct SegPlan {
    stem: FoldedConv,
    blocks: Vec<(Vec<FoldedConv>, bool)>,
    pre: Vec<FoldedConv>,
    branch: FoldedConv,
    pooled: FoldedConv,
    /// Projection columns that multiply the feature branch, `[cout, branch.cout]`.
    proj_branch: Vec<f32>,
    /// Projection columns that multiply the pooled branch, `[cout, pooled.cout]`.
    proj_pooled: Vec<f32>,
    proj_bias: Vec<f32>,
    proj_cout: usize,
    proj_act: Activation,
    classifier: FoldedConv,
    bufs: [Vec<f32>; 3],
    cols: Vec<f32>,
    mean: Vec<f32>,
    pooled_out: Vec<f32>,
    bias_eff: Vec<f32>,
    taps: ((usize, usize), Vec<Tap>, Vec<Tap>),
    argmax: ArgmaxScratch,
}

impl SegPlan {
    /// Builds the plan of `seg`'s layers.
    pub(super) fn new(seg: &Segmenter) -> Result<Self> {
        let h = &seg.head;
        let (pc, bc, cin) = (h.pooled.cout, h.branch.cout, h.project.cin);
        if pc + bc != cin {
            return Err(NetError::Config(format!(
                "ASPP projection takes {cin} channels, branches give {bc} + {pc}"
            )));
        }
        let (boff, poff) = if h.pooled_first { (pc, 0) } else { (0, bc) };
        let w = &h.project.frozen().weight;
        let b = h.project.frozen().bias.clone();
        let cout = h.project.cout;
        let mut proj_branch = Vec::with_capacity(cout * bc);
        let mut proj_pooled = Vec::with_capacity(cout * pc);
        for o in 0..cout {
            proj_branch.extend_from_slice(&w[o * cin + boff..o * cin + boff + bc]);
            proj_pooled.extend_from_slice(&w[o * cin + poff..o * cin + poff + pc]);
        }
        Ok(Self {
            stem: FoldedConv::new(&seg.stem),
            blocks: seg
                .blocks
                .iter()
                .map(|b| (b.layers.iter().map(FoldedConv::new).collect(), b.residual))
                .collect(),
            pre: h.pre.iter().map(FoldedConv::new).collect(),
            branch: FoldedConv::new(&h.branch),
            pooled: FoldedConv::new(&h.pooled),
            proj_branch,
            proj_pooled,
            proj_bias: b,
            proj_cout: cout,
            proj_act: h.project.act,
            classifier: FoldedConv::new(&h.classifier),
            bufs: [Vec::new(), Vec::new(), Vec::new()],
            cols: Vec::new(),
            mean: Vec::new(),
            pooled_out: Vec::new(),
            bias_eff: Vec::new(),
            taps: ((0, 0), Vec::new(), Vec::new()),
            argmax: ArgmaxScratch::default(),
        })
    }

    /// Logits `C × h × w` of the normalised planar input `x` (`3 × H × W`): returns the
    /// buffer index holding them and their size.
    fn logits(&mut self, x: &[f32], hw: (usize, usize)) -> Result<(usize, (usize, usize))> {
        let Self {
            stem,
            blocks,
            pre,
            bufs,
            cols,
            ..
        } = self;
        let mut hw = stem.run(x, hw, &mut bufs[0], cols, None)?;
        let mut cur = 0;
        for (layers, residual) in blocks.iter() {
            let mut src = cur;
            for (i, l) in layers.iter().enumerate() {
                let dst = (0..3).find(|&k| k != cur && k != src).unwrap_or(0);
                let res = (*residual && i + 1 == layers.len()).then_some(cur);
                hw = step(l, bufs, cols, src, dst, res, hw)?;
                src = dst;
            }
            cur = src;
        }
        for l in pre.iter() {
            let dst = (cur + 1) % 3;
            hw = step(l, bufs, cols, cur, dst, None, hw)?;
            cur = dst;
        }
        self.head(cur, hw)
    }

    /// ASPP head and classifier on the features in buffer `feat`.
    fn head(&mut self, feat: usize, hw: (usize, usize)) -> Result<(usize, (usize, usize))> {
        let n = hw.0 * hw.1;
        let Self {
            branch,
            pooled,
            proj_branch,
            proj_pooled,
            proj_bias,
            proj_cout,
            proj_act,
            classifier,
            bufs,
            cols,
            mean,
            pooled_out,
            bias_eff,
            ..
        } = self;
        let c = branch.cin;
        let (bi, pi) = ((feat + 1) % 3, (feat + 2) % 3);
        let f = &bufs[feat];
        if f.len() < c * n {
            return Err(NetError::Input("ASPP input size mismatch".into()));
        }
        mean.clear();
        mean.extend((0..c).map(|ch| {
            let s: f64 = f[ch * n..(ch + 1) * n].iter().map(|&v| f64::from(v)).sum();
            (s / n as f64) as f32
        }));
        step(branch, bufs, cols, feat, bi, None, hw)?;
        pooled.run(mean, (1, 1), pooled_out, cols, None)?;
        let pc = pooled.cout;
        bias_eff.clear();
        for o in 0..*proj_cout {
            let w = &proj_pooled[o * pc..(o + 1) * pc];
            let dot: f32 = w.iter().zip(pooled_out.iter()).map(|(a, b)| a * b).sum();
            bias_eff.push(proj_bias[o] + dot);
        }
        let mut out = std::mem::take(&mut bufs[pi]);
        if out.len() < *proj_cout * n {
            out.resize(*proj_cout * n, 0.0);
        }
        let ok = conv_gemm(
            *proj_cout,
            branch.cout,
            n,
            proj_branch,
            &bufs[bi],
            bias_eff,
            *proj_act,
            None,
            &mut out,
        );
        bufs[pi] = out;
        if !ok {
            return Err(NetError::Input("ASPP projection size mismatch".into()));
        }
        let lhw = step(classifier, bufs, cols, pi, bi, None, hw)?;
        Ok((bi, lhw))
    }
}

/// Runs `layer` from buffer `src` into buffer `dst` (adding buffer `res` after the activation
/// when given); `dst` must differ from `src` and `res`.
fn step(
    layer: &FoldedConv,
    bufs: &mut [Vec<f32>; 3],
    cols: &mut Vec<f32>,
    src: usize,
    dst: usize,
    res: Option<usize>,
    hw: (usize, usize),
) -> Result<(usize, usize)> {
    let mut out = std::mem::take(&mut bufs[dst]);
    let r = layer.run(&bufs[src], hw, &mut out, cols, res.map(|k| &bufs[k][..]));
    bufs[dst] = out;
    r
}

impl Segmenter {
    /// Class ids and confidence at `size` (image `(width, height)`) for an already normalised
    /// planar `3 × H × W` input, on the inference path; no instances. This is what the TFLite
    /// graph computes (network, bilinear resize, arg-max).
    pub fn classify_normalized_into(
        &mut self,
        x: &[f32],
        (width, height): (usize, usize),
        out: &mut Segmentation,
    ) -> Result<()> {
        let (h, w) = self.input_hw;
        if x.len() != 3 * h * w || width == 0 || height == 0 {
            return Err(NetError::Input(format!(
                "segmenter input must be 3×{h}×{w} values and a non-empty image, got {} values, {width}×{height}",
                x.len()
            )));
        }
        let pool = self.pool.clone();
        let align = self.align_corners;
        let classes = self.num_classes;
        let Some(plan) = self.plan.as_mut() else {
            return Err(NetError::Config("segmenter inference plan missing".into()));
        };
        pool.install(|| {
            let (li, lhw) = plan.logits(x, (h, w))?;
            if plan.taps.0 != (width, height) {
                plan.taps = (
                    (width, height),
                    bilinear_taps(lhw.0, height, align),
                    bilinear_taps(lhw.1, width, align),
                );
            }
            out.width = width;
            out.height = height;
            out.classes.resize(width * height, 0);
            out.confidence.resize(width * height, 0.0);
            upsample_argmax_with(
                &plan.bufs[li][..classes * lhw.0 * lhw.1],
                classes,
                lhw,
                &plan.taps.1,
                &plan.taps.2,
                &mut out.classes,
                &mut out.confidence,
                &mut plan.argmax,
            );
            Ok(())
        })
    }
}
