//! sol-networks: the networks of sol in candle on the CPU — R-DepthNet (FastDepth with
//! low-rank refiners) and the two DeepLab segmenters — with fast custom kernels.
//!
//! # Models
//! Each model folder (`<models_dir>/<name>/`, default `../shared/models`) holds
//! `weights.safetensors` and `graph.json`. The architectures are typed Rust ([`fastdepth`]:
//! `DwSeparable` encoder blocks and `NnConv5` decoder blocks; [`segmenter`]: inverted-bottleneck
//! blocks and an image-pooling ASPP head). A [`graph::GraphReader`] walks `graph.json` in
//! execution order while the typed code builds its layers, so a graph that does not match the
//! architecture, or a missing / mis-shaped tensor, fails at load with the file, op index and
//! tensor name. TensorFlow `SAME` padding (asymmetric at stride 2), explicit `PAD` ops,
//! dilation, fused activations, the nearest / bilinear (align-corners) resize modes and the
//! input normalisation are taken from the graph.
//!
//! Reference outputs are reproduced (tests in the default suite): FastDepth max abs error
//! 6e-6 m on both reference images; both segmenters 100 % of pixels.
//!
//! # Kernels
//! Raw kernels on caller-owned slices ([`kernels`]): pointwise convs as `gemm` products in
//! L2-sized column blocks with the bias / activation / residual epilogue fused
//! ([`kernels::pointwise::conv_gemm`]; AVX-512/AVX2 runtime-detected); depthwise convs with an
//! AVX-512 register-blocked kernel over a padded, stride-phase-split plane (AVX2 fallback);
//! RGB stems as a direct conv on the same block kernel; other dense convs through im2col.
//!
//! # Two paths over the same kernels
//! * **Inference** ([`DepthNet::predict_into`], [`Segmenter::segment_into`]): the layers run
//!   straight on reused buffers, without candle tensors or autograd, and allocate nothing of
//!   their own once warm (the `gemm` crate still allocates its packing buffers per call). The
//!   refiners are folded into the weights (`W0 + (α/r)·B·A`, `s·w` / `s·b + t`) and re-folded
//!   only when their values change, e.g. after a refiner swap or an optimiser step; identity
//!   refiners are not folded, so a fresh refiner is bit for bit the frozen network.
//!   Exact graph rewrites: fused nearest-resize + skip-add, FastDepth's per-pixel head before
//!   the last ×2 resize, and DeepLab's image-pooling branch folded into the ASPP projection bias.
//! * **Training** ([`DepthNet::forward`]): candle custom ops ([`ops`], [`refined_ops`]) over
//!   the same kernels and the same folded weights; their backward passes return only the input
//!   and refiner gradients — no weight gradient is ever computed for pre-trained weights.
//!
//! # API
//! ```no_run
//! use sol_networks::{Adam, AdamParams, DepthNet, ImageRef, PixelLayout, Segmenter};
//! # fn main() -> sol_networks::Result<()> {
//! let cfg = sol_config::depth::DepthConfig::default();
//! let models = std::path::Path::new("../shared/models");
//! let mut net = DepthNet::load(models, &cfg)?;           // refiners per cfg.refiner
//! let px = vec![0u8; 640 * 480 * 3];
//! let img = ImageRef::packed(640, 480, PixelLayout::Rgb8, &px);
//! let depth = net.predict(&img)?;                          // metres, 224×224
//! let mut out = sol_networks::DepthMap::default();         // per frame, buffers reused:
//! net.predict_into(&img, &mut out)?;
//! // Training: N×3×224×224 input normalised as net.normalization() → N×1×224×224 metres.
//! let x = net.input_tensor(&img)?;
//! let mut adam = Adam::new(net.named_refiner_vars(), AdamParams::default())?; // β 0.9/0.99
//! let loss = net.forward(&x)?.mean_all()?;
//! let grads = net.install(|| loss.backward())?;          // run backward in the net's pool
//! adam.step(&grads)?;
//! adam.set_lr(1e-5);
//! net.save_refiners(std::path::Path::new("refiners.safetensors"), Some(&adam.state()?))?;
//! let state = net.refiner_state()?;                        // swap between two inferences:
//! net.set_refiner_state(&state)?;
//! let mut seg = Segmenter::load(models, &cfg.segmenter, 1)?;
//! let s = seg.segment(&img)?;   // classes, confidence, instance_map, instances at 640×480
//! # let _ = (depth, s); Ok(()) }
//! ```
//! Camera intrinsics at the network resolution: `camera.resized(224, 224)`
//! (`sol_geometry::camera::PinholeCamera`); depth back to the image:
//! [`preprocess::upsample_map`].
#![warn(missing_docs)]

pub mod adam;
pub mod checkpoint;
pub mod error;
pub mod fastdepth;
mod folded;
pub mod graph;
pub mod instances;
pub mod kernels;
pub mod layers;
pub mod ops;
pub mod preprocess;
pub mod refined_ops;
pub mod refiner;
pub mod segmenter;
pub mod update;
pub mod weights;

pub use adam::{Adam, AdamParams, AdamState};
pub use checkpoint::RefinerState;
pub use error::{NetError, Result};
pub use fastdepth::{DepthMap, DepthNet, DepthTape};
pub use instances::Instance;
pub use preprocess::{ImageRef, PixelLayout};
pub use refiner::RefinerInit;
pub use segmenter::{Segmentation, Segmenter};
pub use update::{decode_update, encode_update, RefinerUpdate};
