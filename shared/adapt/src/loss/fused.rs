//! Fused CPU ops for the heavy, full-resolution parts of the loss: the projection of the target
//! pixels into the source view, bilinear sampling, and the per-pixel photometric error
//! (3×3 SSIM + L1). Each is one custom op with a hand-written backward, so a learning step does
//! not run dozens of candle element-wise ops (and their backward passes, each allocating a full
//! B×C×H×W tensor) per term. Measured at B = 4, 224×224 on this machine (`loss_timing` test):
//! the composed candle graph took ≈ 0.2–0.3 s forward and 0.5–0.85 s backward.
//!
//! The projection and the bilinear sampling compute in f64 on f32 or f64 tensors (f64 for the
//! gradient checks) and match the composed reference ([`super::warp::project`],
//! [`super::warp::bilinear_sample`]) to rounding. The photometric op does the same on f64
//! tensors ([`super::ssim::ssim_dissimilarity`] to rounding); on f32 tensors (every learning
//! step) it runs the separable f32 kernels of `photo_f32`, which match its f64 path to f32
//! rounding of the window statistics. The tests check values and gradients.

use super::photo_f32;
use candle_core::{
    bail, CpuStorage, CustomOp2, CustomOp3, DType, Layout, Shape, Storage, Tensor, WithDType,
};

type CResult<T> = candle_core::Result<T>;

/// Contiguous data of a storage / layout pair.
fn slice<'a, T: WithDType>(s: &'a CpuStorage, l: &Layout, op: &str) -> CResult<&'a [T]> {
    let d = s.as_slice::<T>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&d[a..b]),
        None => bail!("{op}: inputs must be contiguous"),
    }
}

/// Runs `f` on the contiguous data of a CPU tensor of element type `T` (no copy when it is
/// contiguous).
fn with_data<T: WithDType, R>(t: &Tensor, f: impl FnOnce(&[T]) -> CResult<R>) -> CResult<R> {
    let t = t.contiguous()?;
    let (st, l) = t.storage_and_layout();
    match &*st {
        Storage::Cpu(c) => f(slice::<T>(c, l, "tensor data")?),
        _ => bail!("the fused loss ops run on the CPU only"),
    }
}

/// A tensor's values as f64 (copy), row-major.
fn values(t: &Tensor) -> CResult<Vec<f64>> {
    t.to_dtype(candle_core::DType::F64)?
        .flatten_all()?
        .to_vec1::<f64>()
}

/// f64 values → a tensor of `like`'s dtype and device with `shape`.
fn tensor_like(v: Vec<f64>, shape: &Shape, like: &Tensor) -> CResult<Tensor> {
    Tensor::from_vec(v, shape, like.device())?.to_dtype(like.dtype())
}

fn dims4(l: &Layout, op: &str) -> CResult<(usize, usize, usize, usize)> {
    match l.shape().dims() {
        &[b, c, h, w] => Ok((b, c, h, w)),
        d => bail!("{op}: expected a B×C×H×W tensor, got {d:?}"),
    }
}

/// Projection of every target pixel with its depth and the pose `[R | t]` (target camera →
/// source camera) into the source view. Inputs: depth B×1×H×W, pose B×3×4 (constant).
/// Output B×4×H×W: source `u`, `v`, the moved point's depth `z`, and a validity plane
/// (1 = in front of the source camera and inside its image; no gradient).
#[derive(Debug, Clone, Copy)]
pub struct ProjectOp {
    /// Intrinsics `(fx, fy, cx, cy)` at the image resolution.
    pub intrinsics: [f64; 4],
}

const Z_MIN: f64 = 1e-3;

struct Moved {
    r: [f64; 3],
    p: [f64; 3],
}

impl ProjectOp {
    fn moved(&self, pose: &[f64], x: usize, y: usize, d: f64) -> Moved {
        let [fx, fy, cx, cy] = self.intrinsics;
        let ray = [(x as f64 - cx) / fx, (y as f64 - cy) / fy, 1.0];
        let mut r = [0.0; 3];
        let mut p = [0.0; 3];
        for k in 0..3 {
            r[k] = pose[4 * k] * ray[0] + pose[4 * k + 1] * ray[1] + pose[4 * k + 2] * ray[2];
            p[k] = r[k] * d + pose[4 * k + 3];
        }
        Moved { r, p }
    }

    fn fwd<T: WithDType>(&self, d: &[T], pose: &[T], (b, h, w): (usize, usize, usize)) -> Vec<T> {
        let [fx, fy, cx, cy] = self.intrinsics;
        let n = h * w;
        let mut out = vec![T::from_f64(0.0); 4 * b * n];
        for bi in 0..b {
            let pz: Vec<f64> = pose[12 * bi..12 * bi + 12]
                .iter()
                .map(|v| v.to_f64())
                .collect();
            let o = &mut out[4 * bi * n..4 * (bi + 1) * n];
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let m = self.moved(&pz, x, y, d[bi * n + i].to_f64());
                    let zs = m.p[2].max(Z_MIN);
                    let u = (fx * m.p[0] + cx * m.p[2]) / zs;
                    let v = (fy * m.p[1] + cy * m.p[2]) / zs;
                    let inside = m.p[2] > Z_MIN
                        && u >= 0.0
                        && u <= (w - 1) as f64
                        && v >= 0.0
                        && v <= (h - 1) as f64;
                    o[i] = T::from_f64(u);
                    o[n + i] = T::from_f64(v);
                    o[2 * n + i] = T::from_f64(m.p[2]);
                    o[3 * n + i] = T::from_f64(inside as u8 as f64);
                }
            }
        }
        out
    }
}

impl CustomOp2 for ProjectOp {
    fn name(&self) -> &'static str {
        "sol-adapt-project"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> CResult<(CpuStorage, Shape)> {
        let (b, _, h, w) = dims4(l1, self.name())?;
        if l2.shape().elem_count() != 12 * b {
            bail!("{}: pose must be B×3×4", self.name());
        }
        let shape = Shape::from((b, 4, h, w));
        let out = match (s1, s2) {
            (CpuStorage::F32(_), CpuStorage::F32(_)) => CpuStorage::F32(self.fwd::<f32>(
                slice(s1, l1, self.name())?,
                slice(s2, l2, self.name())?,
                (b, h, w),
            )),
            (CpuStorage::F64(_), CpuStorage::F64(_)) => CpuStorage::F64(self.fwd::<f64>(
                slice(s1, l1, self.name())?,
                slice(s2, l2, self.name())?,
                (b, h, w),
            )),
            _ => bail!("{}: f32 or f64 inputs of one dtype", self.name()),
        };
        Ok((out, shape))
    }

    fn bwd(
        &self,
        depth: &Tensor,
        pose: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> CResult<(Option<Tensor>, Option<Tensor>)> {
        let [fx, fy, cx, cy] = self.intrinsics;
        let (b, _, h, w) = depth.dims4()?;
        let n = h * w;
        let (d, pz, g) = (values(depth)?, values(pose)?, values(grad)?);
        let mut gd = vec![0.0; b * n];
        for bi in 0..b {
            let pose = &pz[12 * bi..12 * bi + 12];
            let g = &g[4 * bi * n..4 * (bi + 1) * n];
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let m = self.moved(pose, x, y, d[bi * n + i]);
                    let (px, py) = (fx * m.p[0] + cx * m.p[2], fy * m.p[1] + cy * m.p[2]);
                    let (dpx, dpy, dpz) =
                        (fx * m.r[0] + cx * m.r[2], fy * m.r[1] + cy * m.r[2], m.r[2]);
                    let zs = m.p[2].max(Z_MIN);
                    let dzs = if m.p[2] > Z_MIN { dpz } else { 0.0 };
                    let du = (dpx * zs - px * dzs) / (zs * zs);
                    let dv = (dpy * zs - py * dzs) / (zs * zs);
                    gd[bi * n + i] = g[i] * du + g[n + i] * dv + g[2 * n + i] * dpz;
                }
            }
        }
        Ok((Some(tensor_like(gd, depth.shape(), depth)?), None))
    }
}

/// Bilinear sampling of `src` (B×C×H×W) at continuous pixel coordinates `u`, `v` (B×1×H×W),
/// clamped into the image (callers mask the outside). Gradients reach `src` (when it is in
/// the graph) and the coordinates (zero where clamped).
#[derive(Debug, Clone, Copy)]
pub struct BilinearOp;

struct Tap {
    base: usize,
    fx: f64,
    fy: f64,
    in_u: bool,
    in_v: bool,
}

#[inline]
fn tap(u: f64, v: f64, w: usize, h: usize) -> Tap {
    let (umax, vmax) = ((w - 1) as f64 - 1e-6, (h - 1) as f64 - 1e-6);
    let (uc, vc) = (u.clamp(0.0, umax), v.clamp(0.0, vmax));
    // `as usize` truncates, which is `floor` for these non-negative values (NaN gives 0 both
    // ways), without the libm call.
    let (u0i, v0i) = ((uc as usize).min(w - 2), (vc as usize).min(h - 2));
    Tap {
        base: v0i * w + u0i,
        fx: uc - u0i as f64,
        fy: vc - v0i as f64,
        in_u: u > 0.0 && u < umax,
        in_v: v > 0.0 && v < vmax,
    }
}

impl BilinearOp {
    fn fwd<T: WithDType>(
        src: &[T],
        u: &[T],
        v: &[T],
        (b, c, h, w): (usize, usize, usize, usize),
    ) -> Vec<T> {
        let n = h * w;
        let mut out = vec![T::from_f64(0.0); b * c * n];
        for bi in 0..b {
            for i in 0..n {
                let t = tap(u[bi * n + i].to_f64(), v[bi * n + i].to_f64(), w, h);
                for ci in 0..c {
                    let s = &src[(bi * c + ci) * n..(bi * c + ci + 1) * n];
                    let at = |k: usize| s[t.base + k].to_f64();
                    let top = (1.0 - t.fx) * at(0) + t.fx * at(1);
                    let bottom = (1.0 - t.fx) * at(w) + t.fx * at(w + 1);
                    out[(bi * c + ci) * n + i] = T::from_f64((1.0 - t.fy) * top + t.fy * bottom);
                }
            }
        }
        out
    }

    /// The gradients (source, u, v) in f64 of f32 or f64 data: every value is read as f64,
    /// so the f32 data gives what its f64 copy would.
    fn bwd_values<T: WithDType>(
        s: &[T],
        uu: &[T],
        vv: &[T],
        g: &[T],
        want_src: bool,
        (b, c, h, w): (usize, usize, usize, usize),
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let n = h * w;
        let mut gs = if want_src {
            vec![0.0; b * c * n]
        } else {
            Vec::new()
        };
        let (mut gu, mut gv) = (vec![0.0; b * n], vec![0.0; b * n]);
        for bi in 0..b {
            for i in 0..n {
                let t = tap(uu[bi * n + i].to_f64(), vv[bi * n + i].to_f64(), w, h);
                let (mut du, mut dv) = (0.0, 0.0);
                for ci in 0..c {
                    let off = (bi * c + ci) * n;
                    let gi = g[off + i].to_f64();
                    let at = |k: usize| s[off + t.base + k].to_f64();
                    let (s00, s01, s10, s11) = (at(0), at(1), at(w), at(w + 1));
                    du += gi * ((1.0 - t.fy) * (s01 - s00) + t.fy * (s11 - s10));
                    dv += gi * ((1.0 - t.fx) * (s10 - s00) + t.fx * (s11 - s01));
                    if want_src {
                        let o = off + t.base;
                        gs[o] += gi * (1.0 - t.fx) * (1.0 - t.fy);
                        gs[o + 1] += gi * t.fx * (1.0 - t.fy);
                        gs[o + w] += gi * (1.0 - t.fx) * t.fy;
                        gs[o + w + 1] += gi * t.fx * t.fy;
                    }
                }
                gu[bi * n + i] = if t.in_u { du } else { 0.0 };
                gv[bi * n + i] = if t.in_v { dv } else { 0.0 };
            }
        }
        (gs, gu, gv)
    }
}

impl CustomOp3 for BilinearOp {
    fn name(&self) -> &'static str {
        "sol-adapt-bilinear"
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
        let (b, c, h, w) = dims4(l1, self.name())?;
        let n = h * w;
        if h < 2 || w < 2 || l2.shape().elem_count() != b * n || l3.shape().elem_count() != b * n {
            bail!(
                "{}: u, v must be B×1×H×W of the source size (≥ 2×2)",
                self.name()
            );
        }
        let nm = self.name();
        let out = match (s1, s2, s3) {
            (CpuStorage::F32(_), CpuStorage::F32(_), CpuStorage::F32(_)) => {
                CpuStorage::F32(Self::fwd::<f32>(
                    slice(s1, l1, nm)?,
                    slice(s2, l2, nm)?,
                    slice(s3, l3, nm)?,
                    (b, c, h, w),
                ))
            }
            (CpuStorage::F64(_), CpuStorage::F64(_), CpuStorage::F64(_)) => {
                CpuStorage::F64(Self::fwd::<f64>(
                    slice(s1, l1, nm)?,
                    slice(s2, l2, nm)?,
                    slice(s3, l3, nm)?,
                    (b, c, h, w),
                ))
            }
            _ => bail!("{nm}: f32 or f64 inputs of one dtype"),
        };
        Ok((out, l1.shape().clone()))
    }

    fn bwd(
        &self,
        src: &Tensor,
        u: &Tensor,
        v: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> CResult<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, c, h, w) = src.dims4()?;
        let want_src = src.track_op();
        let dims = (b, c, h, w);
        let (gs, gu, gv) = match src.dtype() {
            DType::F32 => with_data::<f32, _>(src, |s| {
                with_data(u, |uu| {
                    with_data(v, |vv| {
                        with_data(&grad.contiguous()?, |g| {
                            Ok(Self::bwd_values(s, uu, vv, g, want_src, dims))
                        })
                    })
                })
            })?,
            _ => {
                let (s, uu, vv, g) = (values(src)?, values(u)?, values(v)?, values(grad)?);
                Self::bwd_values(&s, &uu, &vv, &g, want_src, dims)
            }
        };
        let gs = if want_src {
            Some(tensor_like(gs, src.shape(), src)?)
        } else {
            None
        };
        Ok((
            gs,
            Some(tensor_like(gu, u.shape(), u)?),
            Some(tensor_like(gv, v.shape(), v)?),
        ))
    }
}

/// Per-pixel photometric error between the target `x` and the warped source `y` (both
/// B×C×H×W): `α·clamp((1 − SSIM₃ₓ₃)/2, 0, 1) + (1 − α)·clamp(|x − y|, 0, 1)`, averaged over
/// channels → B×1×H×W. 3×3 windows with reflection padding (as `nn.ReflectionPad2d(1)`).
/// The gradient flows to `y` only (`x` is the target image, a constant).
#[derive(Debug, Clone, Copy)]
pub struct PhotoOp {
    /// α (0.85).
    pub alpha: f64,
}

const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;

/// Reflected index of `i + d` (d ∈ {−1, 0, 1}) in `0..n`.
#[inline]
fn refl(i: usize, d: isize, n: usize) -> usize {
    let j = i as isize + d;
    if j < 0 {
        (-j) as usize
    } else if j as usize >= n {
        2 * n - 2 - j as usize
    } else {
        j as usize
    }
}

/// Window statistics of one pixel: means of x, y, x², y², xy.
#[derive(Clone, Copy)]
struct Win {
    mx: f64,
    my: f64,
    exx: f64,
    eyy: f64,
    exy: f64,
}

/// SSIM numerator/denominator pieces of a window.
struct Ssim {
    a: f64,
    b: f64,
    cc: f64,
    d: f64,
}

impl Win {
    fn at(x: &[f64], y: &[f64], px: usize, py: usize, w: usize, h: usize) -> Self {
        let mut s = [0.0; 5];
        for dy in -1..=1 {
            let row = refl(py, dy, h) * w;
            for dx in -1..=1 {
                let q = row + refl(px, dx, w);
                let (a, b) = (x[q], y[q]);
                s[0] += a;
                s[1] += b;
                s[2] += a * a;
                s[3] += b * b;
                s[4] += a * b;
            }
        }
        let k = 1.0 / 9.0;
        Self {
            mx: s[0] * k,
            my: s[1] * k,
            exx: s[2] * k,
            eyy: s[3] * k,
            exy: s[4] * k,
        }
    }

    fn ssim(&self) -> Ssim {
        let (mx, my) = (self.mx, self.my);
        Ssim {
            a: 2.0 * mx * my + C1,
            b: 2.0 * (self.exy - mx * my) + C2,
            cc: mx * mx + my * my + C1,
            d: (self.exx - mx * mx) + (self.eyy - my * my) + C2,
        }
    }
}

impl PhotoOp {
    fn plane_fwd(&self, x: &[f64], y: &[f64], (h, w): (usize, usize), scale: f64, out: &mut [f64]) {
        for py in 0..h {
            for px in 0..w {
                let i = py * w + px;
                let s = Win::at(x, y, px, py, w, h).ssim();
                let dis = ((1.0 - s.a * s.b / (s.cc * s.d)) * 0.5).clamp(0.0, 1.0);
                let l1 = (x[i] - y[i]).abs().min(1.0);
                out[i] += scale * (self.alpha * dis + (1.0 - self.alpha) * l1);
            }
        }
    }

    /// Accumulates d(out)/dy of one channel plane into `gy` (`g` = upstream grad × 1/C).
    fn plane_bwd(&self, x: &[f64], y: &[f64], g: &[f64], (h, w): (usize, usize), gy: &mut [f64]) {
        let k9 = 1.0 / 9.0;
        for py in 0..h {
            for px in 0..w {
                let i = py * w + px;
                let gp = g[i];
                if gp == 0.0 {
                    continue;
                }
                let d = x[i] - y[i];
                if d != 0.0 && d.abs() < 1.0 {
                    gy[i] -= (1.0 - self.alpha) * gp * d.signum();
                }
                let win = Win::at(x, y, px, py, w, h);
                let s = win.ssim();
                let (num, q) = (s.a * s.b, s.cc * s.d);
                let dis = (1.0 - num / q) * 0.5;
                if dis <= 0.0 || dis >= 1.0 {
                    continue;
                }
                let k = -0.5 * self.alpha * gp / (q * q);
                let (mx, my) = (win.mx, win.my);
                // dS/dμy, dS/dE[y²], dS/dE[xy] (S = num / q).
                let dn_dmy = 2.0 * mx * s.b - 2.0 * mx * s.a;
                let dq_dmy = 2.0 * my * s.d - 2.0 * my * s.cc;
                let cm = k * (dn_dmy * q - num * dq_dmy) * k9;
                let cyy = k * (-num * s.cc) * k9;
                let cxy = k * (2.0 * s.a * q) * k9;
                for dy in -1..=1 {
                    let row = refl(py, dy, h) * w;
                    for dx in -1..=1 {
                        let qi = row + refl(px, dx, w);
                        gy[qi] += cm + 2.0 * y[qi] * cyy + x[qi] * cxy;
                    }
                }
            }
        }
    }
}

impl CustomOp2 for PhotoOp {
    fn name(&self) -> &'static str {
        "sol-adapt-photometric"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> CResult<(CpuStorage, Shape)> {
        let (b, c, h, w) = dims4(l1, self.name())?;
        if l2.shape() != l1.shape() || h < 2 || w < 2 {
            bail!(
                "{}: x and y must have one B×C×H×W shape (≥ 2×2)",
                self.name()
            );
        }
        if let (CpuStorage::F32(_), CpuStorage::F32(_)) = (s1, s2) {
            let (x, y) = (
                slice::<f32>(s1, l1, self.name())?,
                slice::<f32>(s2, l2, self.name())?,
            );
            let n = h * w;
            let mut out = vec![0f32; b * n];
            for bi in 0..b {
                for ci in 0..c {
                    let r = (bi * c + ci) * n..(bi * c + ci + 1) * n;
                    photo_f32::plane_fwd(
                        &x[r.clone()],
                        &y[r],
                        (h, w),
                        self.alpha as f32,
                        1.0 / c as f32,
                        &mut out[bi * n..(bi + 1) * n],
                    );
                }
            }
            return Ok((CpuStorage::F32(out), Shape::from((b, 1, h, w))));
        }
        let to64 = |s: &CpuStorage, l: &Layout| -> CResult<Vec<f64>> {
            Ok(match s {
                CpuStorage::F32(_) => slice::<f32>(s, l, self.name())?
                    .iter()
                    .map(|v| *v as f64)
                    .collect(),
                CpuStorage::F64(_) => slice::<f64>(s, l, self.name())?.to_vec(),
                _ => bail!("{}: f32 or f64 inputs", self.name()),
            })
        };
        let (x, y) = (to64(s1, l1)?, to64(s2, l2)?);
        let n = h * w;
        let mut out = vec![0.0; b * n];
        for bi in 0..b {
            for ci in 0..c {
                let r = (bi * c + ci) * n..(bi * c + ci + 1) * n;
                self.plane_fwd(
                    &x[r.clone()],
                    &y[r],
                    (h, w),
                    1.0 / c as f64,
                    &mut out[bi * n..(bi + 1) * n],
                );
            }
        }
        let shape = Shape::from((b, 1, h, w));
        let out = match s1 {
            CpuStorage::F32(_) => CpuStorage::F32(out.into_iter().map(|v| v as f32).collect()),
            _ => CpuStorage::F64(out),
        };
        Ok((out, shape))
    }

    fn bwd(
        &self,
        x: &Tensor,
        y: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> CResult<(Option<Tensor>, Option<Tensor>)> {
        let (b, c, h, w) = y.dims4()?;
        let n = h * w;
        if y.dtype() == DType::F32 && x.dtype() == DType::F32 {
            let g = grad.contiguous()?.affine(1.0 / c as f64, 0.0)?;
            let gy = with_data::<f32, _>(x, |xv| {
                with_data::<f32, _>(y, |yv| {
                    with_data::<f32, _>(&g, |gv| {
                        let mut gy = vec![0f32; b * c * n];
                        for bi in 0..b {
                            for ci in 0..c {
                                let r = (bi * c + ci) * n..(bi * c + ci + 1) * n;
                                photo_f32::plane_bwd(
                                    &xv[r.clone()],
                                    &yv[r.clone()],
                                    &gv[bi * n..(bi + 1) * n],
                                    (h, w),
                                    self.alpha as f32,
                                    &mut gy[r],
                                );
                            }
                        }
                        Ok(gy)
                    })
                })
            })?;
            return Ok((None, Some(Tensor::from_vec(gy, y.shape(), y.device())?)));
        }
        let (xv, yv) = (values(x)?, values(y)?);
        let g: Vec<f64> = values(grad)?.into_iter().map(|v| v / c as f64).collect();
        let mut gy = vec![0.0; b * c * n];
        for bi in 0..b {
            for ci in 0..c {
                let r = (bi * c + ci) * n..(bi * c + ci + 1) * n;
                self.plane_bwd(
                    &xv[r.clone()],
                    &yv[r.clone()],
                    &g[bi * n..(bi + 1) * n],
                    (h, w),
                    &mut gy[r],
                );
            }
        }
        Ok((None, Some(tensor_like(gy, y.shape(), y)?)))
    }
}

/// [`ProjectOp`] on a depth map: `(u, v, z, valid)`, each B×1×H×W.
pub fn project_fused(
    intrinsics: [f64; 4],
    depth: &Tensor,
    pose: &Tensor,
) -> CResult<(Tensor, Tensor, Tensor, Tensor)> {
    let uvzm = depth
        .contiguous()?
        .apply_op2(&pose.contiguous()?, ProjectOp { intrinsics })?;
    Ok((
        uvzm.narrow(1, 0, 1)?,
        uvzm.narrow(1, 1, 1)?,
        uvzm.narrow(1, 2, 1)?,
        uvzm.narrow(1, 3, 1)?.detach(),
    ))
}

/// [`BilinearOp`] of `src` at `u`, `v`.
pub fn bilinear_fused(src: &Tensor, u: &Tensor, v: &Tensor) -> CResult<Tensor> {
    src.contiguous()?
        .apply_op3(&u.contiguous()?, &v.contiguous()?, BilinearOp)
}

/// [`PhotoOp`] of target `x` and warped `y`.
pub fn photometric_fused(x: &Tensor, y: &Tensor, alpha: f64) -> CResult<Tensor> {
    x.contiguous()?
        .apply_op2(&y.contiguous()?, PhotoOp { alpha })
}
