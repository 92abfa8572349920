//! The training path of [`DepthNet`] with its own backward pass: the same fused ops as
//! [`DepthNet::forward`], run outside candle's autograd graph, the layers' inputs and outputs
//! kept on a [`DepthTape`], and the backward pass walking the layers in reverse.
//!
//! candle's backward gives every tensor of the graph its gradient through
//! `zeros_like + add` (an allocation, a zero fill and a full pass per activation, ~15 % of a
//! learning step); here each op's gradient is handed to the next op as it is, and the one
//! tensor with two consumers (an encoder output that is also a decoder skip) sums its two
//! gradients once. Bit for bit candle's gradients: the ops' backward functions are the same,
//! `0 + g` is `g`, and a sum of two is the same in either order.
//!
//! **Batch chunks in parallel.** With a kernel pool of k ≥ 2 threads the batch is cut into
//! k contiguous chunks (at most one per image) that go through the network side by side, one
//! per pool thread, forward and backward. The network maps every image on its own, so the depth
//! is bit for bit that of the whole batch; the refiners' gradients are the chunks' gradients
//! summed in chunk order, which differs from one whole-batch pass by float rounding only (and
//! is the same from run to run). A layer's kernels parallelise inside one image's rows and
//! channels, which on small 224 × 224 maps left a second thread mostly waiting; a chunk per
//! thread keeps both busy and only meets once per pass.

use super::DepthNet;
use crate::error::{NetError, Result};
use crate::ops::{NearestOp, UpsampleAddOp};
use crate::refiner::{Fused, RefinedConv};
use candle_core::backprop::GradStore;
use candle_core::{CustomOp1, CustomOp2, CustomOp3, Tensor};

/// What a taped forward pass keeps for [`DepthNet::backward_taped`]: one tape per batch
/// chunk, in batch order.
pub struct DepthTape {
    chunks: Vec<ChunkTape>,
}

/// The tape of one contiguous chunk of the batch.
struct ChunkTape {
    /// Images in the chunk.
    batch: usize,
    /// Input and output of every refined layer, in execution order.
    layers: Vec<(Tensor, Tensor)>,
    /// Input of every decoder block's resize, in execution order.
    lows: Vec<Tensor>,
}

impl std::fmt::Debug for DepthTape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DepthTape")
            .field("chunks", &self.chunks.len())
            .field("layers", &self.chunks.first().map_or(0, |c| c.layers.len()))
            .finish()
    }
}

impl DepthTape {
    /// Batch chunks that went through the network side by side (1 = one pass).
    pub fn chunks(&self) -> usize {
        self.chunks.len()
    }
}

/// `(start, len)` of `k` contiguous chunks of a batch of `b` (the first `b % k` one longer).
fn chunk_bounds(b: usize, k: usize) -> Vec<(usize, usize)> {
    let k = k.clamp(1, b.max(1));
    let (base, extra) = (b / k, b % k);
    let mut start = 0;
    (0..k)
        .map(|i| {
            let len = base + usize::from(i < extra);
            let r = (start, len);
            start += len;
            r
        })
        .collect()
}

fn no_refiner() -> NetError {
    NetError::Config("a taped forward pass needs refiners on every layer".into())
}

fn short_tape() -> NetError {
    NetError::Input("the tape does not match the network".into())
}

/// Runs one refined layer outside the graph and records its input and output.
fn run(
    layer: &RefinedConv,
    x: &Tensor,
    input_grad: bool,
    tape: &mut Vec<(Tensor, Tensor)>,
) -> Result<Tensor> {
    let x = x.contiguous()?;
    let (op, p1, p2) = layer.fused(input_grad).ok_or_else(no_refiner)?;
    let (p1, p2) = (p1.as_tensor().detach(), p2.as_tensor().detach());
    let y = match &op {
        Fused::Lora(op) => x.apply_op3_no_bwd(&p1, &p2, op)?,
        Fused::ScaleShift(op) => x.apply_op3_no_bwd(&p1, &p2, op)?,
    };
    tape.push((x, y.clone()));
    Ok(y)
}

/// Backward of one refined layer: its refiners' gradients go into `grads`; returns the
/// input's gradient (`None` when `input_grad` is false).
fn back(
    layer: &RefinedConv,
    g: &Tensor,
    input_grad: bool,
    tape: &mut Vec<(Tensor, Tensor)>,
    grads: &mut GradStore,
) -> Result<Option<Tensor>> {
    let (x, y) = tape.pop().ok_or_else(short_tape)?;
    let (op, p1, p2) = layer.fused(input_grad).ok_or_else(no_refiner)?;
    let (dx, d1, d2) = match &op {
        Fused::Lora(op) => op.bwd(&x, p1.as_tensor(), p2.as_tensor(), &y, g)?,
        Fused::ScaleShift(op) => op.bwd(&x, p1.as_tensor(), p2.as_tensor(), &y, g)?,
    };
    for (p, d) in [(p1, d1), (p2, d2)] {
        if let Some(d) = d {
            grads.insert(p.as_tensor(), d);
        }
    }
    Ok(dx)
}

impl DepthNet {
    /// [`Self::forward`] outside candle's graph: the same depth (bit for bit), and a tape for
    /// [`Self::backward_taped`]. Needs refiners on every layer. With a pool of k ≥ 2 threads
    /// the batch runs as k chunks side by side (module docs).
    pub fn forward_taped(&self, x: &Tensor) -> Result<(Tensor, DepthTape)> {
        self.pool.install(|| {
            let b = x.dims().first().copied().unwrap_or(0);
            let bounds = chunk_bounds(b, self.pool.current_num_threads());
            if bounds.len() <= 1 {
                let (depth, tape) = self.forward_taped_inner(x)?;
                return Ok((depth, DepthTape { chunks: vec![tape] }));
            }
            use rayon::prelude::*;
            let parts: Vec<Result<(Tensor, ChunkTape)>> = bounds
                .par_iter()
                .map(|&(start, len)| self.forward_taped_inner(&x.narrow(0, start, len)?))
                .collect();
            let mut depths = Vec::with_capacity(parts.len());
            let mut chunks = Vec::with_capacity(parts.len());
            for part in parts {
                let (depth, tape) = part?;
                depths.push(depth);
                chunks.push(tape);
            }
            Ok((Tensor::cat(&depths, 0)?, DepthTape { chunks }))
        })
    }

    fn forward_taped_inner(&self, x: &Tensor) -> Result<(Tensor, ChunkTape)> {
        self.check_input(x)?;
        let batch = x.dims().first().copied().unwrap_or(0);
        let mut layers = Vec::with_capacity(2 + 2 * (self.encoder.len() + self.decoder.len()));
        let mut lows = Vec::with_capacity(self.decoder.len());
        let mut y = run(&self.stem, &x.detach(), false, &mut layers)?;
        let mut feats = Vec::with_capacity(self.encoder.len());
        for b in &self.encoder {
            y = run(&b.dw, &y, true, &mut layers)?;
            y = run(&b.pw, &y, true, &mut layers)?;
            feats.push(y.clone());
        }
        for d in &self.decoder {
            y = run(&d.dw, &y, true, &mut layers)?;
            y = run(&d.pw, &y, true, &mut layers)?;
            lows.push(y.clone());
            y = match d.skip {
                Some(k) => y.apply_op2_no_bwd(&feats[k], &UpsampleAddOp)?,
                None => y.apply_op1_no_bwd(&NearestOp {
                    ho: d.up.0,
                    wo: d.up.1,
                })?,
            };
        }
        let depth = run(&self.head, &y, true, &mut layers)?;
        Ok((
            depth,
            ChunkTape {
                batch,
                layers,
                lows,
            },
        ))
    }

    /// The backward pass of a [`Self::forward_taped`] call for the depth's gradient `grad`:
    /// every refiner tensor's gradient is inserted into `grads` (keyed by its `Var`), as
    /// candle's `backward` would give it. The chunks of a chunked pass run side by side, each
    /// into its own store; their gradients are then summed in chunk order.
    pub fn backward_taped(
        &self,
        tape: DepthTape,
        grad: &Tensor,
        grads: &mut GradStore,
    ) -> Result<()> {
        self.pool.install(|| {
            let DepthTape { mut chunks } = tape;
            if chunks.len() == 1 {
                let chunk = chunks.pop().ok_or_else(short_tape)?;
                return self.backward_taped_inner(chunk, grad, grads);
            }
            let mut starts = Vec::with_capacity(chunks.len());
            let mut start = 0;
            for c in &chunks {
                starts.push(start);
                start += c.batch;
            }
            if grad.dims().first().copied() != Some(start) {
                return Err(short_tape());
            }
            use rayon::prelude::*;
            let stores: Vec<Result<GradStore>> = chunks
                .into_par_iter()
                .zip(starts)
                .map(|(chunk, start)| {
                    let g = grad.narrow(0, start, chunk.batch)?;
                    let mut store = GradStore::default();
                    self.backward_taped_inner(chunk, &g, &mut store)?;
                    Ok(store)
                })
                .collect();
            for store in stores {
                grads.extend(store?)?;
            }
            Ok(())
        })
    }

    fn backward_taped_inner(
        &self,
        tape: ChunkTape,
        grad: &Tensor,
        grads: &mut GradStore,
    ) -> Result<()> {
        let ChunkTape {
            mut layers,
            mut lows,
            ..
        } = tape;
        let t = &mut layers;
        let mut g = back(&self.head, grad, true, t, grads)?.ok_or_else(short_tape)?;
        let mut skip_grads: Vec<Option<Tensor>> = vec![None; self.encoder.len()];
        for d in self.decoder.iter().rev() {
            let low = lows.pop().ok_or_else(short_tape)?;
            // The resize ops' backward read only the input's shape and the gradient (the skip
            // and output arguments are unused).
            g = match d.skip {
                Some(k) => {
                    let (gl, gs) = UpsampleAddOp.bwd(&low, &low, &low, &g)?;
                    let gs = gs.ok_or_else(short_tape)?;
                    skip_grads[k] = Some(match skip_grads[k].take() {
                        Some(prev) => prev.add(&gs)?,
                        None => gs,
                    });
                    gl.ok_or_else(short_tape)?
                }
                None => NearestOp {
                    ho: d.up.0,
                    wo: d.up.1,
                }
                .bwd(&low, &low, &g)?
                .ok_or_else(short_tape)?,
            };
            g = back(&d.pw, &g, true, t, grads)?.ok_or_else(short_tape)?;
            g = back(&d.dw, &g, true, t, grads)?.ok_or_else(short_tape)?;
        }
        for (i, b) in self.encoder.iter().enumerate().rev() {
            if let Some(s) = skip_grads[i].take() {
                g = s.add(&g)?;
            }
            g = back(&b.pw, &g, true, t, grads)?.ok_or_else(short_tape)?;
            g = back(&b.dw, &g, true, t, grads)?.ok_or_else(short_tape)?;
        }
        back(&self.stem, &g, false, t, grads)?;
        if !layers.is_empty() || !lows.is_empty() {
            return Err(short_tape());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::chunk_bounds;

    #[test]
    fn chunks_cover_the_batch_in_order() {
        assert_eq!(chunk_bounds(4, 2), vec![(0, 2), (2, 2)]);
        assert_eq!(chunk_bounds(5, 2), vec![(0, 3), (3, 2)]);
        assert_eq!(chunk_bounds(3, 8), vec![(0, 1), (1, 1), (2, 1)]);
        assert_eq!(chunk_bounds(4, 1), vec![(0, 4)]);
        assert_eq!(chunk_bounds(0, 2), vec![(0, 0)]);
    }
}
