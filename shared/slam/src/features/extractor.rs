//! The ORB extractor: pyramid → FAST → mask → quad-tree → orientation → steered BRIEF.

use super::distribute::Distributor;
use super::fast::{self, Corner, FAST_EDGE};
use super::orient::{self, HALF_PATCH};
use super::pattern::{self, SteeredPattern};
use super::pyramid::{LevelGeom, Pyramid};
use super::{blur, Descriptor, FeatureError, GrayImageView, OrbParams};

/// Side of the patch a descriptor describes at level 0 (px); `size = PATCH_SIZE · scale`.
const PATCH_SIZE: f32 = 31.0;

/// One ORB keypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    /// Column in level-0 pixels.
    pub x: f32,
    /// Row in level-0 pixels.
    pub y: f32,
    /// Pyramid level it was detected on.
    pub level: u8,
    /// Orientation in degrees, `[0, 360)`, image axes (x right, y down).
    pub angle: f32,
    /// FAST score (largest passing threshold).
    pub response: f32,
    /// Diameter of the described patch in level-0 pixels (31 × level scale).
    pub size: f32,
}

/// Keypoints and their descriptors, index-aligned. Reuse one per frame slot: extraction
/// clears and refills it without giving back capacity.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Features {
    /// Keypoints, grouped by level (level 0 first).
    pub keypoints: Vec<Keypoint>,
    /// `descriptors[i]` describes `keypoints[i]`.
    pub descriptors: Vec<Descriptor>,
}

impl Features {
    /// Number of features.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// True when there are no features.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// Removes every feature, keeping the capacity.
    pub fn clear(&mut self) {
        self.keypoints.clear();
        self.descriptors.clear();
    }
}

/// ORB feature extractor owning all its working buffers (see the module docs).
#[derive(Debug)]
pub struct OrbExtractor {
    params: OrbParams,
    pairs: Vec<[i8; 4]>,
    steered: Option<SteeredPattern>,
    kernel: [u16; 7],
    umax: [i32; HALF_PATCH + 1],
    scale: Vec<f32>,
    sigma2: Vec<f32>,
    inv_sigma2: Vec<f32>,
    per_level: Vec<usize>,
    pyramid: Pyramid,
    scores: Vec<u8>,
    candidates: Vec<Corner>,
    corners: Vec<Corner>,
    cell_counts: Vec<u32>,
    distributor: Distributor,
    picks: Vec<u32>,
}

/// ORB-SLAM's per-level feature quota: a geometric series of ratio `1/scale`, the last level
/// taking the remainder.
fn level_quota(n: usize, scale: f32, levels: usize) -> Vec<usize> {
    let f = 1.0 / scale as f64;
    let mut desired = n as f64 * (1.0 - f) / (1.0 - f.powi(levels as i32));
    let mut out = Vec::with_capacity(levels);
    let mut sum = 0usize;
    for _ in 0..levels.saturating_sub(1) {
        let q = (desired.round() as usize).min(n - sum);
        out.push(q);
        sum += q;
        desired *= f;
    }
    out.push(n - sum);
    out
}

impl OrbExtractor {
    /// Validates `params` and prepares the pattern and tables; buffers are sized on the first
    /// frame (and again only if the image size changes).
    pub fn new(params: OrbParams) -> Result<Self, FeatureError> {
        params.validate()?;
        let l = params.n_levels;
        let scale: Vec<f32> = (0..l)
            .map(|i| (params.scale_factor as f64).powi(i as i32) as f32)
            .collect();
        let sigma2: Vec<f32> = scale.iter().map(|s| s * s).collect();
        let inv_sigma2 = sigma2.iter().map(|s| 1.0 / s).collect();
        Ok(Self {
            pairs: pattern::generate(params.pattern_seed),
            steered: None,
            kernel: blur::kernel(params.blur_sigma),
            umax: orient::disc_half_widths(),
            per_level: level_quota(params.n_features, params.scale_factor, l),
            scale,
            sigma2,
            inv_sigma2,
            pyramid: Pyramid::default(),
            scores: Vec::new(),
            candidates: Vec::new(),
            corners: Vec::new(),
            cell_counts: Vec::new(),
            distributor: Distributor::default(),
            picks: Vec::new(),
            params,
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &OrbParams {
        &self.params
    }

    /// Scale of each level relative to level 0 (`scale_factor^l`).
    pub fn scale_factors(&self) -> &[f32] {
        &self.scale
    }

    /// Squared scale per level: the variance (px²) of a level-`l` measurement, as in ORB-SLAM.
    pub fn level_sigma2(&self) -> &[f32] {
        &self.sigma2
    }

    /// Inverse of [`OrbExtractor::level_sigma2`]: the information weight of a level-`l`
    /// reprojection residual.
    pub fn inv_level_sigma2(&self) -> &[f32] {
        &self.inv_sigma2
    }

    /// Features wanted per level (sums to `n_features`).
    pub fn features_per_level(&self) -> &[usize] {
        &self.per_level
    }

    /// Extracts up to `n_features` ORB features from `image` into `out` (cleared first).
    /// `mask`, if given, has one byte per pixel (row-major, `width` per row); features whose
    /// level-0 position falls on a non-zero byte are dropped before the per-level selection.
    pub fn extract(
        &mut self,
        image: &GrayImageView<'_>,
        mask: Option<&[u8]>,
        out: &mut Features,
    ) -> Result<(), FeatureError> {
        let (w, h) = (image.width(), image.height());
        if let Some(m) = mask {
            if m.len() != w * h {
                return Err(FeatureError::MaskSize {
                    width: w,
                    height: h,
                    expected: w * h,
                    len: m.len(),
                });
            }
        }
        self.prepare(w, h)?;
        out.clear();
        self.pyramid.build(image);
        for l in 0..self.pyramid.n_levels() {
            self.detect_level(l, mask, w, h);
            let g = self.pyramid.geom(l);
            let e = FAST_EDGE as f32;
            let bounds = [
                e,
                e,
                (g.width - FAST_EDGE) as f32,
                (g.height - FAST_EDGE) as f32,
            ];
            self.distributor
                .run(&self.corners, bounds, self.per_level[l], &mut self.picks);
            if !self.picks.is_empty() {
                self.pyramid.blur_level(l, &self.kernel);
                self.describe_level(l, out);
            }
        }
        Ok(())
    }

    /// Sizes the buffers for a `w × h` input (no-op when unchanged).
    fn prepare(&mut self, w: usize, h: usize) -> Result<(), FeatureError> {
        let p = &self.params;
        self.pyramid.ensure(w, h, p.n_levels, p.scale_factor)?;
        let stride = self.pyramid.stride();
        if self.steered.as_ref().map(|s| s.stride()) != Some(stride) {
            self.steered = Some(SteeredPattern::new(&self.pairs, p.steer_bins, stride));
        }
        let n = self.pyramid.image(0).len();
        if self.scores.len() != n {
            self.scores = vec![0u8; n];
        }
        Ok(())
    }

    /// FAST with the cell fallback, non-maximum suppression and the mask, for level `l`;
    /// result in `self.corners` (first-pass corners in raster order, then the fallback cells'
    /// corners cell by cell: deterministic, which is all the tie-breaks downstream need).
    fn detect_level(&mut self, l: usize, mask: Option<&[u8]>, w0: usize, h0: usize) {
        let p = &self.params;
        let g = self.pyramid.geom(l);
        let stride = self.pyramid.stride();
        let img = self.pyramid.image(l);
        let (xs, ys) = (
            (FAST_EDGE, g.width - FAST_EDGE),
            (FAST_EDGE, g.height - FAST_EDGE),
        );
        self.candidates.clear();
        let t = p.fast_threshold;
        fast::detect(
            img,
            stride,
            g.origin,
            xs,
            ys,
            t,
            &mut self.scores,
            &mut self.candidates,
        );
        // Cells with too few corners: search again with the lower threshold.
        let cell = p.fast_cell_size;
        let (dw, dh) = (xs.1 - xs.0, ys.1 - ys.0);
        let (nc, nr) = ((dw / cell).max(1), (dh / cell).max(1));
        let (cw, ch) = (dw.div_ceil(nc), dh.div_ceil(nr));
        self.cell_counts.clear();
        self.cell_counts.resize(nc * nr, 0);
        for c in &self.candidates {
            let (i, j) = ((c.x as usize - xs.0) / cw, (c.y as usize - ys.0) / ch);
            self.cell_counts[j * nc + i] += 1;
        }
        let tmin = p.fast_min_threshold;
        for j in 0..nr {
            for i in 0..nc {
                if (self.cell_counts[j * nc + i] as usize) < p.fast_min_cell_corners {
                    let cx = (xs.0 + i * cw, (xs.0 + (i + 1) * cw).min(xs.1));
                    let cy = (ys.0 + j * ch, (ys.0 + (j + 1) * ch).min(ys.1));
                    fast::detect(
                        img,
                        stride,
                        g.origin,
                        cx,
                        cy,
                        tmin,
                        &mut self.scores,
                        &mut self.candidates,
                    );
                }
            }
        }
        self.suppress(g, mask, w0, h0);
    }

    /// 3×3 non-maximum suppression on the score map (ties go to the first in raster order) and
    /// the mask test; clears the score map afterwards.
    fn suppress(&mut self, g: LevelGeom, mask: Option<&[u8]>, w0: usize, h0: usize) {
        let stride = self.pyramid.stride();
        let s = &self.scores;
        self.corners.clear();
        for c in &self.candidates {
            let i = g.origin + c.y as usize * stride + c.x as usize;
            let v = c.score;
            let before = s[i - 1]
                .max(s[i - stride - 1])
                .max(s[i - stride])
                .max(s[i - stride + 1]);
            let after = s[i + 1]
                .max(s[i + stride - 1])
                .max(s[i + stride])
                .max(s[i + stride + 1]);
            if v <= before || v < after {
                continue;
            }
            if let Some(m) = mask {
                let (x, y) = g.to_level0(c.x as f32, c.y as f32);
                let xi = (x.round().max(0.0) as usize).min(w0 - 1);
                let yi = (y.round().max(0.0) as usize).min(h0 - 1);
                if m[yi * w0 + xi] != 0 {
                    continue;
                }
            }
            self.corners.push(*c);
        }
        for c in &self.candidates {
            self.scores[g.origin + c.y as usize * stride + c.x as usize] = 0;
        }
    }

    /// Orientation and descriptor of every picked corner of level `l`, appended to `out`.
    fn describe_level(&mut self, l: usize, out: &mut Features) {
        let Some(steered) = self.steered.as_ref() else {
            return;
        };
        let g = self.pyramid.geom(l);
        let stride = self.pyramid.stride();
        let (img, blurred) = (self.pyramid.image(l), self.pyramid.blurred(l));
        let scale = self.scale[l];
        for &k in &self.picks {
            let c = self.corners[k as usize];
            let idx = g.origin + c.y as usize * stride + c.x as usize;
            let angle = orient::ic_angle(img, idx, stride, &self.umax);
            let d = steered.describe(blurred, idx, steered.bin(angle));
            let (x, y) = g.to_level0(c.x as f32, c.y as f32);
            out.keypoints.push(Keypoint {
                x,
                y,
                level: l as u8,
                angle,
                response: c.score as f32,
                size: PATCH_SIZE * scale,
            });
            out.descriptors.push(d);
        }
    }
}
