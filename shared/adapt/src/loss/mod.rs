//! The self-supervised online-learning loss (paper §III-E), differentiable in candle.
//!
//! `L = W_s·L_p + λ1·L_s + M·(λ2·L_g + λ3·L_d)`, each term averaged over its pixels:
//! * `L_p = α/2·(1 − SSIM₃ₓ₃(I_t, I_t')) + (1 − α)·|I_t − I_t'|` (channel mean), with `I_t'` the
//!   source image warped into the target with `D_t` and the SLAM pose; weighted by
//!   `W_s = 1 − |D'_{t−1} − D_t^{t−1}| / (D'_{t−1} + D_t^{t−1})`, recomputed in the graph from the
//!   current depths and **detached** (a weight, not a term to be minimised by the network);
//!   averaged over the pixels that project inside the source view.
//! * `L_s`: edge-aware smoothness of the mean-normalised target depth.
//! * `L_g = |D'_{t−1} − D_t^{t−1}| / (D'_{t−1} + D_t^{t−1})` over valid pixels with `M = 1`.
//! * `L_d = |1/D_t − 1/D_d|` over pixels where the densified depth is valid and `M = 1`.
//!
//! ## Scale
//! (`AdapterParams::align_scale`, config `adapt.loss.align_scale`, default **off**.)
//! The SLAM's poses and `D_d` share one (arbitrary monocular) scale, the network's depth has its
//! own. Every depth entering the loss is first multiplied by a **per-sample, detached** factor
//! `scale = median(D_d) / median(D_t)` over the valid SDD pixels ([`median_scale`]), which
//! brings the network's depth into SLAM units. The warp, `L_g` and `L_d` are then consistent
//! with the SLAM translation, while the network is not asked to learn the SLAM's arbitrary
//! scale (the paper's §V "effect of depth scale" shows the scale matters little). When a sample
//! has no valid SDD pixel, the factor falls back to the map-point/network ratio the caller
//! gives, or 1.

pub mod fused;
mod photo_f32;
pub mod ssim;
pub mod warp;

#[cfg(test)]
mod tests;

use crate::error::{AdaptError, Result};
use candle_core::Tensor;
pub use warp::{bilinear_sample, project, PixelGrid, Projection};

/// Weights and switches of the loss.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossParams {
    /// α of the photometric term (paper: 0.85).
    pub alpha: f64,
    /// λ1, smoothness (paper: 0.1).
    pub lambda_smooth: f64,
    /// λ2, geometry consistency (paper: 0.1).
    pub lambda_geometric: f64,
    /// λ3, densified depth (paper: 0.1); 0 = "w/o SDD".
    pub lambda_depth: f64,
    /// Weight L_p by W_s; false = "w/o DCE" (with M all ones).
    pub use_weight: bool,
}

impl Default for LossParams {
    fn default() -> Self {
        Self {
            alpha: 0.85,
            lambda_smooth: 0.1,
            lambda_geometric: 0.1,
            lambda_depth: 0.1,
            use_weight: true,
        }
    }
}

/// One batch of keyframe pairs, all tensors on one device and dtype, B samples of H×W.
#[derive(Debug, Clone, Copy)]
pub struct PairBatch<'a> {
    /// Target (keyframe) images, B×3×H×W in [0, 1].
    pub image_t: &'a Tensor,
    /// Source (neighbour) images, B×3×H×W in [0, 1].
    pub image_s: &'a Tensor,
    /// Network depth of the targets, B×1×H×W (the tensor gradients flow to).
    pub depth_t: &'a Tensor,
    /// Network depth of the sources, B×1×H×W (with or without gradients).
    pub depth_s: &'a Tensor,
    /// `[R | t]` mapping target-camera points into the source camera, B×3×4, SLAM units.
    pub pose_s_from_t: &'a Tensor,
    /// Densified (or sparse) SDD depth of the targets, B×1×H×W, SLAM units, 0 = invalid.
    pub dense: &'a Tensor,
    /// DCE consistency mask M of the targets, B×1×H×W in {0, 1}.
    pub mask: &'a Tensor,
    /// Per-sample factor from network depth to SLAM units, B×1×1×1, detached.
    pub scale: &'a Tensor,
}

/// The loss and its terms (each already multiplied by its λ in `total` only).
#[derive(Debug, Clone)]
pub struct LossOutput {
    /// Scalar total loss (in the graph).
    pub total: Tensor,
    /// Mean of W_s·L_p.
    pub photometric: f64,
    /// L_s (before λ1).
    pub smoothness: f64,
    /// L_g (before λ2).
    pub geometric: f64,
    /// L_d (before λ3).
    pub depth: f64,
}

fn tensor_err(op: &'static str) -> impl Fn(candle_core::Error) -> AdaptError {
    move |source| AdaptError::Tensor { op, source }
}

/// Mean of `x` over the pixels where `mask` is 1 (0 if none); both B×C×H×W broadcastable.
fn masked_mean(x: &Tensor, mask: &Tensor) -> candle_core::Result<Tensor> {
    let num = x.broadcast_mul(mask)?.sum_all()?;
    let den = mask.broadcast_as(x.shape())?.sum_all()?.affine(1.0, 1e-7)?;
    num.div(&den)
}

/// Computes the total loss of a batch (see the module docs for the exact definition).
pub fn self_supervised_loss(
    grid: &PixelGrid,
    batch: &PairBatch<'_>,
    params: &LossParams,
) -> Result<LossOutput> {
    compute(grid, batch, params, true).map_err(tensor_err("self_supervised_loss"))
}

/// The same loss composed of plain candle ops (no fused kernels): the reference the fused
/// path is tested against.
pub fn self_supervised_loss_reference(
    grid: &PixelGrid,
    batch: &PairBatch<'_>,
    params: &LossParams,
) -> Result<LossOutput> {
    compute(grid, batch, params, false).map_err(tensor_err("self_supervised_loss_reference"))
}

fn compute(
    grid: &PixelGrid,
    b: &PairBatch<'_>,
    p: &LossParams,
    fused: bool,
) -> candle_core::Result<LossOutput> {
    let d_t = b.depth_t.broadcast_mul(b.scale)?;
    let d_s = b.depth_s.broadcast_mul(b.scale)?;
    let (proj, warped, d_s_at) = if fused {
        let (u, v, depth, valid) = fused::project_fused(grid.intrinsics, &d_t, b.pose_s_from_t)?;
        let warped = fused::bilinear_fused(b.image_s, &u, &v)?;
        let d_s_at = fused::bilinear_fused(&d_s, &u, &v)?;
        (Projection { u, v, depth, valid }, warped, d_s_at)
    } else {
        let proj = project(grid, &d_t, b.pose_s_from_t)?;
        let warped = bilinear_sample(b.image_s, &proj.u, &proj.v)?;
        let d_s_at = bilinear_sample(&d_s, &proj.u, &proj.v)?;
        (proj, warped, d_s_at)
    };
    let valid = proj
        .valid
        .mul(&d_s_at.detach().gt(0.0)?.to_dtype(d_t.dtype())?)?;

    // Geometry inconsistency and its weight.
    let diff_depth = d_s_at
        .sub(&proj.depth)?
        .abs()?
        .div(&d_s_at.add(&proj.depth)?.clamp(1e-6, f64::INFINITY)?)?
        .clamp(0.0, 1.0)?;
    let weight = if p.use_weight {
        diff_depth.detach().affine(-1.0, 1.0)?
    } else {
        diff_depth.detach().ones_like()?
    };

    // Photometric term.
    let photo = if fused {
        fused::photometric_fused(b.image_t, &warped, p.alpha)?
    } else {
        let l1 = b.image_t.sub(&warped)?.abs()?.clamp(0.0, 1.0)?;
        let ssim = ssim::ssim_dissimilarity(b.image_t, &warped)?;
        ssim.affine(p.alpha, 0.0)?
            .add(&l1.affine(1.0 - p.alpha, 0.0)?)?
            .mean_keepdim(1)?
    };
    let l_p = masked_mean(&photo.mul(&weight)?, &valid)?;

    let l_s = ssim::edge_aware_smoothness(b.depth_t, b.image_t)?;

    let consistent = valid.mul(b.mask)?;
    let l_g = masked_mean(&diff_depth, &consistent)?;

    let dense_valid = b.dense.gt(0.0)?.to_dtype(d_t.dtype())?.mul(b.mask)?;
    let inv_dense = b
        .dense
        .clamp(1e-6, f64::INFINITY)?
        .recip()?
        .mul(&dense_valid)?;
    let inv_pred = d_t.clamp(1e-6, f64::INFINITY)?.recip()?;
    let l_d = masked_mean(&inv_pred.sub(&inv_dense)?.abs()?, &dense_valid)?;

    let mut total = l_p
        .add(&l_s.affine(p.lambda_smooth, 0.0)?)?
        .add(&l_g.affine(p.lambda_geometric, 0.0)?)?;
    if p.lambda_depth != 0.0 {
        total = total.add(&l_d.affine(p.lambda_depth, 0.0)?)?;
    }
    let scalar = |t: &Tensor| -> candle_core::Result<f64> {
        t.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>()
    };
    Ok(LossOutput {
        photometric: scalar(&l_p)?,
        smoothness: scalar(&l_s)?,
        geometric: scalar(&l_g)?,
        depth: scalar(&l_d)?,
        total,
    })
}

/// Per-sample detached scale `median(dense) / median(depth)` over pixels where `dense > 0`
/// and `depth > 0` (B×1×H×W each); samples without such pixels get `fallback[b]` (or 1).
pub fn median_scale(depth: &Tensor, dense: &Tensor, fallback: &[f64]) -> Result<Tensor> {
    let run = || -> candle_core::Result<Tensor> {
        let (bsz, _, _, _) = depth.dims4()?;
        let dv = depth
            .detach()
            .to_dtype(candle_core::DType::F32)?
            .flatten_from(1)?;
        let sv = dense
            .detach()
            .to_dtype(candle_core::DType::F32)?
            .flatten_from(1)?;
        let dv: Vec<Vec<f32>> = dv.to_vec2()?;
        let sv: Vec<Vec<f32>> = sv.to_vec2()?;
        let mut out = Vec::with_capacity(bsz);
        for (i, (d, s)) in dv.iter().zip(&sv).enumerate() {
            let (mut a, mut c): (Vec<f32>, Vec<f32>) = d
                .iter()
                .zip(s)
                .filter(|(x, y)| **x > 0.0 && **y > 0.0 && x.is_finite() && y.is_finite())
                .map(|(x, y)| (*x, *y))
                .unzip();
            let f = if a.is_empty() {
                fallback.get(i).copied().unwrap_or(1.0)
            } else {
                median(&mut c) / median(&mut a).max(1e-12)
            };
            out.push(f);
        }
        Tensor::from_vec(out, (bsz, 1, 1, 1), depth.device())?.to_dtype(depth.dtype())
    };
    run().map_err(tensor_err("median_scale"))
}

fn median(v: &mut [f32]) -> f64 {
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
    *m as f64
}
