//! 3×3 SSIM and the edge-aware smoothness term, written with shifted slices so that every
//! op has a backward pass in candle (its `avg_pool2d` has none for stride 1).

use candle_core::{Tensor, D};

/// Pads B×C×H×W by one pixel on each side with reflection (as `nn.ReflectionPad2d(1)`).
fn reflect_pad1(x: &Tensor) -> candle_core::Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    let x = Tensor::cat(&[&x.narrow(3, 1, 1)?, x, &x.narrow(3, w - 2, 1)?], 3)?;
    Tensor::cat(&[&x.narrow(2, 1, 1)?, &x, &x.narrow(2, h - 2, 1)?], 2)
}

/// 3×3 mean filter with reflection padding; same size as the input.
pub fn box3(x: &Tensor) -> candle_core::Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    let p = reflect_pad1(x)?;
    let mut acc: Option<Tensor> = None;
    for dy in 0..3 {
        for dx in 0..3 {
            let s = p.narrow(2, dy, h)?.narrow(3, dx, w)?;
            acc = Some(match acc {
                None => s,
                Some(a) => a.add(&s)?,
            });
        }
    }
    match acc {
        Some(a) => a.affine(1.0 / 9.0, 0.0),
        None => candle_core::bail!("box3: empty window"),
    }
}

/// Per-pixel SSIM dissimilarity `clamp((1 − SSIM)/2, 0, 1)` over 3×3 windows (SC-Depth).
pub fn ssim_dissimilarity(x: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    const C1: f64 = 0.01 * 0.01;
    const C2: f64 = 0.03 * 0.03;
    let mu_x = box3(x)?;
    let mu_y = box3(y)?;
    let sigma_x = box3(&x.sqr()?)?.sub(&mu_x.sqr()?)?;
    let sigma_y = box3(&y.sqr()?)?.sub(&mu_y.sqr()?)?;
    let sigma_xy = box3(&x.mul(y)?)?.sub(&mu_x.mul(&mu_y)?)?;
    let n = mu_x
        .mul(&mu_y)?
        .affine(2.0, C1)?
        .mul(&sigma_xy.affine(2.0, C2)?)?;
    let d = mu_x
        .sqr()?
        .add(&mu_y.sqr()?)?
        .affine(1.0, C1)?
        .mul(&sigma_x.add(&sigma_y)?.affine(1.0, C2)?)?;
    n.div(&d)?.affine(-0.5, 0.5)?.clamp(0.0, 1.0)
}

/// Edge-aware smoothness of mean-normalised depth (B×1×H×W) against the image (B×C×H×W):
/// `mean|∂x D*|·e^{−|∂x I|} + mean|∂y D*|·e^{−|∂y I|}`, `D* = D / mean(D)` per sample.
pub fn edge_aware_smoothness(depth: &Tensor, image: &Tensor) -> candle_core::Result<Tensor> {
    let (_, _, h, w) = depth.dims4()?;
    let mean = depth.mean_keepdim(D::Minus1)?.mean_keepdim(D::Minus2)?;
    let norm = depth.broadcast_div(&mean.affine(1.0, 1e-7)?)?;
    let dx = |t: &Tensor| -> candle_core::Result<Tensor> {
        t.narrow(3, 0, w - 1)?.sub(&t.narrow(3, 1, w - 1)?)?.abs()
    };
    let dy = |t: &Tensor| -> candle_core::Result<Tensor> {
        t.narrow(2, 0, h - 1)?.sub(&t.narrow(2, 1, h - 1)?)?.abs()
    };
    let gx_img = dx(image)?.mean_keepdim(1)?.neg()?.exp()?;
    let gy_img = dy(image)?.mean_keepdim(1)?.neg()?.exp()?;
    let sx = dx(&norm)?.mul(&gx_img)?.mean_all()?;
    let sy = dy(&norm)?.mul(&gy_img)?.mean_all()?;
    sx.add(&sy)
}
