//! Frozen convolution layers built from a [`ConvSpec`] and the weights file.

use crate::error::{NetError, Result};
use crate::graph::ConvSpec;
use crate::kernels::{activation::Activation, Window};
use crate::ops::{ActOp, DenseOp, DepthwiseOp, FrozenWeights, PointwiseOp};
use crate::weights::WeightFile;
use candle_core::Tensor;
use std::sync::Arc;

/// The three convolution shapes of the networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConvKind {
    /// k×k, groups = 1.
    Dense,
    /// 1×1, stride 1, no padding, groups = 1.
    Pointwise,
    /// groups = channels.
    Depthwise,
}

/// A pre-trained (frozen) convolution with folded batch norm and a fused activation.
#[derive(Clone)]
pub struct Conv {
    /// Layer name: the weight tensor's prefix (e.g. `op005_conv_2d`).
    pub name: String,
    /// Shape class.
    pub kind: ConvKind,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Window geometry.
    pub win: Window,
    /// Activation after the bias.
    pub act: Activation,
    weights: Arc<FrozenWeights>,
}

impl Conv {
    /// Loads the layer described by `spec` from `wf`, checking names and shapes.
    pub fn load(spec: &ConvSpec, wf: &WeightFile) -> Result<Self> {
        let [o, i, kh, kw] = spec.weight_shape;
        let weight = wf.get(&spec.weight, &spec.weight_shape)?;
        let bias = wf.get(&spec.bias, &[o])?;
        let win = spec.win;
        let kind = if spec.groups == 1 {
            let plain = kh == 1 && kw == 1 && win.stride == 1 && win.pad == Default::default();
            if plain {
                ConvKind::Pointwise
            } else {
                ConvKind::Dense
            }
        } else if spec.groups == o && i == 1 {
            ConvKind::Depthwise
        } else {
            return Err(NetError::Graph {
                path: wf.path().to_path_buf(),
                index: spec.index,
                message: format!("unsupported grouped conv (groups {})", spec.groups),
            });
        };
        let cin = if kind == ConvKind::Depthwise { o } else { i };
        let name = spec.weight.trim_end_matches(".weight").to_string();
        Ok(Self {
            name,
            kind,
            cin,
            cout: o,
            win,
            act: spec.act,
            weights: Arc::new(FrozenWeights { weight, bias }),
        })
    }

    /// Builds a layer from raw parts (weights `[Cout, Cin/groups·kh·kw]` flattened); used by
    /// tests and synthetic models. Sizes are checked.
    #[allow(clippy::too_many_arguments)]
    pub fn from_parts(
        name: &str,
        kind: ConvKind,
        cin: usize,
        cout: usize,
        win: Window,
        act: Activation,
        weight: Vec<f32>,
        bias: Vec<f32>,
    ) -> Result<Self> {
        let per = if kind == ConvKind::Depthwise { 1 } else { cin } * win.kh * win.kw;
        if weight.len() != cout * per || bias.len() != cout {
            return Err(NetError::Input(format!(
                "layer {name}: weight/bias sizes do not match"
            )));
        }
        let weights = Arc::new(FrozenWeights { weight, bias });
        Ok(Self {
            name: name.into(),
            kind,
            cin,
            cout,
            win,
            act,
            weights,
        })
    }

    /// Output with the fused activation.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, self.act)
    }

    /// Output before the activation (bias included), for layers with a refiner.
    pub fn forward_pre(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, Activation::None)
    }

    /// Applies this layer's activation to a pre-activation tensor.
    pub fn activate(&self, z: &Tensor) -> Result<Tensor> {
        if self.act == Activation::None {
            return Ok(z.clone());
        }
        Ok(z.contiguous()?.apply_op1(ActOp(self.act))?)
    }

    fn run(&self, x: &Tensor, act: Activation) -> Result<Tensor> {
        let x = x.contiguous()?;
        let w = self.weights.clone();
        let y = match self.kind {
            ConvKind::Pointwise => x.apply_op1(PointwiseOp {
                w,
                cin: self.cin,
                cout: self.cout,
                act,
            })?,
            ConvKind::Depthwise => x.apply_op1(DepthwiseOp {
                w,
                channels: self.cin,
                win: self.win,
                act,
            })?,
            ConvKind::Dense => x.apply_op1(DenseOp {
                w,
                cin: self.cin,
                cout: self.cout,
                win: self.win,
                act,
            })?,
        };
        Ok(y)
    }

    /// The frozen weights (shared, never trained).
    pub fn frozen(&self) -> Arc<FrozenWeights> {
        self.weights.clone()
    }

    /// Number of frozen parameters.
    pub fn parameter_count(&self) -> usize {
        self.weights.weight.len() + self.weights.bias.len()
    }
}
