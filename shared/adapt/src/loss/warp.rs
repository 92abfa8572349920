//! Differentiable inverse warping: lift target pixels with their depth, move them with the
//! relative pose, project into the source view and sample the source bilinearly.
//!
//! candle has no `grid_sample`; [`bilinear_sample`] gathers the four neighbours on flattened
//! indices (computed from the *detached* coordinates) and blends them with fractional weights
//! that stay in the graph, so gradients reach the sampling coordinates and, through them,
//! the depth.

use candle_core::{DType, Device, Tensor, D};

/// Constant per-resolution data of the warp: `K`, and `K⁻¹·[u, v, 1]ᵀ` for every pixel.
#[derive(Debug, Clone)]
pub struct PixelGrid {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Intrinsics, 3×3.
    pub k: Tensor,
    /// Unit-depth rays, 3×(H·W).
    pub rays: Tensor,
    /// `(fx, fy, cx, cy)` (for the fused ops).
    pub intrinsics: [f64; 4],
}

impl PixelGrid {
    /// Builds the grid for intrinsics `(fx, fy, cx, cy)` at `width`×`height`.
    pub fn new(
        intrinsics: [f64; 4],
        width: usize,
        height: usize,
        dtype: DType,
        device: &Device,
    ) -> candle_core::Result<Self> {
        let [fx, fy, cx, cy] = intrinsics;
        let n = width * height;
        let mut rays = vec![0f64; 3 * n];
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                rays[i] = (x as f64 - cx) / fx;
                rays[n + i] = (y as f64 - cy) / fy;
                rays[2 * n + i] = 1.0;
            }
        }
        let rays = Tensor::from_vec(rays, (3, n), device)?.to_dtype(dtype)?;
        let k = Tensor::from_vec(
            vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            (3, 3),
            device,
        )?
        .to_dtype(dtype)?;
        Ok(Self {
            width,
            height,
            k,
            rays,
            intrinsics,
        })
    }
}

/// The target pixels seen from the source camera.
#[derive(Debug, Clone)]
pub struct Projection {
    /// Source-image x of each target pixel, B×1×H×W (differentiable).
    pub u: Tensor,
    /// Source-image y, B×1×H×W (differentiable).
    pub v: Tensor,
    /// Depth of the moved point in the source camera, `D_t^{t−1}`, B×1×H×W (differentiable).
    pub depth: Tensor,
    /// 1 where the point is in front of the source camera and inside its image, B×1×H×W.
    pub valid: Tensor,
}

/// Projects the target pixels with depth `depth_t` (B×1×H×W) and the pose `pose` (B×3×4,
/// `[R | t]` mapping target-camera points into the source camera) into the source view.
pub fn project(
    grid: &PixelGrid,
    depth_t: &Tensor,
    pose: &Tensor,
) -> candle_core::Result<Projection> {
    let (b, _, h, w) = depth_t.dims4()?;
    let n = h * w;
    let rot = pose.narrow(2, 0, 3)?;
    let trans = pose.narrow(2, 3, 1)?;
    let pts = grid
        .rays
        .unsqueeze(0)?
        .broadcast_mul(&depth_t.reshape((b, 1, n))?)?;
    let moved = rot.matmul(&pts)?.broadcast_add(&trans)?;
    let pix = grid
        .k
        .unsqueeze(0)?
        .broadcast_as((b, 3, 3))?
        .matmul(&moved)?;
    let z = pix.narrow(1, 2, 1)?;
    let z_safe = z.clamp(1e-3, f64::INFINITY)?;
    let u = pix.narrow(1, 0, 1)?.div(&z_safe)?;
    let v = pix.narrow(1, 1, 1)?.div(&z_safe)?;
    let (wm, hm) = ((w - 1) as f64, (h - 1) as f64);
    let ud = u.detach();
    let vd = v.detach();
    let valid = z
        .detach()
        .gt(1e-3)?
        .to_dtype(u.dtype())?
        .mul(&ud.ge(0.0)?.to_dtype(u.dtype())?)?
        .mul(&ud.le(wm)?.to_dtype(u.dtype())?)?
        .mul(&vd.ge(0.0)?.to_dtype(u.dtype())?)?
        .mul(&vd.le(hm)?.to_dtype(u.dtype())?)?;
    let shape = (b, 1, h, w);
    Ok(Projection {
        u: u.reshape(shape)?,
        v: v.reshape(shape)?,
        depth: z.reshape(shape)?,
        valid: valid.reshape(shape)?,
    })
}

/// Samples `src` (B×C×H×W) at the continuous pixel coordinates `u`, `v` (B×1×H×W) with
/// bilinear weights; coordinates are clamped into the image (callers mask the outside).
pub fn bilinear_sample(src: &Tensor, u: &Tensor, v: &Tensor) -> candle_core::Result<Tensor> {
    let (b, c, h, w) = src.dims4()?;
    let n = h * w;
    let u = u.clamp(0.0, (w - 1) as f64 - 1e-6)?.reshape((b, 1, n))?;
    let v = v.clamp(0.0, (h - 1) as f64 - 1e-6)?.reshape((b, 1, n))?;
    let u0 = u.detach().floor()?;
    let v0 = v.detach().floor()?;
    let fx = u.sub(&u0)?;
    let fy = v.sub(&v0)?;
    let one_fx = fx.affine(-1.0, 1.0)?;
    let one_fy = fy.affine(-1.0, 1.0)?;
    let base = v0.affine(w as f64, 0.0)?.add(&u0)?;
    let flat = src.reshape((b, c, n))?;
    let gather = |offset: f64| -> candle_core::Result<Tensor> {
        let idx = base
            .affine(1.0, offset)?
            .clamp(0.0, (n - 1) as f64)?
            .to_dtype(DType::U32)?
            .broadcast_as((b, c, n))?
            .contiguous()?;
        flat.gather(&idx, D::Minus1)
    };
    let top = gather(0.0)?
        .broadcast_mul(&one_fx)?
        .add(&gather(1.0)?.broadcast_mul(&fx)?)?;
    let bottom = gather(w as f64)?
        .broadcast_mul(&one_fx)?
        .add(&gather(w as f64 + 1.0)?.broadcast_mul(&fx)?)?;
    top.broadcast_mul(&one_fy)?
        .add(&bottom.broadcast_mul(&fy)?)?
        .reshape((b, c, h, w))
}
