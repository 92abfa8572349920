//! R-DepthNet as the learner sees it: [`TrainableDepth`] for [`DepthNet`], the one place that
//! maps the learner's `[0, 1]` images to the network's normalised input and picks the
//! network's own (taped) backward pass. The depth service and `adapt_offline` both train
//! through it.

use crate::adapter::TrainableDepth;
use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use sol_networks::{DepthNet, DepthTape};

/// `[0, 1]` RGB images → the network's normalised input (`(255 x − offset) · scale`).
fn normalised(net: &DepthNet, images: &Tensor) -> candle_core::Result<Tensor> {
    let n = net.normalization();
    images.affine(255.0 * n.scale as f64, -(n.offset as f64) * n.scale as f64)
}

fn candle_err(e: impl std::fmt::Display) -> candle_core::Error {
    candle_core::Error::Msg(e.to_string())
}

impl TrainableDepth for DepthNet {
    fn forward_train(&self, images: &Tensor) -> candle_core::Result<Tensor> {
        self.forward(&normalised(self, images)?).map_err(candle_err)
    }

    fn trainable_vars(&self) -> Vec<Var> {
        self.refiner_vars()
    }

    fn in_pool(&self, f: &mut (dyn FnMut() + Send)) {
        self.install(f)
    }

    fn forward_taped(&self, images: &Tensor) -> candle_core::Result<Option<(Tensor, DepthTape)>> {
        // The taped pass runs refined layers only; without refiners candle's graph it is.
        if self.refiner_init().is_none() {
            return Ok(None);
        }
        DepthNet::forward_taped(self, &normalised(self, images)?)
            .map(Some)
            .map_err(candle_err)
    }

    fn backward_taped(
        &self,
        tape: DepthTape,
        grad: &Tensor,
        grads: &mut GradStore,
    ) -> candle_core::Result<()> {
        DepthNet::backward_taped(self, tape, grad, grads).map_err(candle_err)
    }
}
