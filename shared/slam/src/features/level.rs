//! Per-level work of the ORB extractor: FAST with the cell fallback, non-maximum suppression
//! and the mask, the quad-tree selection, smoothing, orientation and steered BRIEF.
//!
//! Each level owns its buffers ([`LevelWork`]) and reads only shared, immutable inputs
//! ([`LevelInputs`]), so the levels of one frame can run on different threads; the extractor
//! concatenates their outputs in level order, which makes the result independent of the number
//! of threads.

use super::distribute::Distributor;
use super::fast::{self, Corner, FAST_EDGE};
use super::orient::{self, HALF_PATCH};
use super::pattern::SteeredPattern;
use super::pyramid::{self, LevelGeom};
use super::{Features, Keypoint, OrbParams};

/// Side of the patch a descriptor describes at level 0 (px); `size = PATCH_SIZE · scale`.
const PATCH_SIZE: f32 = 31.0;

/// What every level of one frame reads: parameters, tables and the level-0 mask.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LevelInputs<'a> {
    /// Extraction parameters.
    pub params: &'a OrbParams,
    /// The pre-rotated BRIEF pattern for the pyramid's stride.
    pub steered: &'a SteeredPattern,
    /// The 7×7 smoothing kernel (separable taps).
    pub kernel: &'a [u16; 7],
    /// Half widths of the orientation disc.
    pub umax: &'a [i32; HALF_PATCH + 1],
    /// Row stride shared by every level buffer.
    pub stride: usize,
    /// Optional level-0 mask (non-zero = drop), `w0 × h0`.
    pub mask: Option<&'a [u8]>,
    /// Level-0 width.
    pub w0: usize,
    /// Level-0 height.
    pub h0: usize,
}

/// One level's task: where it is, how many features it may keep, its scale.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LevelTask {
    /// Level index.
    pub level: usize,
    /// Geometry of the level.
    pub geom: LevelGeom,
    /// Features wanted from this level.
    pub quota: usize,
    /// Scale of the level relative to level 0.
    pub scale: f32,
}

/// Buffers of one pyramid level, reused frame after frame (sized on first use).
#[derive(Debug, Default)]
pub(crate) struct LevelWork {
    scores: Vec<u8>,
    candidates: Vec<Corner>,
    corners: Vec<Corner>,
    cell_counts: Vec<u32>,
    distributor: Distributor,
    picks: Vec<u32>,
    blur_tmp: Vec<u8>,
    blurred: Vec<u8>,
    /// This level's features (level-0 coordinates), valid after [`LevelWork::run`].
    pub out: Features,
}

impl LevelWork {
    /// Detects, selects and describes the features of level `task` of the image `img` (the
    /// level's bordered buffer) into `self.out`.
    pub fn run(&mut self, inputs: &LevelInputs<'_>, task: LevelTask, img: &[u8]) {
        self.out.clear();
        // At most `quota` features: reserved once, so a level whose count varies from frame
        // to frame never reallocates.
        self.out.keypoints.reserve(task.quota);
        self.out.descriptors.reserve(task.quota);
        if self.scores.len() != img.len() {
            self.scores = vec![0u8; img.len()];
            self.blur_tmp = vec![0u8; img.len()];
            self.blurred = vec![0u8; img.len()];
            // Room for a corner candidate every 8 pixels (textured frames reach a few per
            // hundred), so the corner lists of a level do not grow frame after frame.
            self.candidates = Vec::with_capacity(img.len() / 8);
            self.corners = Vec::with_capacity(img.len() / 8);
            self.distributor.reserve(img.len() / 8, task.quota);
            self.picks = Vec::with_capacity(task.quota);
        }
        self.detect(inputs, task.geom, img);
        let g = task.geom;
        let e = FAST_EDGE as f32;
        let bounds = [
            e,
            e,
            (g.width - FAST_EDGE) as f32,
            (g.height - FAST_EDGE) as f32,
        ];
        self.distributor
            .run(&self.corners, bounds, task.quota, &mut self.picks);
        if self.picks.is_empty() {
            return;
        }
        pyramid::blur_level(
            img,
            &mut self.blur_tmp,
            &mut self.blurred,
            inputs.stride,
            g,
            inputs.kernel,
        );
        self.describe(inputs, task, img);
    }

    /// FAST with the cell fallback, non-maximum suppression and the mask; result in
    /// `self.corners` (first-pass corners in raster order, then the fallback cells' corners
    /// cell by cell: deterministic, which is all the tie-breaks downstream need).
    fn detect(&mut self, inputs: &LevelInputs<'_>, g: LevelGeom, img: &[u8]) {
        let p = inputs.params;
        let stride = inputs.stride;
        let (xs, ys) = (
            (FAST_EDGE, g.width - FAST_EDGE),
            (FAST_EDGE, g.height - FAST_EDGE),
        );
        self.candidates.clear();
        // `suppress` left every score entry zero.
        fast::detect_unscored(
            img,
            stride,
            g.origin,
            xs,
            ys,
            p.fast_threshold,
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
                        p.fast_min_threshold,
                        &mut self.scores,
                        &mut self.candidates,
                    );
                }
            }
        }
        self.suppress(inputs, g);
    }

    /// 3×3 non-maximum suppression on the score map (ties go to the first in raster order) and
    /// the mask test; clears the score map afterwards.
    fn suppress(&mut self, inputs: &LevelInputs<'_>, g: LevelGeom) {
        let stride = inputs.stride;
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
            if let Some(m) = inputs.mask {
                let (x, y) = g.to_level0(c.x as f32, c.y as f32);
                let xi = (x.round().max(0.0) as usize).min(inputs.w0 - 1);
                let yi = (y.round().max(0.0) as usize).min(inputs.h0 - 1);
                if m[yi * inputs.w0 + xi] != 0 {
                    continue;
                }
            }
            self.corners.push(*c);
        }
        for c in &self.candidates {
            self.scores[g.origin + c.y as usize * stride + c.x as usize] = 0;
        }
    }

    /// Orientation and descriptor of every picked corner, appended to `self.out`.
    fn describe(&mut self, inputs: &LevelInputs<'_>, task: LevelTask, img: &[u8]) {
        let g = task.geom;
        let stride = inputs.stride;
        let steered = inputs.steered;
        for &k in &self.picks {
            let c = self.corners[k as usize];
            let idx = g.origin + c.y as usize * stride + c.x as usize;
            let angle = orient::ic_angle(img, idx, stride, inputs.umax);
            let d = steered.describe(&self.blurred, idx, steered.bin(angle));
            let (x, y) = g.to_level0(c.x as f32, c.y as f32);
            self.out.keypoints.push(Keypoint {
                x,
                y,
                level: task.level as u8,
                angle,
                response: c.score as f32,
                size: PATCH_SIZE * task.scale,
            });
            self.out.descriptors.push(d);
        }
    }
}
