//! The ORB extractor: pyramid → FAST → mask → quad-tree → orientation → steered BRIEF.

use super::level::{LevelInputs, LevelTask, LevelWork};
use super::orient::{self, HALF_PATCH};
use super::pattern::{self, SteeredPattern};
use super::pyramid::Pyramid;
use super::{blur, Descriptor, FeatureError, GrayImageView, OrbParams};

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
    levels: Vec<LevelWork>,
    /// Workers for `params.threads > 1` (levels run in parallel); `None`: the caller's thread.
    pool: Option<rayon::ThreadPool>,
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
        super::params::check(&params)?;
        let l = params.n_levels;
        let scale: Vec<f32> = (0..l)
            .map(|i| (params.scale_factor as f64).powi(i as i32) as f32)
            .collect();
        let sigma2: Vec<f32> = scale.iter().map(|s| s * s).collect();
        let inv_sigma2 = sigma2.iter().map(|s| 1.0 / s).collect();
        let pool = if params.threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(params.threads)
                .thread_name(|i| format!("sol-orb-{i}"))
                .build()
                .map_err(|e| FeatureError::ThreadPool {
                    threads: params.threads,
                    reason: e.to_string(),
                })?;
            Some(pool)
        } else {
            None
        };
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
            levels: (0..l).map(|_| LevelWork::default()).collect(),
            pool,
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
        let Some(steered) = self.steered.as_ref() else {
            return Ok(());
        };
        let inputs = LevelInputs {
            params: &self.params,
            steered,
            kernel: &self.kernel,
            umax: &self.umax,
            stride: self.pyramid.stride(),
            mask,
            w0: w,
            h0: h,
        };
        let pyramid = &self.pyramid;
        let (scale, quota) = (&self.scale, &self.per_level);
        let task = |l: usize| LevelTask {
            level: l,
            geom: pyramid.geom(l),
            quota: quota[l],
            scale: scale[l],
        };
        match &self.pool {
            None => {
                for (l, work) in self.levels.iter_mut().enumerate() {
                    work.run(&inputs, task(l), pyramid.image(l));
                }
            }
            // Level 0 is spawned first: the pool's other thread steals from the front of the
            // queue, so the largest level starts at once while this one works from the back.
            Some(pool) => pool.scope(|s| {
                for (l, work) in self.levels.iter_mut().enumerate() {
                    let (inputs, task) = (&inputs, task(l));
                    s.spawn(move |_| work.run(inputs, task, pyramid.image(l)));
                }
            }),
        }
        for work in &self.levels {
            out.keypoints.extend_from_slice(&work.out.keypoints);
            out.descriptors.extend_from_slice(&work.out.descriptors);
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
        Ok(())
    }
}
