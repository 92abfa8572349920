//! DeepLab segmenters (DeepLabV3 MobileNetV2 / Pascal VOC and DeepLab MobileNet-EdgeTPU /
//! Cityscapes) at 513×513 (or the configured `input_size`, 385×385 by default): inverted-bottleneck backbone with dilated depthwise convs, an
//! image-pooling ASPP head, bilinear (align-corners) upsampling to the image and arg-max.

use crate::error::{NetError, Result};
use crate::graph::{ConvSpec, GraphReader};
use crate::instances::{connected_instances, Instance};
use crate::layers::Conv;
use crate::preprocess::{ImageRef, Preprocessor};
use crate::weights::WeightFile;
use candle_core::Tensor;
use sol_config::depth::{SegmenterConfig, SegmenterKind};
use std::path::Path;
use std::sync::Arc;

mod infer;

/// Pascal VOC class names (DeepLabV3 MobileNetV2).
pub const PASCAL_CLASSES: [&str; 21] = [
    "background",
    "aeroplane",
    "bicycle",
    "bird",
    "boat",
    "bottle",
    "bus",
    "car",
    "cat",
    "chair",
    "cow",
    "dining table",
    "dog",
    "horse",
    "motorbike",
    "person",
    "potted plant",
    "sheep",
    "sofa",
    "train",
    "tv/monitor",
];

/// Cityscapes class names (DeepLab EdgeTPU).
pub const CITYSCAPES_CLASSES: [&str; 19] = [
    "road",
    "sidewalk",
    "building",
    "wall",
    "fence",
    "pole",
    "traffic light",
    "traffic sign",
    "vegetation",
    "terrain",
    "sky",
    "person",
    "rider",
    "car",
    "truck",
    "bus",
    "train",
    "motorcycle",
    "bicycle",
];

/// One inverted-bottleneck block: optional expansion (1×1 or fused 3×3), optional depthwise
/// conv, linear projection, and a residual add when the graph has one.
pub struct BottleneckBlock {
    /// Convs applied in order (expansion, depthwise, projection — whichever exist).
    pub layers: Vec<Conv>,
    /// Whether the block input is added to the projection.
    pub residual: bool,
}

/// The image-pooling ASPP head and classifier.
pub struct AsppHead {
    /// Convs after the last bottleneck block, before the pooling (EdgeTPU: 1×1 to 1280).
    pub pre: Vec<Conv>,
    /// 1×1 conv on the features.
    pub branch: Conv,
    /// 1×1 conv on the globally averaged features (broadcast back to H×W).
    pub pooled: Conv,
    /// Whether the pooled branch comes first in the concatenation.
    pub pooled_first: bool,
    /// 1×1 projection of the concatenation.
    pub project: Conv,
    /// 1×1 classifier (logits).
    pub classifier: Conv,
}

/// Output of [`Segmenter::segment`], at the image resolution.
#[derive(Debug, Clone, Default)]
pub struct Segmentation {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Arg-max class per pixel.
    pub classes: Vec<u8>,
    /// Softmax probability of the chosen class per pixel.
    pub confidence: Vec<f32>,
    /// Instance label per pixel (0 = none, else `1 + index` into `instances`).
    pub instance_map: Vec<u32>,
    /// Connected regions per class (background excluded for Pascal), area-filtered.
    pub instances: Vec<Instance>,
}

/// A loaded segmenter.
pub struct Segmenter {
    kind: SegmenterKind,
    cfg: SegmenterConfig,
    stem: Conv,
    blocks: Vec<BottleneckBlock>,
    head: AsppHead,
    input_hw: (usize, usize),
    align_corners: bool,
    num_classes: usize,
    pre: Preprocessor,
    pool: Arc<rayon::ThreadPool>,
    plan: Option<infer::SegPlan>,
}

impl Segmenter {
    /// Loads `<models_dir>/<cfg.kind.model_dir()>`.
    pub fn load(models_dir: &Path, cfg: &SegmenterConfig, threads: usize) -> Result<Self> {
        let dir = models_dir.join(cfg.kind.model_dir());
        let wf = WeightFile::load(&dir.join("weights.safetensors"))?;
        let mut g = GraphReader::open(&dir.join("graph.json"))?;
        let input_id = g.input_id;
        let stem_spec = g.conv("CONV_2D", input_id)?;
        let stem = Conv::load(&stem_spec, &wf)?;
        let mut prev = stem_spec.output;
        let mut blocks = Vec::new();
        let mut pending: Vec<Conv> = Vec::new();
        let mut block_in = prev;
        loop {
            let kind = g.next_kind()?;
            if kind == "AVERAGE_POOL_2D" {
                break;
            }
            let spec: ConvSpec = g.conv(&kind, prev)?;
            let conv = Conv::load(&spec, &wf)?;
            prev = spec.output;
            let linear = conv.act == crate::kernels::activation::Activation::None;
            pending.push(conv);
            if linear {
                let mut residual = false;
                if g.next_kind()? == "ADD" {
                    let add = g.expect("ADD")?;
                    g.check_inputs(&add, &[prev, block_in])?;
                    prev = add.output;
                    residual = true;
                }
                blocks.push(BottleneckBlock {
                    layers: std::mem::take(&mut pending),
                    residual,
                });
                block_in = prev;
            }
        }
        let (head, logits_id) = read_head(&mut g, &wf, prev, pending)?;
        let mut align_corners = true;
        let mut last = logits_id;
        while g.next_kind()? == "RESIZE_BILINEAR" {
            let rz = g.expect("RESIZE_BILINEAR")?;
            g.check_input(&rz, last)?;
            align_corners = rz.align_corners.unwrap_or(false);
            last = rz.output;
        }
        let am = g.expect("ARG_MAX")?;
        g.check_input(&am, last)?;
        // The configured input size, not necessarily the graph's own: every layer is
        // convolutional and the ASPP pools globally, so the plan runs at any size.
        let input_hw = (cfg.input_size[1] as usize, cfg.input_size[0] as usize);
        let norm = g.norm;
        g.finish()?;
        let num_classes = head.classifier.cout;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .map_err(|e| NetError::Config(format!("thread pool: {e}")))?;
        let mut seg = Self {
            kind: cfg.kind,
            cfg: cfg.clone(),
            stem,
            blocks,
            head,
            input_hw,
            align_corners,
            num_classes,
            pre: Preprocessor::new(input_hw.1, input_hw.0, norm),
            pool: Arc::new(pool),
            plan: None,
        };
        seg.plan = Some(infer::SegPlan::new(&seg)?);
        Ok(seg)
    }

    /// Which network this is.
    pub fn kind(&self) -> SegmenterKind {
        self.kind
    }

    /// Class names, indexed by class id.
    pub fn class_names(&self) -> &'static [&'static str] {
        match self.kind {
            SegmenterKind::Pascal => &PASCAL_CLASSES,
            SegmenterKind::Cityscapes => &CITYSCAPES_CLASSES,
        }
    }

    /// Number of classes.
    pub fn num_classes(&self) -> usize {
        self.num_classes
    }

    /// Network input size `(H, W)` (`depth.segmenter.input_size`).
    pub fn input_size(&self) -> (usize, usize) {
        self.input_hw
    }

    /// Low-resolution logits `1 × C × h × w` for an already normalised `1 × 3 × H × W` input.
    pub fn logits(&self, x: &Tensor) -> Result<Tensor> {
        self.pool.install(|| {
            let mut y = self.stem.forward(x)?;
            for b in &self.blocks {
                let mut z = y.clone();
                for l in &b.layers {
                    z = l.forward(&z)?;
                }
                y = if b.residual { (z + y)? } else { z };
            }
            let h = &self.head;
            for l in &h.pre {
                y = l.forward(&y)?;
            }
            let (_, _, fh, fw) = y.dims4()?;
            let branch = h.branch.forward(&y)?;
            let pooled = h.pooled.forward(&y.mean_keepdim(2)?.mean_keepdim(3)?)?;
            let (n, c, _, _) = pooled.dims4()?;
            let pooled = pooled.broadcast_as((n, c, fh, fw))?;
            let cat = if h.pooled_first {
                Tensor::cat(&[&pooled, &branch], 1)?
            } else {
                Tensor::cat(&[&branch, &pooled], 1)?
            };
            let y = h.project.forward(&cat)?;
            h.classifier.forward(&y)
        })
    }

    /// Segments one image: class ids and confidence at the image resolution, plus instances.
    pub fn segment(&mut self, img: &ImageRef<'_>) -> Result<Segmentation> {
        let mut out = Segmentation::default();
        self.segment_into(img, &mut out)?;
        Ok(out)
    }

    /// Like [`Self::segment`], reusing the buffers of `out`.
    ///
    /// Runs the allocation-free inference path ([`Self::classify_normalized_into`]) on the
    /// resized, normalised image, then finds the connected instances.
    pub fn segment_into(&mut self, img: &ImageRef<'_>, out: &mut Segmentation) -> Result<()> {
        self.pre.run(img)?;
        // Moved out for the call so that the plan can borrow the input (an empty
        // preprocessor holds an empty buffer: no allocation).
        let norm = self.pre.normalization();
        let pre = std::mem::replace(&mut self.pre, Preprocessor::new(0, 0, norm));
        let res = self.classify_normalized_into(pre.buffer(), (img.width, img.height), out);
        self.pre = pre;
        res?;
        let ignore = (self.kind == SegmenterKind::Pascal).then_some(0u8);
        out.instances = connected_instances(
            &out.classes,
            (img.width, img.height),
            self.cfg.connectivity,
            self.cfg.min_instance_area,
            ignore,
            &mut out.instance_map,
        );
        Ok(())
    }

    /// The normalised planar `3 × H × W` input of the last [`Self::segment_into`] call.
    pub fn last_input(&self) -> &[f32] {
        self.pre.buffer()
    }
}

/// Reads the ASPP head: pooling, two 1×1 branches, broadcast, concat, projection, classifier.
fn read_head(
    g: &mut GraphReader,
    wf: &WeightFile,
    feat: usize,
    pre: Vec<Conv>,
) -> Result<(AsppHead, usize)> {
    let pool = g.expect("AVERAGE_POOL_2D")?;
    g.check_input(&pool, feat)?;
    let mut branch = None;
    let mut pooled = None;
    for _ in 0..2 {
        let first = g.peek_inputs()?.first().copied().unwrap_or(usize::MAX);
        let src = g.resolve(first);
        let target = if src == g.resolve(pool.output) {
            pool.output
        } else {
            feat
        };
        let spec = g.conv("CONV_2D", target)?;
        let conv = (Conv::load(&spec, wf)?, spec.output);
        if target == feat {
            branch = Some(conv);
        } else {
            pooled = Some(conv);
        }
    }
    let (Some((branch, b_id)), Some((pooled, p_id))) = (branch, pooled) else {
        return Err(g.err("ASPP head needs one conv on the features and one on the pooled map"));
    };
    let bc = match g.next_kind()?.as_str() {
        "RESIZE_BILINEAR" => g.expect("RESIZE_BILINEAR")?,
        "TILE" => g.expect("TILE")?,
        other => {
            return Err(g.err(format!(
                "expected a broadcast of the pooled branch, found {other}"
            )))
        }
    };
    g.check_input(&bc, p_id)?;
    let cat = g.expect("CONCATENATION")?;
    let pooled_first = if g.check_inputs(&cat, &[bc.output, b_id]).is_ok() {
        true
    } else {
        g.check_inputs(&cat, &[b_id, bc.output])?;
        false
    };
    let spec = g.conv("CONV_2D", cat.output)?;
    let project = Conv::load(&spec, wf)?;
    let spec = g.conv("CONV_2D", spec.output)?;
    let classifier = Conv::load(&spec, wf)?;
    let head = AsppHead {
        pre,
        branch,
        pooled,
        pooled_first,
        project,
        classifier,
    };
    Ok((head, spec.output))
}
