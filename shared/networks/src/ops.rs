//! candle custom ops over the raw kernels: frozen convolutions whose backward returns only the
//! input gradient (no weight gradient is ever computed for pre-trained weights), activations,
//! nearest-neighbour resize and im2col.

use crate::kernels::{
    activation::Activation,
    depthwise::{self, DwShape},
    im2col::{self, DenseShape},
    pointwise::{self, PwShape},
    resize, Window,
};
use candle_core::{bail, CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor};
use std::sync::Arc;

type CResult<T> = candle_core::Result<T>;

/// A zeroed vector of `n` floats for a kernel output (one place to change the allocation
/// strategy of every op).
pub(crate) fn output_buffer(n: usize) -> Vec<f32> {
    vec![0.0; n]
}

/// The contiguous `f32` data of a storage/layout pair and its 4-D dims.
fn slice4<'a>(s: &'a CpuStorage, l: &Layout, op: &str) -> CResult<(&'a [f32], [usize; 4])> {
    let data = s.as_slice::<f32>()?;
    let Some((a, b)) = l.contiguous_offsets() else {
        bail!("{op}: input must be contiguous")
    };
    let d = l.shape().dims();
    if d.len() != 4 {
        bail!("{op}: expected an N×C×H×W tensor, got shape {:?}", d)
    }
    Ok((&data[a..b], [d[0], d[1], d[2], d[3]]))
}

/// Frozen weights of one convolution layer, shared between the op and its backward op.
#[derive(Debug)]
pub struct FrozenWeights {
    /// Weights, `[Cout, Cin/groups · kh · kw]` flattened.
    pub weight: Vec<f32>,
    /// Bias per output channel (batch norm folded in).
    pub bias: Vec<f32>,
}

/// Depthwise convolution with fused bias and activation; backward gives the input gradient only.
#[derive(Clone)]
pub struct DepthwiseOp {
    /// Frozen weights `[C, kh·kw]`.
    pub w: Arc<FrozenWeights>,
    /// Channels.
    pub channels: usize,
    /// Window geometry.
    pub win: Window,
    /// Activation fused after the bias.
    pub act: Activation,
}

impl CustomOp1 for DepthwiseOp {
    fn name(&self) -> &'static str {
        "sol-depthwise"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let (x, [n, c, h, w]) = slice4(s, l, self.name())?;
        if c != self.channels {
            bail!(
                "sol-depthwise: {c} input channels, layer has {}",
                self.channels
            )
        }
        let (ho, wo) = self.win.output_size(h, w);
        let shape = DwShape {
            planes: n * c,
            channels: c,
            h,
            w,
            win: self.win,
        };
        let mut out = output_buffer(n * c * ho * wo);
        depthwise::forward(&shape, x, &self.w.weight, &self.w.bias, self.act, &mut out);
        Ok((CpuStorage::F32(out), Shape::from((n, c, ho, wo))))
    }
    fn bwd(&self, arg: &Tensor, res: &Tensor, grad: &Tensor) -> CResult<Option<Tensor>> {
        let g = masked_grad(grad, res, self.act)?;
        let (n, c, h, w) = arg.dims4()?;
        let op = DepthwiseBackOp {
            fwd: self.clone(),
            in_dims: [n, c, h, w],
        };
        Ok(Some(g.apply_op1_no_bwd(&op)?))
    }
}

/// Input-gradient kernel of [`DepthwiseOp`].
struct DepthwiseBackOp {
    fwd: DepthwiseOp,
    in_dims: [usize; 4],
}

impl CustomOp1 for DepthwiseBackOp {
    fn name(&self) -> &'static str {
        "sol-depthwise-bwd"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let (g, _) = slice4(s, l, self.name())?;
        let [n, c, h, w] = self.in_dims;
        let shape = DwShape {
            planes: n * c,
            channels: c,
            h,
            w,
            win: self.fwd.win,
        };
        let mut out = output_buffer(n * c * h * w);
        depthwise::backward_input(&shape, g, &self.fwd.w.weight, &mut out);
        Ok((CpuStorage::F32(out), Shape::from((n, c, h, w))))
    }
}

/// 1×1 convolution with fused bias and activation; backward gives the input gradient only.
#[derive(Clone)]
pub struct PointwiseOp {
    /// Frozen weights `[Cout, Cin]`.
    pub w: Arc<FrozenWeights>,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Activation fused after the bias.
    pub act: Activation,
}

impl CustomOp1 for PointwiseOp {
    fn name(&self) -> &'static str {
        "sol-pointwise"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let (x, [n, c, h, w]) = slice4(s, l, self.name())?;
        if c != self.cin {
            bail!("sol-pointwise: {c} input channels, layer has {}", self.cin)
        }
        let shape = PwShape {
            n,
            cin: c,
            cout: self.cout,
            hw: h * w,
        };
        let mut out = output_buffer(n * self.cout * h * w);
        if !pointwise::forward(&shape, x, &self.w.weight, &self.w.bias, self.act, &mut out) {
            bail!("sol-pointwise: operand size mismatch")
        }
        Ok((CpuStorage::F32(out), Shape::from((n, self.cout, h, w))))
    }
    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad: &Tensor) -> CResult<Option<Tensor>> {
        let g = masked_grad(grad, res, self.act)?;
        Ok(Some(g.apply_op1_no_bwd(&PointwiseBackOp(self.clone()))?))
    }
}

/// Input-gradient kernel of [`PointwiseOp`].
struct PointwiseBackOp(PointwiseOp);

impl CustomOp1 for PointwiseBackOp {
    fn name(&self) -> &'static str {
        "sol-pointwise-bwd"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let (g, [n, _, h, w]) = slice4(s, l, self.name())?;
        let shape = PwShape {
            n,
            cin: self.0.cin,
            cout: self.0.cout,
            hw: h * w,
        };
        let mut out = output_buffer(n * self.0.cin * h * w);
        if !pointwise::backward_input(&shape, g, &self.0.w.weight, &mut out) {
            bail!("sol-pointwise-bwd: operand size mismatch")
        }
        Ok((CpuStorage::F32(out), Shape::from((n, self.0.cin, h, w))))
    }
}

/// Dense k×k convolution (im2col + GEMM) with fused bias and activation; backward gives the
/// input gradient only.
#[derive(Clone)]
pub struct DenseOp {
    /// Frozen weights `[Cout, Cin·kh·kw]`.
    pub w: Arc<FrozenWeights>,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Window geometry.
    pub win: Window,
    /// Activation fused after the bias.
    pub act: Activation,
}

impl DenseOp {
    fn shape(&self, n: usize, h: usize, w: usize) -> DenseShape {
        DenseShape {
            n,
            cin: self.cin,
            cout: self.cout,
            h,
            w,
            win: self.win,
        }
    }
}

impl CustomOp1 for DenseOp {
    fn name(&self) -> &'static str {
        "sol-dense-conv"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let (x, [n, c, h, w]) = slice4(s, l, self.name())?;
        if c != self.cin {
            bail!("sol-dense-conv: {c} input channels, layer has {}", self.cin)
        }
        let sh = self.shape(n, h, w);
        let (ho, wo) = self.win.output_size(h, w);
        let mut cols = output_buffer(sh.col_rows() * ho * wo);
        let mut out = output_buffer(n * self.cout * ho * wo);
        let (wt, b) = (&self.w.weight, &self.w.bias);
        if !im2col::forward(&sh, x, wt, b, self.act, &mut cols, &mut out) {
            bail!("sol-dense-conv: operand size mismatch")
        }
        Ok((CpuStorage::F32(out), Shape::from((n, self.cout, ho, wo))))
    }
    fn bwd(&self, arg: &Tensor, res: &Tensor, grad: &Tensor) -> CResult<Option<Tensor>> {
        let g = masked_grad(grad, res, self.act)?;
        let (n, _, h, w) = arg.dims4()?;
        Ok(Some(g.apply_op1_no_bwd(&DenseBackOp {
            fwd: self.clone(),
            n,
            h,
            w,
        })?))
    }
}

/// Input-gradient kernel of [`DenseOp`].
struct DenseBackOp {
    fwd: DenseOp,
    n: usize,
    h: usize,
    w: usize,
}

impl CustomOp1 for DenseBackOp {
    fn name(&self) -> &'static str {
        "sol-dense-conv-bwd"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let (g, [n, _, ho, wo]) = slice4(s, l, self.name())?;
        let sh = self.fwd.shape(self.n, self.h, self.w);
        let mut cols = output_buffer(sh.col_rows() * ho * wo);
        let mut out = output_buffer(n * self.fwd.cin * self.h * self.w);
        if !im2col::backward_input(&sh, g, &self.fwd.w.weight, &mut cols, &mut out) {
            bail!("sol-dense-conv-bwd: operand size mismatch")
        }
        Ok((
            CpuStorage::F32(out),
            Shape::from((n, self.fwd.cin, self.h, self.w)),
        ))
    }
}

/// im2col as a constant-producing op: `[N, Cin, H, W] → [N, Cin·kh·kw, Ho·Wo]`. Its input is
/// never differentiated (used for the refiner `A` of a layer whose input is the image).
pub struct Im2colOp {
    /// Window geometry.
    pub win: Window,
}

impl CustomOp1 for Im2colOp {
    fn name(&self) -> &'static str {
        "sol-im2col"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let (x, [n, c, h, w]) = slice4(s, l, self.name())?;
        let sh = DenseShape {
            n,
            cin: c,
            cout: 0,
            h,
            w,
            win: self.win,
        };
        let (ho, wo) = self.win.output_size(h, w);
        let per = sh.col_rows() * ho * wo;
        let mut out = output_buffer(n * per);
        for b in 0..n {
            let img = &x[b * c * h * w..(b + 1) * c * h * w];
            im2col::im2col(&sh, img, &mut out[b * per..(b + 1) * per]);
        }
        Ok((
            CpuStorage::F32(out),
            Shape::from((n, sh.col_rows(), ho * wo)),
        ))
    }
}

/// Stand-alone activation with a backward mask computed from its output.
pub struct ActOp(pub Activation);

impl CustomOp1 for ActOp {
    fn name(&self) -> &'static str {
        "sol-activation"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let data = s.as_slice::<f32>()?;
        let Some((a, b)) = l.contiguous_offsets() else {
            bail!("sol-activation: input must be contiguous")
        };
        let mut out = data[a..b].to_vec();
        self.0.apply(&mut out);
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }
    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad: &Tensor) -> CResult<Option<Tensor>> {
        Ok(Some(masked_grad(grad, res, self.0)?))
    }
}

/// `grad · act'(res)` (contiguous), computed without graph tracking.
fn masked_grad(grad: &Tensor, res: &Tensor, act: Activation) -> CResult<Tensor> {
    let g = grad.contiguous()?;
    if act == Activation::None {
        return Ok(g);
    }
    g.apply_op2_no_bwd(&res.contiguous()?, &MaskOp(act))
}

/// `grad · act'(out)` elementwise.
struct MaskOp(Activation);

impl CustomOp2 for MaskOp {
    fn name(&self) -> &'static str {
        "sol-activation-mask"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> CResult<(CpuStorage, Shape)> {
        let (Some((a1, b1)), Some((a2, b2))) = (l1.contiguous_offsets(), l2.contiguous_offsets())
        else {
            bail!("sol-activation-mask: inputs must be contiguous")
        };
        let mut g = s1.as_slice::<f32>()?[a1..b1].to_vec();
        let out = &s2.as_slice::<f32>()?[a2..b2];
        if g.len() != out.len() {
            bail!("sol-activation-mask: size mismatch")
        }
        self.0.mask_grad(out, &mut g);
        Ok((CpuStorage::F32(g), l1.shape().clone()))
    }
}

/// TFLite nearest-neighbour resize (align_corners = false, half_pixel = false), differentiable.
pub struct NearestOp {
    /// Output height.
    pub ho: usize,
    /// Output width.
    pub wo: usize,
}

impl CustomOp1 for NearestOp {
    fn name(&self) -> &'static str {
        "sol-resize-nearest"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let (x, [n, c, h, w]) = slice4(s, l, self.name())?;
        let mut out = output_buffer(n * c * self.ho * self.wo);
        resize::nearest_forward(n * c, (h, w), (self.ho, self.wo), x, &mut out);
        Ok((CpuStorage::F32(out), Shape::from((n, c, self.ho, self.wo))))
    }
    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> CResult<Option<Tensor>> {
        let (n, c, h, w) = arg.dims4()?;
        let op = NearestBackOp {
            in_dims: [n, c, h, w],
        };
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&op)?))
    }
}

/// Backward of [`NearestOp`].
struct NearestBackOp {
    in_dims: [usize; 4],
}

impl CustomOp1 for NearestBackOp {
    fn name(&self) -> &'static str {
        "sol-resize-nearest-bwd"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
        let (g, [_, _, ho, wo]) = slice4(s, l, self.name())?;
        let [n, c, h, w] = self.in_dims;
        let mut out = output_buffer(n * c * h * w);
        resize::nearest_backward(n * c, (h, w), (ho, wo), g, &mut out);
        Ok((CpuStorage::F32(out), Shape::from((n, c, h, w))))
    }
}

/// `nearest(x) + skip` in one pass (FastDepth's decoder: resize then additive skip).
pub struct UpsampleAddOp;

impl CustomOp2 for UpsampleAddOp {
    fn name(&self) -> &'static str {
        "sol-upsample-add"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> CResult<(CpuStorage, Shape)> {
        let (x, [n, c, h, w]) = slice4(s1, l1, self.name())?;
        let (skip, [n2, c2, ho, wo]) = slice4(s2, l2, self.name())?;
        if n != n2 || c != c2 {
            bail!("sol-upsample-add: {:?} vs {:?}", l1.dims(), l2.dims())
        }
        let mut out = output_buffer(n * c * ho * wo);
        resize::nearest_forward(n * c, (h, w), (ho, wo), x, &mut out);
        out.iter_mut().zip(skip).for_each(|(o, &s)| *o += s);
        Ok((CpuStorage::F32(out), Shape::from((n, c, ho, wo))))
    }
    fn bwd(
        &self,
        x: &Tensor,
        _skip: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> CResult<(Option<Tensor>, Option<Tensor>)> {
        let (n, c, h, w) = x.dims4()?;
        let g = grad.contiguous()?;
        let gx = g.apply_op1_no_bwd(&NearestBackOp {
            in_dims: [n, c, h, w],
        })?;
        Ok((Some(gx), Some(g)))
    }
}
