//! Fused refiner ops: a frozen conv and its refiner in one custom op, so training never runs
//! candle's generic element-wise ops on full-size feature maps.
//!
//! * [`LoraConvOp`] (`x`, `A`, `B`): `y = act((W0 + s·B·A) ∗ x + b)` — the refiner is merged
//!   into the weights before the one GEMM (exact: with `B = 0` the merged weights are `W0` bit
//!   for bit). Backward gives `dx`, `dA = s·(Bᵀ g) Xᵀ`, `dB = s·g (A X)ᵀ` (X = x or im2col(x));
//!   no gradient for `W0`.
//! * [`ScaleShiftDwOp`] (`x`, `s`, `t`): `y = act(s ⊙ (w ∗ x + b) + t)`, merged as weights `s·w`
//!   and bias `s·b + t` (exact at `s = 1, t = 0`). Backward gives `dx`, `ds = Σ g·(w∗x + b)`,
//!   `dt = Σ g`.

use crate::kernels::{
    activation::Activation,
    depthwise::{self, DwShape},
    im2col::{self, DenseShape},
    pointwise::{self, sgemm, MatRef, PwShape},
    Window,
};
use crate::ops::{output_buffer, FrozenWeights};
use candle_core::{bail, CpuStorage, CustomOp3, Device, Layout, Shape, Storage, Tensor};
use std::sync::Arc;

type CResult<T> = candle_core::Result<T>;

/// Folds a LoRA refiner into weights in place: `w[cout × k] += scale · B[cout × r] · A[r × k]`
/// (exactly unchanged when `B = 0`). Used by the fused training op and by the inference path,
/// so both run on identical weights. Returns `false` when the shapes do not match.
pub(crate) fn fold_lora(
    w: &mut [f32],
    cout: usize,
    k: usize,
    rank: usize,
    scale: f32,
    a: &[f32],
    b: &[f32],
) -> bool {
    if b.len() != cout * rank || a.len() != rank * k {
        return false;
    }
    let bs: Vec<f32> = b.iter().map(|v| v * scale).collect();
    sgemm(
        cout,
        k,
        rank,
        w,
        MatRef {
            data: &bs,
            rs: rank,
            cs: 1,
        },
        MatRef {
            data: a,
            rs: k,
            cs: 1,
        },
        true,
    )
}

/// Folds a per-channel scale-and-shift into depthwise weights `[C, kk]` and bias `[C]`:
/// weights `s·w`, bias `s·b + t` (exactly unchanged at `s = 1, t = 0`).
pub(crate) fn fold_scale_shift(
    w0: &[f32],
    b0: &[f32],
    kk: usize,
    s: &[f32],
    t: &[f32],
    gain: f32,
) -> (Vec<f32>, Vec<f32>) {
    let w = w0
        .iter()
        .enumerate()
        .map(|(i, &v)| applied_scale(s[i / kk], gain) * v)
        .collect();
    let b = b0
        .iter()
        .zip(s.iter().zip(t))
        .map(|(&b, (&s, &t))| applied_scale(s, gain) * b + gain * t)
        .collect();
    (w, b)
}

/// The scale a scale-and-shift refiner applies for its stored value `s` and gain `g`:
/// `1 + g·(s − 1)` (exactly `s` for `g = 1`).
#[inline]
pub(crate) fn applied_scale(s: f32, gain: f32) -> f32 {
    if gain == 1.0 {
        s
    } else {
        1.0 + gain * (s - 1.0)
    }
}

/// Contiguous f32 data of a storage / layout pair.
fn data<'a>(s: &'a CpuStorage, l: &Layout, op: &str) -> CResult<&'a [f32]> {
    let d = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&d[a..b]),
        None => bail!("{op}: inputs must be contiguous"),
    }
}

/// Runs `f` on the contiguous f32 data of a CPU tensor.
fn with_data<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> CResult<R>) -> CResult<R> {
    let t = t.contiguous()?;
    let (st, l) = t.storage_and_layout();
    match &*st {
        Storage::Cpu(c) => f(data(c, l, "refined-op")?),
        _ => bail!("refined ops run on the CPU only"),
    }
}

/// The output gradient times the activation's derivative (from the op's output `res`), as
/// an owned vector: one pass over the gradient instead of a copy and a masking pass.
fn masked_grad(grad: &Tensor, res: &Tensor, act: Activation, op: &str) -> CResult<Vec<f32>> {
    with_data(grad, |g| {
        with_data(res, |y| {
            if g.len() != y.len() {
                bail!(
                    "{op} bwd: gradient has {} values, output {}",
                    g.len(),
                    y.len()
                )
            }
            Ok(act.masked_grad(y, g))
        })
    })
}

/// Whether a LoRA conv is 1×1 or k×k (im2col).
#[derive(Debug, Clone, Copy)]
pub enum LoraShape {
    /// 1×1, stride 1, no padding.
    Pointwise,
    /// k×k with this window.
    Dense(Window),
}

/// Frozen dense / pointwise conv plus LoRA refiner, fused.
#[derive(Clone)]
pub struct LoraConvOp {
    /// Frozen weights `[Cout, K]`, K = Cin·kh·kw.
    pub w: Arc<FrozenWeights>,
    /// 1×1 or k×k.
    pub shape: LoraShape,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Rank.
    pub rank: usize,
    /// α / r.
    pub scale: f32,
    /// Fused activation.
    pub act: Activation,
    /// Whether the input needs a gradient (false for the network's input image: its
    /// gradient, one transposed convolution per image, would be computed and dropped).
    pub input_grad: bool,
}

impl LoraConvOp {
    fn k(&self) -> usize {
        match self.shape {
            LoraShape::Pointwise => self.cin,
            LoraShape::Dense(w) => self.cin * w.kh * w.kw,
        }
    }

    /// `W0 + s·B·A` (exactly `W0` when `B = 0`).
    fn merged(&self, a: &[f32], b: &[f32]) -> CResult<Vec<f32>> {
        let mut w = self.w.weight.clone();
        if !fold_lora(&mut w, self.cout, self.k(), self.rank, self.scale, a, b) {
            bail!("lora: refiner shapes do not match the layer")
        }
        Ok(w)
    }

    /// `dx = (W0 + s·B·A)ᵀ ∗ g` for the masked output gradient `g` of an `(n, c, h, w)` input.
    fn input_gradient(
        &self,
        g: &[f32],
        a: &[f32],
        b: &[f32],
        (n, c, h, w): (usize, usize, usize, usize),
    ) -> CResult<Tensor> {
        let wm = self.merged(a, b)?;
        let mut dx = vec![0.0f32; n * c * h * w];
        let ok = match self.shape {
            LoraShape::Pointwise => {
                let sh = PwShape {
                    n,
                    cin: c,
                    cout: self.cout,
                    hw: h * w,
                };
                pointwise::backward_input(&sh, g, &wm, &mut dx)
            }
            LoraShape::Dense(win) => {
                let sh = DenseShape {
                    n,
                    cin: c,
                    cout: self.cout,
                    h,
                    w,
                    win,
                };
                let (ho, wo) = win.output_size(h, w);
                let mut cols = output_buffer(self.k() * ho * wo);
                im2col::backward_input(&sh, g, &wm, &mut cols, &mut dx)
            }
        };
        if !ok {
            bail!("sol-lora-conv bwd: operand size mismatch")
        }
        Tensor::from_vec(dx, (n, c, h, w), &Device::Cpu)
    }

    fn out_hw(&self, h: usize, w: usize) -> (usize, usize) {
        match self.shape {
            LoraShape::Pointwise => (h, w),
            LoraShape::Dense(win) => win.output_size(h, w),
        }
    }
}

impl CustomOp3 for LoraConvOp {
    fn name(&self) -> &'static str {
        "sol-lora-conv"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> CResult<(CpuStorage, Shape)> {
        let x = data(s1, l1, self.name())?;
        let Ok((n, c, h, w)) = l1.shape().dims4() else {
            bail!("sol-lora-conv: x must be 4-D")
        };
        if c != self.cin {
            bail!("sol-lora-conv: {c} input channels, layer has {}", self.cin)
        }
        let wm = self.merged(data(s2, l2, self.name())?, data(s3, l3, self.name())?)?;
        let (ho, wo) = self.out_hw(h, w);
        let mut out = output_buffer(n * self.cout * ho * wo);
        let ok = match self.shape {
            LoraShape::Pointwise => {
                let sh = PwShape {
                    n,
                    cin: c,
                    cout: self.cout,
                    hw: h * w,
                };
                pointwise::forward(&sh, x, &wm, &self.w.bias, self.act, &mut out)
            }
            LoraShape::Dense(win) => {
                let sh = DenseShape {
                    n,
                    cin: c,
                    cout: self.cout,
                    h,
                    w,
                    win,
                };
                let mut cols = output_buffer(sh.col_rows() * ho * wo);
                im2col::forward(&sh, x, &wm, &self.w.bias, self.act, &mut cols, &mut out)
            }
        };
        if !ok {
            bail!("sol-lora-conv: operand size mismatch")
        }
        Ok((CpuStorage::F32(out), Shape::from((n, self.cout, ho, wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        a: &Tensor,
        b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> CResult<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (n, c, h, w) = x.dims4()?;
        let (ho, wo) = self.out_hw(h, w);
        let (k, r, co, hw) = (self.k(), self.rank, self.cout, ho * wo);
        let g = masked_grad(grad, res, self.act, self.name())?;
        let (av, bv) = (
            a.flatten_all()?.to_vec1::<f32>()?,
            b.flatten_all()?.to_vec1::<f32>()?,
        );
        let mut da = vec![0.0f32; r * k];
        let mut db = vec![0.0f32; co * r];
        let (mut ax, mut u, mut cols) = (vec![0.0f32; r * hw], vec![0.0f32; r * hw], Vec::new());
        let fail = || candle_core::Error::Msg("sol-lora-conv bwd: operand size mismatch".into());
        with_data(x, |xd| {
            for i in 0..n {
                let gi = &g[i * co * hw..(i + 1) * co * hw];
                let xi = &xd[i * c * h * w..(i + 1) * c * h * w];
                let cols_i: &[f32] = match self.shape {
                    LoraShape::Pointwise => xi,
                    LoraShape::Dense(win) => {
                        let sh = DenseShape {
                            n: 1,
                            cin: c,
                            cout: co,
                            h,
                            w,
                            win,
                        };
                        cols.resize(k * hw, 0.0);
                        im2col::im2col(&sh, xi, &mut cols);
                        &cols
                    }
                };
                let xm = MatRef {
                    data: cols_i,
                    rs: hw,
                    cs: 1,
                };
                let xt = MatRef {
                    data: cols_i,
                    rs: 1,
                    cs: hw,
                };
                let gm = MatRef {
                    data: gi,
                    rs: hw,
                    cs: 1,
                };
                let ok = sgemm(
                    r,
                    hw,
                    k,
                    &mut ax,
                    MatRef {
                        data: &av,
                        rs: k,
                        cs: 1,
                    },
                    xm,
                    false,
                ) && sgemm(
                    co,
                    r,
                    hw,
                    &mut db,
                    gm,
                    MatRef {
                        data: &ax,
                        rs: 1,
                        cs: hw,
                    },
                    true,
                ) && sgemm(
                    r,
                    hw,
                    co,
                    &mut u,
                    MatRef {
                        data: &bv,
                        rs: 1,
                        cs: r,
                    },
                    gm,
                    false,
                ) && sgemm(
                    r,
                    k,
                    hw,
                    &mut da,
                    MatRef {
                        data: &u,
                        rs: hw,
                        cs: 1,
                    },
                    xt,
                    true,
                );
                if !ok {
                    return Err(fail());
                }
            }
            Ok(())
        })?;
        let dx = match self.input_grad {
            true => Some(self.input_gradient(&g, &av, &bv, (n, c, h, w))?),
            false => None,
        };
        da.iter_mut()
            .chain(db.iter_mut())
            .for_each(|v| *v *= self.scale);
        let dev = Device::Cpu;
        Ok((
            dx,
            Some(Tensor::from_vec(da, (r, k), &dev)?),
            Some(Tensor::from_vec(db, (co, r), &dev)?),
        ))
    }
}

/// Frozen depthwise conv plus per-channel scale-and-shift refiner, fused.
#[derive(Clone)]
pub struct ScaleShiftDwOp {
    /// Frozen weights `[C, kh·kw]`.
    pub w: Arc<FrozenWeights>,
    /// Channels.
    pub channels: usize,
    /// Window.
    pub win: Window,
    /// Fused activation.
    pub act: Activation,
    /// Gain g: the op applies `s = 1 + g·(s̃ − 1)` and `t = g·t̃` of its inputs `s̃`, `t̃`.
    pub gain: f32,
    /// Whether the input needs a gradient (see [`LoraConvOp::input_grad`]).
    pub input_grad: bool,
}

impl ScaleShiftDwOp {
    /// Weights `s·w` and bias `s·b + t` (applied `s`, `t`, see `gain`).
    fn merged(&self, s: &[f32], t: &[f32]) -> CResult<(Vec<f32>, Vec<f32>)> {
        if s.len() != self.channels || t.len() != self.channels {
            bail!(
                "scale-shift: refiner has {} channels, layer {}",
                s.len(),
                self.channels
            )
        }
        let kk = self.win.kh * self.win.kw;
        let (w, b) = fold_scale_shift(&self.w.weight, &self.w.bias, kk, s, t, self.gain);
        Ok((w, b))
    }
}

impl CustomOp3 for ScaleShiftDwOp {
    fn name(&self) -> &'static str {
        "sol-scale-shift-depthwise"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> CResult<(CpuStorage, Shape)> {
        let x = data(s1, l1, self.name())?;
        let Ok((n, c, h, w)) = l1.shape().dims4() else {
            bail!("scale-shift: x must be 4-D")
        };
        if c != self.channels {
            bail!(
                "scale-shift: {c} input channels, layer has {}",
                self.channels
            )
        }
        let (wm, bm) = self.merged(data(s2, l2, self.name())?, data(s3, l3, self.name())?)?;
        let (ho, wo) = self.win.output_size(h, w);
        let sh = DwShape {
            planes: n * c,
            channels: c,
            h,
            w,
            win: self.win,
        };
        let mut out = output_buffer(n * c * ho * wo);
        depthwise::forward(&sh, x, &wm, &bm, self.act, &mut out);
        Ok((CpuStorage::F32(out), Shape::from((n, c, ho, wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        s: &Tensor,
        t: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> CResult<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (n, c, h, w) = x.dims4()?;
        let (ho, wo) = self.win.output_size(h, w);
        let plane = ho * wo;
        let g = masked_grad(grad, res, self.act, self.name())?;
        let (stored_s, stored_t) = (s.to_vec1::<f32>()?, t.to_vec1::<f32>()?);
        // The applied scale and shift; the stored values' gradients are theirs times the gain.
        let g_ss = self.gain;
        let sv: Vec<f32> = stored_s.iter().map(|&v| applied_scale(v, g_ss)).collect();
        let tv: Vec<f32> = stored_t.iter().map(|&v| g_ss * v).collect();
        let sh = DwShape {
            planes: n * c,
            channels: c,
            h,
            w,
            win: self.win,
        };
        let dx = match self.input_grad {
            true => {
                let (wm, _) = self.merged(&stored_s, &stored_t)?;
                let mut dx = vec![0.0f32; n * c * h * w];
                depthwise::backward_input(&sh, &g, &wm, &mut dx);
                Some(Tensor::from_vec(dx, (n, c, h, w), &Device::Cpu)?)
            }
            false => None,
        };
        // ds = Σ g·z with z = w ∗ x + b. Wherever the masked gradient is non-zero the output is
        // unclamped, y = s·z + t, so z = (y − t) / s there: no second convolution. A scale
        // near zero falls back to recomputing z.
        let (mut ds, mut dt) = (vec![0.0f32; c], vec![0.0f32; c]);
        if sv.iter().all(|v| v.abs() >= 1e-3) {
            with_data(res, |y| {
                for p in 0..n * c {
                    let ch = p % c;
                    let (gp, yp) = (
                        &g[p * plane..(p + 1) * plane],
                        &y[p * plane..(p + 1) * plane],
                    );
                    let (gy, gs) = dot_sum(gp, yp, tv[ch]);
                    ds[ch] += gy / sv[ch];
                    dt[ch] += gs;
                }
                Ok(())
            })?;
        } else {
            let mut z = vec![0.0f32; n * c * plane];
            with_data(x, |xd| {
                depthwise::forward(
                    &sh,
                    xd,
                    &self.w.weight,
                    &self.w.bias,
                    Activation::None,
                    &mut z,
                );
                Ok(())
            })?;
            for p in 0..n * c {
                let ch = p % c;
                let (gp, zp) = (
                    &g[p * plane..(p + 1) * plane],
                    &z[p * plane..(p + 1) * plane],
                );
                let (gz, gs) = dot_sum(gp, zp, 0.0);
                ds[ch] += gz;
                dt[ch] += gs;
            }
        }
        if g_ss != 1.0 {
            ds.iter_mut().chain(dt.iter_mut()).for_each(|v| *v *= g_ss);
        }
        let dev = Device::Cpu;
        Ok((
            dx,
            Some(Tensor::from_vec(ds, c, &dev)?),
            Some(Tensor::from_vec(dt, c, &dev)?),
        ))
    }
}

/// `(Σ g·(y − t), Σ g)` with 16 independent partial sums (vectorisable; a single running sum
/// is one long dependency chain).
fn dot_sum(g: &[f32], y: &[f32], t: f32) -> (f32, f32) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is available (checked at runtime just above).
        return unsafe { dot_sum_avx2(g, y, t) };
    }
    dot_sum_generic(g, y, t)
}

/// AVX2 build of [`dot_sum_generic`] (no FMA contraction: bit for bit the same sums).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn dot_sum_avx2(g: &[f32], y: &[f32], t: f32) -> (f32, f32) {
    dot_sum_generic(g, y, t)
}

#[inline(always)]
fn dot_sum_generic(g: &[f32], y: &[f32], t: f32) -> (f32, f32) {
    const L: usize = 16;
    let (mut d, mut s) = ([0.0f32; L], [0.0f32; L]);
    let (gc, yc) = (g.chunks_exact(L), y.chunks_exact(L));
    let (gr, yr) = (gc.remainder(), yc.remainder());
    for (gl, yl) in gc.zip(yc) {
        for i in 0..L {
            d[i] += gl[i] * (yl[i] - t);
            s[i] += gl[i];
        }
    }
    let mut dd: f32 = d.iter().sum();
    let mut ss: f32 = s.iter().sum();
    for (&a, &b) in gr.iter().zip(yr) {
        dd += a * (b - t);
        ss += a;
    }
    (dd, ss)
}
