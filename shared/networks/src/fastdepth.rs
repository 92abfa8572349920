//! R-DepthNet: FastDepth (MobileNetV1 encoder, NNConv5 decoder with additive skips) with
//! refiners, at 224×224, output in metres.

use crate::error::{NetError, Result};
use crate::graph::{GraphReader, Normalization};
use crate::layers::Conv;
use crate::ops::{NearestOp, UpsampleAddOp};
use crate::preprocess::{ImageRef, Preprocessor};
use crate::refiner::{RefinedConv, RefinerInit};
use crate::weights::WeightFile;
use candle_core::{Device, Tensor, Var};
use std::path::{Path, PathBuf};
use std::sync::Arc;

mod infer;
mod tape;

pub use tape::DepthTape;

/// Encoder block: depthwise 3×3 then pointwise, both ReLU6.
pub struct DwSeparable {
    /// Depthwise conv (stride 1 or 2).
    pub dw: RefinedConv,
    /// Pointwise conv.
    pub pw: RefinedConv,
}

/// Decoder block (NNConv5): depthwise 5×5, pointwise, nearest ×2, optional additive skip.
pub struct NnConv5 {
    /// Depthwise 5×5 conv.
    pub dw: RefinedConv,
    /// Pointwise conv.
    pub pw: RefinedConv,
    /// Output size of the nearest-neighbour resize `(H, W)`.
    pub up: (usize, usize),
    /// Encoder block whose output is added after the resize.
    pub skip: Option<usize>,
}

/// A depth map in metres at the network resolution (row-major, 0 = invalid).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DepthMap {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Depth in metres.
    pub data: Vec<f32>,
}

/// The FastDepth network with optional refiners.
pub struct DepthNet {
    model_dir: PathBuf,
    fingerprint: u64,
    stem: RefinedConv,
    encoder: Vec<DwSeparable>,
    decoder: Vec<NnConv5>,
    head: RefinedConv,
    input_hw: (usize, usize),
    norm: Normalization,
    init: Option<RefinerInit>,
    pre: Preprocessor,
    pool: Arc<rayon::ThreadPool>,
    plan: infer::DepthPlan,
}

const ENCODER_BLOCKS: usize = 13;
const DECODER_BLOCKS: usize = 5;

impl DepthNet {
    /// Loads `<models_dir>/<cfg.model>` (graph.json + weights.safetensors) with the refiners
    /// and thread count of `cfg`.
    pub fn load(models_dir: &Path, cfg: &sol_config::depth::DepthConfig) -> Result<Self> {
        let init = cfg.refiner.enabled.then_some(RefinerInit {
            rank: cfg.refiner.rank,
            alpha: cfg.refiner.alpha,
            seed: cfg.refiner.seed,
            scale_shift_gain: cfg.refiner.scale_shift_gain,
        });
        Self::load_dir(&models_dir.join(&cfg.model), init, cfg.threads)
    }

    /// Loads a model folder; `init = None` gives the frozen network without refiners.
    pub fn load_dir(dir: &Path, init: Option<RefinerInit>, threads: usize) -> Result<Self> {
        if let Some(i) = &init {
            let g = i.scale_shift_gain;
            if i.rank == 0 || !i.alpha.is_finite() || i.alpha <= 0.0 || !g.is_finite() || g <= 0.0 {
                return Err(NetError::Config(format!(
                    "refiner rank {} alpha {} scale-shift gain {g}",
                    i.rank, i.alpha
                )));
            }
        }
        let wf = WeightFile::load(&dir.join("weights.safetensors"))?;
        let mut g = GraphReader::open(&dir.join("graph.json"))?;
        let mut layer = 0u64;
        let mut conv =
            |g: &mut GraphReader, kind: &str, input: usize| -> Result<(RefinedConv, usize)> {
                let spec = g.conv(kind, input)?;
                layer += 1;
                Ok((
                    RefinedConv::new(Conv::load(&spec, &wf)?, init.as_ref(), layer)?,
                    spec.output,
                ))
            };
        let input_id = g.input_id;
        let (stem, mut prev) = conv(&mut g, "CONV_2D", input_id)?;
        let mut encoder = Vec::new();
        let mut enc_ids = Vec::new();
        for _ in 0..ENCODER_BLOCKS {
            let (dw, id) = conv(&mut g, "DEPTHWISE_CONV_2D", prev)?;
            let (pw, id) = conv(&mut g, "CONV_2D", id)?;
            encoder.push(DwSeparable { dw, pw });
            enc_ids.push(id);
            prev = id;
        }
        let mut decoder = Vec::new();
        for _ in 0..DECODER_BLOCKS {
            let (dw, id) = conv(&mut g, "DEPTHWISE_CONV_2D", prev)?;
            let (pw, id) = conv(&mut g, "CONV_2D", id)?;
            let rz = g.expect("RESIZE_NEAREST_NEIGHBOR")?;
            g.check_input(&rz, id)?;
            if rz.align_corners == Some(true) || rz.half_pixel_centers == Some(true) {
                return Err(g.err("only align_corners = half_pixel_centers = false is implemented"));
            }
            let [uh, uw] = rz.size.ok_or_else(|| g.err("resize without size"))?;
            prev = rz.output;
            let mut skip = None;
            if g.next_kind()? == "ADD" {
                let add = g.expect("ADD")?;
                let other = add
                    .inputs
                    .iter()
                    .map(|&i| g.resolve(i))
                    .find(|&i| i != g.resolve(rz.output))
                    .ok_or_else(|| g.err("ADD without a skip input"))?;
                let k = enc_ids
                    .iter()
                    .position(|&e| e == other)
                    .ok_or_else(|| g.err("skip input is not an encoder block output"))?;
                g.check_inputs(&add, &[other, rz.output])
                    .or_else(|_| g.check_inputs(&add, &[rz.output, other]))?;
                if g.shape(other)?[..2] != [uh, uw] {
                    return Err(g.err("skip tensor size differs from the resize output"));
                }
                skip = Some(k);
                prev = add.output;
            }
            decoder.push(NnConv5 {
                dw,
                pw,
                up: (uh, uw),
                skip,
            });
        }
        let (head, _) = conv(&mut g, "CONV_2D", prev)?;
        let input_hw = (g.input_hwc[0], g.input_hwc[1]);
        let norm = g.norm;
        g.finish()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .map_err(|e| NetError::Config(format!("thread pool: {e}")))?;
        tracing::info!(model = %dir.display(), refiners = init.is_some(), "depth network loaded");
        let mut net = Self {
            model_dir: dir.to_path_buf(),
            fingerprint: wf.fingerprint(),
            stem,
            encoder,
            decoder,
            head,
            input_hw,
            norm,
            init,
            pre: Preprocessor::new(input_hw.1, input_hw.0, norm),
            pool: Arc::new(pool),
            plan: infer::DepthPlan::empty(),
        };
        net.plan = infer::DepthPlan::new(&net);
        Ok(net)
    }

    /// Network input size `(H, W)`.
    pub fn input_size(&self) -> (usize, usize) {
        self.input_hw
    }

    /// Input normalisation (`x = (u8 − offset) · scale`; FastDepth: u8 / 255).
    pub fn normalization(&self) -> Normalization {
        self.norm
    }

    /// The model folder this was loaded from.
    pub fn model_dir(&self) -> &Path {
        &self.model_dir
    }

    /// Hash of the weights file (identifies the base model in checkpoints).
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }

    /// Refiner settings (`None` = no refiners).
    pub fn refiner_init(&self) -> Option<RefinerInit> {
        self.init
    }

    /// Runs `f` inside this network's kernel thread pool (use it around `backward()` too).
    pub fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        self.pool.install(f)
    }

    /// Differentiable forward pass: `x` is `N × 3 × H × W`, normalised as
    /// [`Self::normalization`]; returns `N × 1 × H × W` depth in metres. Gradients flow to the
    /// refiner variables only (frozen weights never get a gradient).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.pool.install(|| self.forward_inner(x))
    }

    /// Refuses an input that is not N×3×H×W at the network's size.
    fn check_input(&self, x: &Tensor) -> Result<()> {
        let (_, c, h, w) = x.dims4()?;
        if c != 3 || (h, w) != self.input_hw {
            return Err(NetError::Input(format!(
                "depth network input must be N×3×{}×{}, got {:?}",
                self.input_hw.0,
                self.input_hw.1,
                x.dims()
            )));
        }
        Ok(())
    }

    fn forward_inner(&self, x: &Tensor) -> Result<Tensor> {
        self.check_input(x)?;
        let mut y = self.stem.forward(x)?;
        let mut feats = Vec::with_capacity(self.encoder.len());
        for b in &self.encoder {
            y = b.pw.forward(&b.dw.forward(&y)?)?;
            feats.push(y.clone());
        }
        for d in &self.decoder {
            y = d.pw.forward(&d.dw.forward(&y)?)?;
            y = match d.skip {
                Some(k) => y.apply_op2(&feats[k], UpsampleAddOp)?,
                None => y.apply_op1(NearestOp {
                    ho: d.up.0,
                    wo: d.up.1,
                })?,
            };
        }
        self.head.forward(&y)
    }

    /// Resizes and normalises one image into an `1 × 3 × H × W` input tensor.
    pub fn input_tensor(&mut self, img: &ImageRef<'_>) -> Result<Tensor> {
        let (h, w) = self.input_hw;
        let buf = self.pre.run(img)?;
        Ok(Tensor::from_slice(buf, (1, 3, h, w), &Device::Cpu)?)
    }

    /// Predicts depth (metres, network resolution) for one image into `out`.
    ///
    /// Runs the allocation-free inference path: the current refiner values are folded into the
    /// weights (re-folded only when they changed since the last call), and the result equals
    /// [`Self::forward`] on the same input up to float rounding (bit for bit without refiners
    /// or with identity refiners).
    pub fn predict_into(&mut self, img: &ImageRef<'_>, out: &mut DepthMap) -> Result<()> {
        self.pre.run(img)?;
        // Moved out for the call so that the plan can borrow the input (no allocation: an
        // empty preprocessor holds an empty buffer).
        let pre = std::mem::replace(&mut self.pre, Preprocessor::new(0, 0, self.norm));
        let res = self.run_plan(pre.buffer(), out);
        self.pre = pre;
        res
    }

    /// Predicts depth from an already normalised planar `3 × H × W` input (as
    /// [`Self::last_input`] or a row of a training batch) into `out`, on the inference path.
    pub fn predict_normalized_into(&mut self, x: &[f32], out: &mut DepthMap) -> Result<()> {
        self.run_plan(x, out)
    }

    /// The normalised planar `3 × H × W` input of the last [`Self::predict_into`] /
    /// [`Self::input_tensor`] call (what the adaptation keeps of a frame).
    pub fn last_input(&self) -> &[f32] {
        self.pre.buffer()
    }

    /// Predicts depth for one image.
    pub fn predict(&mut self, img: &ImageRef<'_>) -> Result<DepthMap> {
        let mut out = DepthMap::default();
        self.predict_into(img, &mut out)?;
        Ok(out)
    }

    /// All refiner layers in execution order.
    pub fn refined_layers(&self) -> Vec<&RefinedConv> {
        let mut v = vec![&self.stem];
        for b in &self.encoder {
            v.push(&b.dw);
            v.push(&b.pw);
        }
        for d in &self.decoder {
            v.push(&d.dw);
            v.push(&d.pw);
        }
        v.push(&self.head);
        v
    }

    /// Trainable refiner tensors with stable names (`<layer>.lora_a`, `.lora_b`, `.scale`,
    /// `.shift`), in execution order; empty without refiners.
    pub fn named_refiner_vars(&self) -> Vec<(String, Var)> {
        let mut out = Vec::new();
        for l in self.refined_layers() {
            l.collect_vars(&mut out);
        }
        out
    }

    /// The trainable refiner tensors (hand them to [`crate::Adam`]).
    pub fn refiner_vars(&self) -> Vec<Var> {
        self.named_refiner_vars()
            .into_iter()
            .map(|(_, v)| v)
            .collect()
    }
}
