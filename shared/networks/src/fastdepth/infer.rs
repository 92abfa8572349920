//! The inference path of [`DepthNet`]: the layers run straight on reused buffers, with the
//! refiners folded into the weights (see [`crate::folded`]).
//!
//! Two exact rewrites of the graph: the decoder's nearest resize and additive skip run as one
//! pass, and when the last decoder block has no skip, the pointwise head (a per-pixel op) runs
//! before the final ×2 nearest resize instead of after it — the same values, on a quarter of
//! the pixels.

use super::{DepthMap, DepthNet};
use crate::error::{NetError, Result};
use crate::folded::FoldedConv;
use crate::kernels::resize::nearest_add;
use crate::layers::ConvKind;

/// Folded layers (in [`DepthNet::refined_layers`] order) and the buffers of one forward pass.
pub(super) struct DepthPlan {
    layers: Vec<FoldedConv>,
    /// Encoder blocks whose output a decoder block adds as a skip.
    skip_src: Vec<bool>,
    a: Vec<f32>,
    b: Vec<f32>,
    low: Vec<f32>,
    cols: Vec<f32>,
    skips: Vec<Vec<f32>>,
}

/// Where the current feature map lives.
#[derive(Clone, Copy)]
enum Cur {
    A,
    Skip(usize),
}

impl DepthPlan {
    /// Builds the plan of `net` (frozen weights; folded on the first run).
    pub(super) fn new(net: &DepthNet) -> Self {
        let layers = net
            .refined_layers()
            .into_iter()
            .map(|l| FoldedConv::new(&l.conv))
            .collect();
        let mut skip_src = vec![false; net.encoder.len()];
        for d in &net.decoder {
            if let Some(k) = d.skip {
                skip_src[k] = true;
            }
        }
        Self {
            layers,
            skips: vec![Vec::new(); skip_src.len()],
            skip_src,
            a: Vec::new(),
            b: Vec::new(),
            low: Vec::new(),
            cols: Vec::new(),
        }
    }
}

impl DepthNet {
    /// Layer `i` in [`Self::refined_layers`] order, without building the list.
    fn refined_layer(&self, i: usize) -> Option<&super::RefinedConv> {
        let e = 2 * self.encoder.len();
        let d = 2 * self.decoder.len();
        match i {
            0 => Some(&self.stem),
            i if i <= e => {
                self.encoder
                    .get((i - 1) / 2)
                    .map(|b| if i % 2 == 1 { &b.dw } else { &b.pw })
            }
            i if i <= e + d => {
                self.decoder
                    .get((i - 1 - e) / 2)
                    .map(|b| if (i - e) % 2 == 1 { &b.dw } else { &b.pw })
            }
            i if i == e + d + 1 => Some(&self.head),
            _ => None,
        }
    }

    /// Re-folds every refiner whose values changed since the last inference.
    fn refresh_plan(&mut self) -> Result<()> {
        let mut plan = std::mem::replace(&mut self.plan, DepthPlan::empty());
        let res = (|| {
            for (i, f) in plan.layers.iter_mut().enumerate() {
                let l = self
                    .refined_layer(i)
                    .ok_or_else(|| NetError::Config("inference plan out of sync".into()))?;
                f.refresh(l)?;
            }
            Ok(())
        })();
        self.plan = plan;
        res
    }

    /// Runs the network on the normalised planar `3 × H × W` input `x` into `out` (metres).
    pub(super) fn run_plan(&mut self, x: &[f32], out: &mut DepthMap) -> Result<()> {
        self.refresh_plan()?;
        let (h, w) = self.input_hw;
        if x.len() != 3 * h * w {
            return Err(NetError::Input(format!(
                "depth network input must be 3×{h}×{w} values, got {}",
                x.len()
            )));
        }
        out.height = h;
        out.width = w;
        out.data.resize(h * w, 0.0);
        let pool = self.pool.clone();
        let plan = &mut self.plan;
        let decoder = &self.decoder;
        pool.install(|| forward(plan, decoder, x, (h, w), &mut out.data))
    }
}

impl DepthPlan {
    pub(super) fn empty() -> Self {
        Self {
            layers: Vec::new(),
            skip_src: Vec::new(),
            a: Vec::new(),
            b: Vec::new(),
            low: Vec::new(),
            cols: Vec::new(),
            skips: Vec::new(),
        }
    }
}

/// Makes `v` at least `n` long and returns its first `n` values.
fn sized(v: &mut Vec<f32>, n: usize) -> &mut [f32] {
    if v.len() < n {
        v.resize(n, 0.0);
    }
    &mut v[..n]
}

/// The forward pass over the plan's buffers.
fn forward(
    p: &mut DepthPlan,
    decoder: &[super::NnConv5],
    x: &[f32],
    hw: (usize, usize),
    out: &mut [f32],
) -> Result<()> {
    let (mut hw, mut cur) = encode(p, x, hw)?;
    let DepthPlan {
        layers,
        skip_src,
        a,
        b,
        low,
        cols,
        skips,
    } = p;
    let enc = skip_src.len();
    let head = &layers[layers.len() - 1];
    // A decoder block's resize + skip-add, left for the next block's depthwise conv to form
    // while padding its input: (skip block, size of `low`).
    let mut pending: Option<(usize, (usize, usize))> = None;
    for (j, d) in decoder.iter().enumerate() {
        let (dw, pw) = (&layers[1 + 2 * enc + 2 * j], &layers[2 + 2 * enc + 2 * j]);
        let hd = match pending.take() {
            Some((k, lhw)) => dw
                .run_upsampled_add(low, lhw, &skips[k], b)?
                .ok_or_else(|| NetError::Input("decoder resize + skip-add not fusable".into()))?,
            None => {
                let input: &[f32] = match cur {
                    Cur::A => a,
                    Cur::Skip(k) => &skips[k],
                };
                dw.run(input, hw, b, cols, None)?
            }
        };
        let hp = pw.run(b, hd, low, cols, None)?;
        let last = j + 1 == decoder.len();
        if last && d.skip.is_none() && head.kind == ConvKind::Pointwise && head.cout == 1 {
            // head(nearest(y)) == nearest(head(y)) for a per-pixel head.
            let hh = head.run(low, hp, b, cols, None)?;
            if out.len() != d.up.0 * d.up.1 {
                return Err(NetError::Input("depth output size mismatch".into()));
            }
            nearest_add(1, hh, d.up, b, None, out);
            return Ok(());
        }
        let next_fusable = decoder.get(j + 1).is_some() && {
            let ndw = &layers[1 + 2 * enc + 2 * (j + 1)];
            ndw.kind == ConvKind::Depthwise && ndw.win.stride == 1
        };
        if let (Some(k), true, true) = (d.skip, next_fusable, d.up == (2 * hp.0, 2 * hp.1)) {
            pending = Some((k, hp));
            hw = d.up;
            continue;
        }
        let skip = d.skip.map(|k| &skips[k][..pw.cout * d.up.0 * d.up.1]);
        let dst = sized(a, pw.cout * d.up.0 * d.up.1);
        nearest_add(pw.cout, hp, d.up, low, skip, dst);
        cur = Cur::A;
        hw = d.up;
    }
    let input: &[f32] = match cur {
        Cur::A => a,
        Cur::Skip(k) => &skips[k],
    };
    run_head(head, input, hw, b, cols, out)
}

/// The stem and encoder: returns the size and location of the last encoder output.
fn encode(p: &mut DepthPlan, x: &[f32], hw: (usize, usize)) -> Result<((usize, usize), Cur)> {
    let DepthPlan {
        layers,
        skip_src,
        a,
        b,
        cols,
        skips,
        ..
    } = p;
    let mut hw = layers[0].run(x, hw, a, cols, None)?;
    let mut cur = Cur::A;
    for (i, &is_skip) in skip_src.iter().enumerate() {
        let input: &[f32] = match cur {
            Cur::A => a,
            Cur::Skip(k) => &skips[k],
        };
        let hd = layers[1 + 2 * i].run(input, hw, b, cols, None)?;
        let pw = &layers[2 + 2 * i];
        if is_skip {
            hw = pw.run(b, hd, &mut skips[i], cols, None)?;
            cur = Cur::Skip(i);
        } else {
            hw = pw.run(b, hd, a, cols, None)?;
            cur = Cur::A;
        }
    }
    Ok((hw, cur))
}

/// The head at full resolution (when it cannot run before the last resize), into `out`.
fn run_head(
    head: &FoldedConv,
    input: &[f32],
    hw: (usize, usize),
    b: &mut Vec<f32>,
    cols: &mut Vec<f32>,
    out: &mut [f32],
) -> Result<()> {
    let hh = head.run(input, hw, b, cols, None)?;
    let n = head.cout * hh.0 * hh.1;
    if out.len() != n {
        return Err(NetError::Input("depth output size mismatch".into()));
    }
    out.copy_from_slice(&b[..n]);
    Ok(())
}
