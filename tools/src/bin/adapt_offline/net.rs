//! R-DepthNet behind `sol_adapt::TrainableDepth`, and the frame preprocessing of the tool.

use candle_core::{Device, Tensor, Var};
use sol_adapt::TrainableDepth;
use sol_networks::graph::Normalization;
use sol_networks::DepthNet;

/// The network as seen by the adapter: `[0, 1]` images in, metres out.
pub struct Trainable<'a> {
    /// The network.
    pub net: &'a DepthNet,
    /// Its refiner tensors.
    pub vars: Vec<Var>,
}

impl TrainableDepth for Trainable<'_> {
    fn forward_train(&self, images: &Tensor) -> candle_core::Result<Tensor> {
        let n = self.net.normalization();
        let x = images.affine(255.0 * n.scale as f64, -(n.offset as f64) * n.scale as f64)?;
        self.net
            .forward(&x)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }

    fn in_pool(&self, f: &mut (dyn FnMut() + Send)) {
        self.net.install(f)
    }

    fn forward_taped(
        &self,
        images: &Tensor,
    ) -> candle_core::Result<Option<(Tensor, sol_networks::DepthTape)>> {
        // The taped pass runs refined layers only; without refiners candle's graph it is.
        if self.net.refiner_init().is_none() {
            return Ok(None);
        }
        let n = self.net.normalization();
        let x = images.affine(255.0 * n.scale as f64, -(n.offset as f64) * n.scale as f64)?;
        self.net
            .forward_taped(&x)
            .map(Some)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }

    fn backward_taped(
        &self,
        tape: sol_networks::DepthTape,
        grad: &Tensor,
        grads: &mut candle_core::backprop::GradStore,
    ) -> candle_core::Result<()> {
        self.net
            .backward_taped(tape, grad, grads)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))
    }

    fn trainable_vars(&self) -> Vec<Var> {
        self.vars.clone()
    }
}

/// Normalised planar input → `[0, 1]` planar.
pub fn to_unit(x: &[f32], n: Normalization, out: &mut Vec<f32>) {
    out.clear();
    out.extend(
        x.iter()
            .map(|v| ((v / n.scale + n.offset) / 255.0).clamp(0.0, 1.0)),
    );
}

/// `[0, 1]` planar 3×H×W → interleaved RGB8.
pub fn to_rgb8(planar: &[f32], n: usize, out: &mut Vec<u8>) {
    out.clear();
    out.resize(3 * n, 0);
    for i in 0..n {
        for c in 0..3 {
            out[3 * i + c] = (planar[c * n + i] * 255.0).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Runs the network on one `[0, 1]` planar image, returning H·W depths.
pub fn infer(t: &Trainable<'_>, unit: &[f32], h: usize, w: usize) -> anyhow::Result<Vec<f32>> {
    let x = Tensor::from_slice(unit, (1, 3, h, w), &Device::Cpu)?;
    let y = t.forward_train(&x)?;
    Ok(y.flatten_all()?.to_vec1::<f32>()?)
}
