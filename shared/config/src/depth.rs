//! `[depth]` section of the run configuration: the depth network (R-DepthNet), its refiners,
//! the segmenter and the inference service's publishing schedule.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Settings of the `[depth]` section; `Default` holds the documented defaults.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DepthConfig {
    /// Folder holding the model folders; default: `<run.shared_dir>/models` (empty = default).
    pub models_dir: Option<PathBuf>,
    /// Depth model folder inside `models_dir`.
    pub model: String,
    /// Worker threads of the inference networks' kernel pool (depth and segmenter); counted in
    /// the CPU budget (`[budget]`). The learner's copy uses `budget.learner_threads`.
    pub threads: usize,
    /// Low-rank refiners of R-DepthNet.
    pub refiner: RefinerConfig,
    /// Semantic segmenter used by SDD / DCE.
    pub segmenter: SegmenterConfig,
    /// Also publish segmentation labels on `depth/labels` for every keyframe the SLAM
    /// announces, for recorders and viewers (no sol service reads them). Off by default:
    /// it segments every keyframe (about 0.2 s of CPU each on this 2-core machine), where
    /// learning alone segments only the pairs the learner takes.
    pub labels_on_keyframes: bool,
    /// Also publish labels for every k-th processed frame (0 = never).
    pub labels_every: u32,
    /// Realtime mode: frames the SLAM requests (`slam/depth_requests`: keyframe candidates,
    /// initialisation) are always served first; a frame nobody asked for is inferred only
    /// when no request waits and at least this many frames came since the last inferred one
    /// (0 = requested frames only). With `--save-depth` or `slam.depth_on_demand = false`
    /// every frame the service can take is inferred (evaluation, or the SLAM's newest-depth
    /// rule), whatever this says. Lockstep infers every frame.
    pub spare_every_frames: u32,
}

impl Default for DepthConfig {
    fn default() -> Self {
        Self {
            models_dir: None,
            model: "fastdepth-nyu-224".into(),
            threads: 1,
            refiner: RefinerConfig::default(),
            segmenter: SegmenterConfig::default(),
            labels_on_keyframes: false,
            labels_every: 0,
            spare_every_frames: 6,
        }
    }
}

/// Refiner (LoRA) settings: `h = W0 x + (alpha / rank) · B (A x)`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RefinerConfig {
    /// Insert refiners at all (false = the frozen pre-trained network only).
    pub enabled: bool,
    /// Rank r of every low-rank refiner (paper: 2…128, best 8).
    pub rank: usize,
    /// LoRA scale numerator α (the update is scaled by α / r).
    pub alpha: f64,
    /// Seed of the Gaussian initialisation of the A matrices.
    pub seed: u64,
    /// Gain g of the depthwise layers' per-channel scale-and-shift refiners: they apply
    /// `s = 1 + g·(s̃ − 1)`, `t = g·t̃` of their trained values `s̃`, `t̃`. Under Adam each trained
    /// value moves by about the learning rate per step, so g is this refiner's step size (as
    /// α / r is the LoRA's). Not a paper constant (the paper has LoRA everywhere; the per-channel
    /// affine on depthwise layers is this implementation's choice). Default 1 (the plain affine).
    pub scale_shift_gain: f64,
}

impl Default for RefinerConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            rank: 8,
            alpha: 8.0,
            seed: 0,
            scale_shift_gain: 1.0,
        }
    }
}

/// Which pre-trained segmenter to use.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SegmenterKind {
    /// DeepLabV3 MobileNetV2, Pascal VOC (21 classes; objects, indoor).
    Pascal,
    /// DeepLab MobileNet-EdgeTPU, Cityscapes (19 classes; driving).
    Cityscapes,
}

/// Smallest segmenter input width or height: at output stride 16 the features are then 5 wide.
pub const MIN_SEGMENTER_SIDE: u32 = 65;
/// Largest segmenter input width or height (twice the networks' own; buffers grow with it).
pub const MAX_SEGMENTER_SIDE: u32 = 1025;

/// Segmenter and instance-extraction settings.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SegmenterConfig {
    /// Which network.
    pub kind: SegmenterKind,
    /// Pixel connectivity of object instances (4 or 8).
    pub connectivity: u8,
    /// Instances smaller than this many pixels (at image resolution) are dropped.
    pub min_instance_area: usize,
    /// Network input `[width, height]` in pixels (both DeepLabs were made for 513 × 513). The
    /// layers are fully convolutional and the ASPP pools globally, so any size works; the cost
    /// is about proportional to its area (the image is resized to it and the labels are
    /// upsampled back to the image). Sizes of the form 16k + 1 keep the align-corners grid of
    /// the output stride (257, 321, 385, 449, 513).
    ///
    /// Default 385 × 385, chosen by measurement (`seg_resolution`, learner-paced runs; no
    /// ground truth was used to pick it, only to check it): 0.59× the CPU of 513 per keyframe
    /// (7-Scenes, Pascal, 1 thread) with 95.6 % of the pixels labelled as at 513 (KITTI-07
    /// grey: 0.63×, 95.5 %); learner-paced `config/ablation/7scenes-full.toml --max-frames
    /// 300`: AbsRel 0.1651 vs 0.1662 at 513, ATE Sim(3) 2.61 vs 3.17 cm;
    /// `config/kitti07-learner-paced.toml`: ATE Sim(3) 0.298 vs 0.309 m. Sizes below 385 agree
    /// on fewer pixels (321: 91.9 %) and were not run through the learner.
    pub input_size: [u32; 2],
}

impl Default for SegmenterConfig {
    fn default() -> Self {
        Self {
            kind: SegmenterKind::Pascal,
            connectivity: 8,
            min_instance_area: 200,
            input_size: [385, 385],
        }
    }
}

impl SegmenterKind {
    /// Model folder name under the models directory.
    pub fn model_dir(self) -> &'static str {
        match self {
            Self::Pascal => "deeplabv3-mnv2-pascal-513",
            Self::Cityscapes => "deeplab-edgetpu-cityscapes-513",
        }
    }
}

impl DepthConfig {
    /// The models folder: `models_dir` if set, else `<shared_dir>/models`.
    pub fn models_dir(&self, shared_dir: &Path) -> PathBuf {
        self.models_dir
            .clone()
            .unwrap_or_else(|| shared_dir.join("models"))
    }

    /// Checks value ranges; `origin` names the file in errors.
    pub fn validate(&self, origin: &Path) -> Result<(), crate::ConfigError> {
        use crate::invalid;
        if self.model.is_empty() {
            return Err(invalid(
                origin,
                "depth.model",
                "\"\"",
                "must name a model folder",
            ));
        }
        if !(1..=64).contains(&self.threads) {
            return Err(invalid(
                origin,
                "depth.threads",
                self.threads,
                "must be in 1..=64",
            ));
        }
        let r = &self.refiner;
        if !(1..=512).contains(&r.rank) {
            return Err(invalid(
                origin,
                "depth.refiner.rank",
                r.rank,
                "must be in 1..=512 (paper: 2..128)",
            ));
        }
        if !(r.alpha.is_finite() && r.alpha > 0.0) {
            return Err(invalid(
                origin,
                "depth.refiner.alpha",
                r.alpha,
                "must be positive",
            ));
        }
        if !(r.scale_shift_gain.is_finite() && r.scale_shift_gain > 0.0) {
            return Err(invalid(
                origin,
                "depth.refiner.scale_shift_gain",
                r.scale_shift_gain,
                "must be positive",
            ));
        }
        let s = &self.segmenter;
        if s.connectivity != 4 && s.connectivity != 8 {
            return Err(invalid(
                origin,
                "depth.segmenter.connectivity",
                s.connectivity,
                "must be 4 or 8",
            ));
        }
        if !s
            .input_size
            .iter()
            .all(|v| (MIN_SEGMENTER_SIDE..=MAX_SEGMENTER_SIDE).contains(v))
        {
            return Err(invalid(
                origin,
                "depth.segmenter.input_size",
                format!("{:?}", s.input_size),
                &format!(
                    "width and height must be {MIN_SEGMENTER_SIDE}..={MAX_SEGMENTER_SIDE} (513 x 513 is the networks' own)"
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_depth_section_and_rejects_bad_rank() {
        let cfg = crate::SolConfig::from_toml_str(
            "[depth.refiner]\nrank = 16\n[depth.segmenter]\nkind = \"cityscapes\"\n",
            Path::new("d.toml"),
        )
        .unwrap();
        assert_eq!(cfg.depth.refiner.rank, 16);
        assert_eq!(cfg.depth.segmenter.kind, SegmenterKind::Cityscapes);
        let err =
            crate::SolConfig::from_toml_str("[depth.refiner]\nrank = 0\n", Path::new("d.toml"))
                .unwrap_err()
                .to_string();
        assert!(err.contains("depth.refiner.rank"), "{err}");
    }

    #[test]
    fn segmenter_input_size_is_in_range() {
        let parse = |size: &str| {
            crate::SolConfig::from_toml_str(
                &format!("[depth.segmenter]\n{size}\n"),
                Path::new("d.toml"),
            )
        };
        assert_eq!(parse("").unwrap().depth.segmenter.input_size, [385, 385]);
        assert_eq!(
            parse("input_size = [513, 385]")
                .unwrap()
                .depth
                .segmenter
                .input_size,
            [513, 385]
        );
        for bad in ["[1, 385]", "[385, 64]", "[513, 1026]"] {
            let err = parse(&format!("input_size = {bad}"))
                .unwrap_err()
                .to_string();
            assert!(err.contains("depth.segmenter.input_size"), "{err}");
            assert!(err.contains("d.toml"), "{err}");
        }
    }
}
