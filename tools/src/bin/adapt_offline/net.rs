//! Inference through the learner's view of R-DepthNet (`sol_adapt::refined_net`), and the
//! frame preprocessing of the tool.

use candle_core::{Device, Tensor};
use sol_adapt::TrainableDepth;
use sol_networks::graph::Normalization;
use sol_networks::DepthNet;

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
pub fn infer(t: &DepthNet, unit: &[f32], h: usize, w: usize) -> anyhow::Result<Vec<f32>> {
    let x = Tensor::from_slice(unit, (1, 3, h, w), &Device::Cpu)?;
    let y = t.forward_train(&x)?;
    Ok(y.flatten_all()?.to_vec1::<f32>()?)
}
