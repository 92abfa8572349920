//! Turning one keyframe event into a training sample: SDD (triangulate + densify) and DCE.
//!
//! Everything happens at the network's input resolution: the caller resizes the images,
//! depth and label maps and gives the camera resized with [`PinholeCamera::resized`];
//! match pixels are given in that resolution too.

use crate::dce::{Dce, DceInput, DceMaps, DceParams};
use crate::error::{check_len, Result};
use crate::sdd::{
    rasterise_sparse, triangulate, Densifier, DensifyParams, PixelMatch, SparsePoint,
    TriangulationParams, TriangulationStats,
};
use nalgebra::Isometry3;
use sol_geometry::camera::PinholeCamera;

/// A prepared keyframe pair, stored in the adapter's buffer (CPU, network resolution).
#[derive(Debug, Clone)]
pub struct Sample {
    /// Keyframe (target) sequence number.
    pub seq_t: u64,
    /// Neighbour (source) sequence number.
    pub seq_s: u64,
    /// Target RGB in [0, 1], planar 3×H×W.
    pub image_t: Vec<f32>,
    /// Source RGB in [0, 1], planar 3×H×W.
    pub image_s: Vec<f32>,
    /// `[R | t]` row-major, target camera → source camera, SLAM units.
    pub pose_s_from_t: [f64; 12],
    /// SDD depth (dense or sparse), SLAM units, 0 = invalid, H×W.
    pub dense: Vec<f32>,
    /// DCE consistency mask M, H×W in {0, 1} as f32.
    pub mask: Vec<f32>,
    /// Median ratio SLAM depth / network depth at the sparse points (fallback scale).
    pub scale_hint: f64,
    /// Triangulation counts (for logs).
    pub triangulation: TriangulationStats,
    /// The triangulated points themselves (pixel index, SLAM-unit depth), before
    /// densification: the regression guard scores a depth map against them
    /// ([`sparse_rel_error`]).
    pub sparse: Vec<SparseDepth>,
}

/// One triangulated point of a sample: where it is and how deep (SLAM units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SparseDepth {
    /// Row-major pixel index at the network resolution.
    pub index: u32,
    /// Depth along the keyframe's optical axis, SLAM units.
    pub depth: f32,
}

/// Raw inputs of one pair (borrowed from the caller's buffers).
#[derive(Debug, Clone, Copy)]
pub struct PairInputs<'a> {
    /// Keyframe sequence number.
    pub seq_t: u64,
    /// Neighbour sequence number.
    pub seq_s: u64,
    /// Camera at the network resolution.
    pub camera: &'a PinholeCamera,
    /// Target RGB8, interleaved H×W×3.
    pub rgb_t: &'a [u8],
    /// Source RGB8, interleaved H×W×3.
    pub rgb_s: &'a [u8],
    /// Network depth of the target at inference time (network units), H×W.
    pub depth_t: &'a [f32],
    /// Network depth of the source at inference time, H×W.
    pub depth_s: &'a [f32],
    /// Semantic classes of the target (for SDD), H×W; `None` = one class.
    pub classes_t: Option<&'a [u8]>,
    /// Instance ids of the target (for DCE), H×W, 0 = none; `None` = no instances.
    pub instances_t: Option<&'a [u8]>,
    /// Instance ids of the source, H×W.
    pub instances_s: Option<&'a [u8]>,
    /// Matched pixels, network resolution.
    pub matches: &'a [PixelMatch],
    /// Relative pose: maps source-camera points into the target (keyframe) camera.
    pub t_t_from_s: &'a Isometry3<f64>,
}

/// Which SDD/DCE variant to build (the ablation switches of the config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleOptions {
    /// Triangulation thresholds.
    pub triangulation: TriangulationParams,
    /// Densification parameters.
    pub densify: DensifyParams,
    /// DCE thresholds and mask switches.
    pub dce: DceParams,
    /// False = "w/o DCE": M = 1 wherever the pixel projects into the source.
    pub use_dce: bool,
    /// True = "with SDM": supervise with the raw sparse points instead of the densified map.
    pub sparse_only: bool,
}

impl Default for SampleOptions {
    fn default() -> Self {
        Self {
            triangulation: TriangulationParams::default(),
            densify: DensifyParams::default(),
            dce: DceParams::default(),
            use_dce: true,
            sparse_only: false,
        }
    }
}

/// Builds [`Sample`]s, reusing its scratch buffers across calls.
#[derive(Debug)]
pub struct SampleBuilder {
    options: SampleOptions,
    densifier: Densifier,
    dce: Dce,
    maps: DceMaps,
    points: Vec<SparsePoint>,
    valid: Vec<u8>,
    zeros: Vec<u8>,
    scaled_t: Vec<f32>,
    scaled_s: Vec<f32>,
}

impl SampleBuilder {
    /// A builder for the given variant.
    pub fn new(options: SampleOptions) -> Result<Self> {
        Ok(Self {
            options,
            densifier: Densifier::new(options.densify)?,
            dce: Dce::new(options.dce),
            maps: DceMaps::default(),
            points: Vec::new(),
            valid: Vec::new(),
            zeros: Vec::new(),
            scaled_t: Vec::new(),
            scaled_s: Vec::new(),
        })
    }

    /// The last DCE maps (valid until the next build), e.g. to publish M to the SLAM.
    pub fn dce_maps(&self) -> &DceMaps {
        &self.maps
    }

    /// Runs SDD and DCE on one pair.
    pub fn build(&mut self, inp: &PairInputs<'_>) -> Result<Sample> {
        let (w, h) = (inp.camera.width, inp.camera.height);
        let n = w as usize * h as usize;
        check_len("rgb_t", inp.rgb_t.len(), w, h, 3)?;
        check_len("rgb_s", inp.rgb_s.len(), w, h, 3)?;
        check_len("depth_t", inp.depth_t.len(), w, h, 1)?;
        check_len("depth_s", inp.depth_s.len(), w, h, 1)?;
        self.zeros.resize(n, 0);
        let tri = triangulate(
            inp.camera,
            inp.t_t_from_s,
            inp.matches,
            &self.options.triangulation,
            &mut self.points,
        );
        let scale = sparse_scale(&self.points, inp.depth_t, w as usize, h as usize);
        let mut dense = vec![0f32; n];
        self.valid.resize(n, 0);
        if self.options.sparse_only {
            rasterise_sparse(w, h, &self.points, &mut dense, &mut self.valid)?;
        } else {
            let classes = inp.classes_t.unwrap_or(&self.zeros);
            self.densifier
                .densify(w, h, classes, &self.points, &mut dense, &mut self.valid)?;
        }
        // DCE on the inference depths brought to SLAM units.
        let s = scale.unwrap_or(1.0) as f32;
        self.scaled_t.clear();
        self.scaled_t.extend(inp.depth_t.iter().map(|d| d * s));
        self.scaled_s.clear();
        self.scaled_s.extend(inp.depth_s.iter().map(|d| d * s));
        let t_s_from_t = inp.t_t_from_s.inverse();
        let dce_in = DceInput {
            camera: inp.camera,
            depth_t: &self.scaled_t,
            depth_s: &self.scaled_s,
            instances_t: inp.instances_t.unwrap_or(&self.zeros),
            instances_s: inp.instances_s.unwrap_or(&self.zeros),
            t_s_from_t: &t_s_from_t,
        };
        self.dce.compute(&dce_in, &mut self.maps)?;
        let m = if self.options.use_dce {
            &self.maps.mask
        } else {
            &self.maps.valid
        };
        let mask = m.iter().map(|&v| v as f32).collect();
        let pose = sol_geometry::isometry_to_3x4(&t_s_from_t);
        Ok(Sample {
            seq_t: inp.seq_t,
            seq_s: inp.seq_s,
            image_t: planar01(inp.rgb_t, n),
            image_s: planar01(inp.rgb_s, n),
            pose_s_from_t: pose,
            dense,
            mask,
            scale_hint: scale.unwrap_or(1.0),
            triangulation: tri,
            sparse: sparse_depths(&self.points, w as usize, h as usize),
        })
    }
}

/// Interleaved RGB8 → planar f32 in [0, 1].
fn planar01(rgb: &[u8], n: usize) -> Vec<f32> {
    let mut out = vec![0f32; 3 * n];
    for i in 0..n {
        for c in 0..3 {
            out[c * n + i] = rgb[3 * i + c] as f32 / 255.0;
        }
    }
    out
}

/// The points inside the image as (pixel index, depth), nearest pixel.
fn sparse_depths(points: &[SparsePoint], w: usize, h: usize) -> Vec<SparseDepth> {
    points
        .iter()
        .filter_map(|p| {
            let (x, y) = (p.u.round(), p.v.round());
            let inside = x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h;
            (inside && p.depth.is_finite() && p.depth > 0.0).then(|| SparseDepth {
                index: (y as usize * w + x as usize) as u32,
                depth: p.depth,
            })
        })
        .collect()
}

/// Scale-invariant relative error of a depth map at triangulated points: the map is brought
/// to the points' scale by the median ratio `s = median(z / d)`, then `mean |s·d − z| / z`.
/// This is the median-scaled AbsRel of depth evaluation with the SLAM's triangulated points
/// in place of ground truth: it needs no ground truth and, unlike the photometric loss, it
/// does not reward a map for being right only where the image is flat. `None` with fewer
/// than `min_points` usable points (a non-finite or non-positive prediction is unusable).
/// `ratios` is scratch space.
pub fn sparse_rel_error(
    depth: &[f32],
    points: &[SparseDepth],
    min_points: usize,
    ratios: &mut Vec<f64>,
) -> Option<f64> {
    ratios.clear();
    ratios.extend(points.iter().filter_map(|p| {
        let d = *depth.get(p.index as usize)?;
        (d.is_finite() && d > 0.0).then(|| p.depth as f64 / d as f64)
    }));
    let n = ratios.len();
    if n < min_points.max(1) {
        return None;
    }
    // The mean below does not depend on the order select_nth leaves behind.
    let (_, s, _) = ratios.select_nth_unstable_by(n / 2, f64::total_cmp);
    let s = *s;
    // |s·d − z| / z = |s / r − 1| with r = z / d.
    Some(ratios.iter().map(|r| (s / r - 1.0).abs()).sum::<f64>() / n as f64)
}

/// Median of SLAM depth / network depth at the sparse points (`None` without points).
pub fn sparse_scale(points: &[SparsePoint], depth: &[f32], w: usize, h: usize) -> Option<f64> {
    let mut r: Vec<f64> = points
        .iter()
        .filter_map(|p| {
            let (x, y) = (p.u.round(), p.v.round());
            if x < 0.0 || y < 0.0 || x as usize >= w || y as usize >= h {
                return None;
            }
            let d = depth[y as usize * w + x as usize];
            (d.is_finite() && d > 0.0).then(|| p.depth as f64 / d as f64)
        })
        .collect();
    if r.is_empty() {
        return None;
    }
    let mid = r.len() / 2;
    let (_, m, _) = r.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}

impl From<&sol_config::adapt::AdaptConfig> for SampleOptions {
    fn from(c: &sol_config::adapt::AdaptConfig) -> Self {
        let ab = &c.ablation;
        Self {
            triangulation: TriangulationParams {
                min_parallax_deg: c.sdd.min_parallax_deg,
                min_depth: c.sdd.min_depth,
                max_reproj_px: c.sdd.max_reproj_px,
                max_depth_ratio: c.sdd.max_depth_ratio,
            },
            densify: DensifyParams {
                grid: c.sdd.grid,
                k_nearest: c.sdd.k_nearest,
                ignore_class: None,
            },
            dce: DceParams {
                iou_threshold: c.dce.iou_threshold,
                gc_lowest_fraction: c.dce.gc_lowest_fraction,
                use_msc: ab.msc,
                use_mgc: ab.mgc,
            },
            use_dce: ab.dce,
            sparse_only: ab.sparse_only,
        }
    }
}
