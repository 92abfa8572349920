//! Single-image depth metrics (Eigen et al.): AbsRel, SqRel, RMSE, RMSE log, δ thresholds,
//! computed per image and averaged, with median/mean scaling and the KITTI crops.

use serde::{Deserialize, Serialize};

/// How predictions are scaled to the ground truth before errors are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Scaling {
    /// Per image, `median(gt) / median(pred)` over valid pixels (monocular convention).
    #[default]
    Median,
    /// Per image, `mean(gt) / mean(pred)`.
    Mean,
    /// Metric predictions, no scaling.
    None,
}

/// Evaluation crop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Crop {
    /// Whole image.
    #[default]
    None,
    /// Garg et al. crop used by KITTI Eigen-split evaluations (rows 40.8–99.2 %, cols 3.6–96.4 %).
    Garg,
    /// Eigen et al. crop (rows 33.2–91.4 %, cols 3.6–96.4 %).
    Eigen,
}

impl Crop {
    /// The crop window `(row0, row1, col0, col1)` (half-open) for an image of `w`×`h`.
    pub fn window(self, w: usize, h: usize) -> (usize, usize, usize, usize) {
        let (hf, wf) = (h as f64, w as f64);
        match self {
            Crop::None => (0, h, 0, w),
            Crop::Garg => (
                (0.408_108_11 * hf) as usize,
                (0.991_891_89 * hf) as usize,
                (0.035_947_71 * wf) as usize,
                (0.964_052_29 * wf) as usize,
            ),
            Crop::Eigen => (
                (0.332_432_4 * hf) as usize,
                (0.913_513_51 * hf) as usize,
                (0.035_947_7 * wf) as usize,
                (0.964_052_29 * wf) as usize,
            ),
        }
    }
}

/// Options of the depth evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthOptions {
    /// Scaling of the prediction.
    pub scaling: Scaling,
    /// Ground truth at or below this depth (m) is ignored; predictions are clamped to it.
    pub min_depth: f64,
    /// Ground truth at or above this depth (m) is ignored; predictions are clamped to it.
    pub max_depth: f64,
    /// Evaluation crop.
    pub crop: Crop,
    /// Prediction PNG value per metre (default 5000 = [`sol_datasets::PRED_DEPTH_SCALE`]; the
    /// u16 range then ends at 13.1 m, so outdoor predictions need a smaller scale, e.g. 256).
    #[serde(default = "default_pred_scale")]
    pub pred_scale: f64,
}

fn default_pred_scale() -> f64 {
    sol_datasets::PRED_DEPTH_SCALE
}

impl Default for DepthOptions {
    fn default() -> Self {
        Self {
            scaling: Scaling::Median,
            min_depth: 0.1,
            max_depth: 10.0,
            crop: Crop::None,
            pred_scale: default_pred_scale(),
        }
    }
}

/// The seven standard depth metrics (for one image or averaged over images).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DepthMetrics {
    /// mean(|gt − pred| / gt).
    pub abs_rel: f64,
    /// mean((gt − pred)² / gt).
    pub sq_rel: f64,
    /// sqrt(mean((gt − pred)²)), metres.
    pub rmse: f64,
    /// sqrt(mean((ln gt − ln pred)²)).
    pub rmse_log: f64,
    /// Fraction with max(gt/pred, pred/gt) < 1.25.
    pub delta1: f64,
    /// … < 1.25².
    pub delta2: f64,
    /// … < 1.25³.
    pub delta3: f64,
}

impl DepthMetrics {
    fn add_scaled(&mut self, o: &DepthMetrics, w: f64) {
        self.abs_rel += w * o.abs_rel;
        self.sq_rel += w * o.sq_rel;
        self.rmse += w * o.rmse;
        self.rmse_log += w * o.rmse_log;
        self.delta1 += w * o.delta1;
        self.delta2 += w * o.delta2;
        self.delta3 += w * o.delta3;
    }
}

/// Per-image result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageDepthResult {
    /// Metrics of the image.
    pub metrics: DepthMetrics,
    /// Scale applied to the prediction.
    pub scale: f64,
    /// Pixels evaluated.
    pub valid_pixels: usize,
}

/// Per-image depth evaluation with reusable scratch buffers (no per-image allocation once warm).
#[derive(Debug, Default)]
pub struct DepthEvaluator {
    gt: Vec<f64>,
    pred: Vec<f64>,
    sel: Vec<f64>,
}

fn median(v: &mut [f64]) -> f64 {
    crate::stats::median_in_place(v)
}

impl DepthEvaluator {
    /// Evaluates one `w`×`h` prediction against ground truth (both metres, row-major, 0 or
    /// non-finite = invalid). Pixels count when `min_depth < gt < max_depth`, the prediction is
    /// positive and finite, and they lie in the crop. `None` when no pixel is valid or the sizes
    /// disagree.
    pub fn evaluate(
        &mut self,
        gt: &[f32],
        pred: &[f32],
        w: usize,
        h: usize,
        opts: &DepthOptions,
    ) -> Option<ImageDepthResult> {
        if gt.len() != w * h || pred.len() != w * h {
            return None;
        }
        self.gt.clear();
        self.pred.clear();
        let (r0, r1, c0, c1) = opts.crop.window(w, h);
        for r in r0..r1 {
            let row = r * w;
            for (&g, &p) in gt[row + c0..row + c1].iter().zip(&pred[row + c0..row + c1]) {
                let (g, p) = (g as f64, p as f64);
                if g > opts.min_depth && g < opts.max_depth && p.is_finite() && p > 0.0 {
                    self.gt.push(g);
                    self.pred.push(p);
                }
            }
        }
        let n = self.gt.len();
        if n == 0 {
            return None;
        }
        let scale = match opts.scaling {
            Scaling::None => 1.0,
            Scaling::Mean => self.gt.iter().sum::<f64>() / self.pred.iter().sum::<f64>(),
            Scaling::Median => {
                self.sel.clone_from(&self.gt);
                let mg = median(&mut self.sel);
                self.sel.clone_from(&self.pred);
                mg / median(&mut self.sel)
            }
        };
        let mut m = DepthMetrics::default();
        for (&g, &p) in self.gt.iter().zip(&self.pred) {
            let p = (p * scale).clamp(opts.min_depth, opts.max_depth);
            let d = g - p;
            m.abs_rel += d.abs() / g;
            m.sq_rel += d * d / g;
            m.rmse += d * d;
            let l = g.ln() - p.ln();
            m.rmse_log += l * l;
            let thresh = (g / p).max(p / g);
            m.delta1 += (thresh < 1.25) as u8 as f64;
            m.delta2 += (thresh < 1.25 * 1.25) as u8 as f64;
            m.delta3 += (thresh < 1.25 * 1.25 * 1.25) as u8 as f64;
        }
        let nf = n as f64;
        m.abs_rel /= nf;
        m.sq_rel /= nf;
        m.rmse = (m.rmse / nf).sqrt();
        m.rmse_log = (m.rmse_log / nf).sqrt();
        m.delta1 /= nf;
        m.delta2 /= nf;
        m.delta3 /= nf;
        Some(ImageDepthResult {
            metrics: m,
            scale,
            valid_pixels: n,
        })
    }
}

/// Running mean of per-image metrics.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DepthSummary {
    /// Metrics averaged over images.
    pub mean: DepthMetrics,
    /// Images evaluated.
    pub images: usize,
    /// Median of the per-image scales.
    pub scale_median: f64,
    /// Standard deviation of the per-image scales divided by their median.
    pub scale_rel_std: f64,
    #[serde(skip)]
    scales: Vec<f64>,
    #[serde(skip)]
    sum: DepthMetrics,
}

impl DepthSummary {
    /// Adds one image.
    pub fn add(&mut self, r: &ImageDepthResult) {
        self.sum.add_scaled(&r.metrics, 1.0);
        self.images += 1;
        self.scales.push(r.scale);
        let mut mean = DepthMetrics::default();
        mean.add_scaled(&self.sum, 1.0 / self.images as f64);
        self.mean = mean;
        let mut s = self.scales.clone();
        self.scale_median = median(&mut s);
        let mu = self.scales.iter().sum::<f64>() / self.scales.len() as f64;
        let var =
            self.scales.iter().map(|x| (x - mu) * (x - mu)).sum::<f64>() / self.scales.len() as f64;
        self.scale_rel_std = if self.scale_median != 0.0 {
            var.sqrt() / self.scale_median
        } else {
            0.0
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_and_scaled_predictions() {
        let (w, h) = (8, 6);
        let gt: Vec<f32> = (0..w * h).map(|i| 0.5 + 0.1 * i as f32).collect();
        let mut ev = DepthEvaluator::default();
        let r = ev
            .evaluate(&gt, &gt, w, h, &DepthOptions::default())
            .unwrap();
        assert!(r.metrics.abs_rel < 1e-12 && r.metrics.delta1 == 1.0);
        // A prediction off by a factor 3 is perfect after median scaling, not without.
        let pred: Vec<f32> = gt.iter().map(|g| g / 3.0).collect();
        let r = ev
            .evaluate(&gt, &pred, w, h, &DepthOptions::default())
            .unwrap();
        assert!(
            (r.scale - 3.0).abs() < 1e-5 && r.metrics.abs_rel < 1e-6,
            "{r:?}"
        );
        let none = DepthOptions {
            scaling: Scaling::None,
            ..Default::default()
        };
        let r = ev.evaluate(&gt, &pred, w, h, &none).unwrap();
        assert!((r.metrics.abs_rel - 2.0 / 3.0).abs() < 1e-5, "{r:?}");
        assert_eq!(r.metrics.delta3, 0.0); // ratio 3 > 1.25³
    }

    #[test]
    fn hand_computed_metrics_and_masks() {
        // gt: 1, 2, 4 and an invalid 0 and an out-of-range 20; pred: 1, 2.5, 2, 7, 5.
        let gt = [1.0f32, 2.0, 4.0, 0.0, 20.0, 2.0];
        let pred = [1.0f32, 2.5, 2.0, 7.0, 5.0, f32::NAN];
        let opts = DepthOptions {
            scaling: Scaling::None,
            ..Default::default()
        };
        let r = DepthEvaluator::default()
            .evaluate(&gt, &pred, 3, 2, &opts)
            .unwrap();
        assert_eq!(r.valid_pixels, 3);
        let m = r.metrics;
        assert!((m.abs_rel - (0.0 + 0.25 + 0.5) / 3.0).abs() < 1e-12);
        assert!((m.sq_rel - (0.0 + 0.125 + 1.0) / 3.0).abs() < 1e-12);
        assert!((m.rmse - ((0.25 + 4.0) / 3.0f64).sqrt()).abs() < 1e-12);
        let l = (2.0f64 / 2.5).ln().powi(2) + 2.0f64.ln().powi(2);
        assert!((m.rmse_log - (l / 3.0).sqrt()).abs() < 1e-12);
        // Ratios 1, 1.25 (not < 1.25) and 2.
        assert!((m.delta1 - 1.0 / 3.0).abs() < 1e-12);
        assert!((m.delta2 - 2.0 / 3.0).abs() < 1e-12);
        assert!((m.delta3 - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn garg_crop_window() {
        assert_eq!(Crop::Garg.window(1242, 375), (153, 371, 44, 1197));
        assert_eq!(Crop::None.window(10, 5), (0, 5, 0, 10));
    }
}
