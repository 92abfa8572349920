//! Dynamic consistency enhancement (DCE, paper §III-D).
//!
//! Frame `t` is the target (the keyframe whose depth is supervised), frame `t−1` the source
//! (its neighbour). Every pixel of `t` is lifted with `D_t`, moved with `T_{t−1←t}` and
//! projected into `t−1`, giving the projected depth `D_t^{t−1}` and the pixel `p'`.
//!
//! * `W_s = 1 − |D'_{t−1} − D_t^{t−1}| / (D'_{t−1} + D_t^{t−1})`, with `D'_{t−1}` the bilinear
//!   interpolation of `D_{t−1}` at `p'` (SC-Depth's self-discovered mask). Pixels whose
//!   projection leaves the image or lands behind the camera are *invalid*: `W_s = 0`, all masks 0.
//! * `M_sc`: each object instance `s_{t,i}` is projected into `t−1` (the set of distinct pixels
//!   `p'` its pixels reach); it is consistent iff its IoU with the best-matching instance of
//!   `t−1` is ≥ τ_s. Pixels of consistent instances and pixels outside any instance
//!   (instance id 0) get `M_sc = 1`; pixels of inconsistent (moving) instances get 0.
//! * `M_gc`: 1 except on the valid pixels whose `W_s` lies in the lowest `gc_lowest_fraction`
//!   (20 %; exactly ⌊0.2·n_valid⌋ pixels, ties broken in scan order) — SC-DepthV3's "potential dynamic regions" are the masked-out ones.
//! * `M = M_sc · M_gc`: 1 = consistent, used by `L_g` and `L_d`; 0 = potentially dynamic.
//!   The SLAM drops features where `M = 0`.

use crate::error::{check_len, Result};
use nalgebra::{Isometry3, Point3};
use sol_geometry::camera::PinholeCamera;

/// Thresholds and ablation switches of DCE.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DceParams {
    /// τ_s: minimum IoU of a consistent instance (paper: 0.85).
    pub iou_threshold: f64,
    /// Fraction of valid pixels with the lowest W_s masked by M_gc (paper: 0.2).
    pub gc_lowest_fraction: f64,
    /// False = "w/o M_sc": M_sc = 1 on every valid pixel.
    pub use_msc: bool,
    /// False = "w/o M_gc": M_gc = 1 on every valid pixel.
    pub use_mgc: bool,
}

impl Default for DceParams {
    fn default() -> Self {
        Self {
            iou_threshold: 0.85,
            gc_lowest_fraction: 0.2,
            use_msc: true,
            use_mgc: true,
        }
    }
}

/// Per-pixel outputs of DCE over the target frame; owned by the caller and reused.
#[derive(Debug, Clone, Default)]
pub struct DceMaps {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// 1 where the pixel projects into the source frame in front of the camera.
    pub valid: Vec<u8>,
    /// Self-discovered weight W_s in [0, 1] (0 where invalid).
    pub weight: Vec<f32>,
    /// Projected depth D_t^{t−1} (0 where invalid).
    pub projected_depth: Vec<f32>,
    /// Semantic consistency mask M_sc.
    pub m_sc: Vec<u8>,
    /// Geometric consistency mask M_gc.
    pub m_gc: Vec<u8>,
    /// Final mask M = M_sc·M_gc.
    pub mask: Vec<u8>,
}

impl DceMaps {
    /// Maps for a `width`×`height` target image.
    pub fn new(width: u32, height: u32) -> Self {
        let mut m = Self::default();
        m.resize(width, height);
        m
    }

    /// Resizes the buffers (no allocation when the size is unchanged).
    pub fn resize(&mut self, width: u32, height: u32) {
        let n = width as usize * height as usize;
        self.width = width;
        self.height = height;
        self.valid.resize(n, 0);
        self.weight.resize(n, 0.0);
        self.projected_depth.resize(n, 0.0);
        self.m_sc.resize(n, 0);
        self.m_gc.resize(n, 0);
        self.mask.resize(n, 0);
    }
}

/// The consistency verdict of one instance of the target frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstanceScore {
    /// Instance id in the target frame.
    pub id: u8,
    /// Best-matching instance id of the source frame (0 if none overlaps).
    pub best_match: u8,
    /// IoU with that instance.
    pub iou: f64,
    /// `iou ≥ τ_s`.
    pub consistent: bool,
}

/// The inputs of one DCE evaluation (target `t`, source `t−1`).
#[derive(Debug, Clone, Copy)]
pub struct DceInput<'a> {
    /// Intrinsics of both frames (same camera), sized to the depth maps.
    pub camera: &'a PinholeCamera,
    /// Depth of the target frame, D_t (0 = invalid).
    pub depth_t: &'a [f32],
    /// Depth of the source frame, D_{t−1} (0 = invalid).
    pub depth_s: &'a [f32],
    /// Instance ids of the target frame (0 = no object).
    pub instances_t: &'a [u8],
    /// Instance ids of the source frame (0 = no object).
    pub instances_s: &'a [u8],
    /// T_{t−1←t}: maps target-camera points into the source camera.
    pub t_s_from_t: &'a Isometry3<f64>,
}

/// DCE with its reusable scratch space.
#[derive(Debug, Default)]
pub struct Dce {
    params: DceParams,
    /// Source pixel each target pixel lands on (`u32::MAX` = invalid).
    landing: Vec<u32>,
    stamp: Vec<u32>,
    generation: u32,
    sorted: Vec<f32>,
    scores: Vec<InstanceScore>,
}

impl Dce {
    /// A DCE evaluator with the given thresholds.
    pub fn new(params: DceParams) -> Self {
        Self {
            params,
            ..Default::default()
        }
    }

    /// The parameters in use.
    pub fn params(&self) -> &DceParams {
        &self.params
    }

    /// Computes W_s, M_sc, M_gc and M into `out` (resized to the camera size) and returns the
    /// per-instance verdicts (valid until the next call).
    pub fn compute(&mut self, input: &DceInput<'_>, out: &mut DceMaps) -> Result<&[InstanceScore]> {
        let (w, h) = (input.camera.width, input.camera.height);
        check_len("depth_t", input.depth_t.len(), w, h, 1)?;
        check_len("depth_s", input.depth_s.len(), w, h, 1)?;
        check_len("instances_t", input.instances_t.len(), w, h, 1)?;
        check_len("instances_s", input.instances_s.len(), w, h, 1)?;
        out.resize(w, h);
        self.project(input, out);
        self.semantic_mask(input, out);
        self.geometric_mask(out);
        for i in 0..out.mask.len() {
            out.mask[i] = out.m_sc[i] & out.m_gc[i];
        }
        Ok(&self.scores)
    }

    /// Fills `landing`, `valid`, `projected_depth` and `weight`.
    fn project(&mut self, input: &DceInput<'_>, out: &mut DceMaps) {
        let cam = input.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        self.landing.clear();
        self.landing.resize(w * h, u32::MAX);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let d = input.depth_t[i];
                out.valid[i] = 0;
                out.weight[i] = 0.0;
                out.projected_depth[i] = 0.0;
                if !(d.is_finite() && d > 0.0) {
                    continue;
                }
                let p = input.t_s_from_t * cam.unproject(x as f64, y as f64, d as f64);
                let Some(q) = cam.project(&Point3::from(p.coords)) else {
                    continue;
                };
                let Some(ds) = bilinear(input.depth_s, w, h, q.x, q.y) else {
                    continue;
                };
                let (qx, qy) = (q.x.round() as usize, q.y.round() as usize);
                if qx >= w || qy >= h {
                    continue;
                }
                let dp = p.z as f32;
                out.valid[i] = 1;
                out.projected_depth[i] = dp;
                out.weight[i] = 1.0 - (ds - dp).abs() / (ds + dp);
                self.landing[i] = (qy * w + qx) as u32;
            }
        }
    }

    /// Per-instance IoU of the projected target instance with the best source instance.
    fn semantic_mask(&mut self, input: &DceInput<'_>, out: &mut DceMaps) {
        let n = self.landing.len();
        self.stamp.resize(n, 0);
        self.scores.clear();
        let mut present = [0u32; 256];
        for &id in input.instances_t {
            present[id as usize] += 1;
        }
        let mut area_s = [0u64; 256];
        for &id in input.instances_s {
            area_s[id as usize] += 1;
        }
        let mut consistent = [true; 256];
        for id in 1..256usize {
            if present[id] == 0 {
                continue;
            }
            self.next_generation();
            let (mut proj_area, mut inter) = (0u64, [0u64; 256]);
            for i in 0..n {
                let l = self.landing[i];
                if input.instances_t[i] as usize != id || l == u32::MAX {
                    continue;
                }
                let l = l as usize;
                if self.stamp[l] != self.generation {
                    self.stamp[l] = self.generation;
                    proj_area += 1;
                    inter[input.instances_s[l] as usize] += 1;
                }
            }
            let (mut best, mut best_iou) = (0u8, 0.0);
            for j in 1..256usize {
                let union = proj_area + area_s[j] - inter[j];
                if inter[j] > 0 && union > 0 {
                    let iou = inter[j] as f64 / union as f64;
                    if iou > best_iou {
                        (best, best_iou) = (j as u8, iou);
                    }
                }
            }
            let ok = best_iou >= self.params.iou_threshold;
            consistent[id] = ok;
            self.scores.push(InstanceScore {
                id: id as u8,
                best_match: best,
                iou: best_iou,
                consistent: ok,
            });
        }
        for i in 0..n {
            let keep = !self.params.use_msc || consistent[input.instances_t[i] as usize];
            out.m_sc[i] = out.valid[i] & keep as u8;
        }
    }

    fn next_generation(&mut self) {
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.stamp.fill(0);
            self.generation = 1;
        }
    }

    /// Masks the valid pixels with the lowest `gc_lowest_fraction` of W_s.
    fn geometric_mask(&mut self, out: &mut DceMaps) {
        self.sorted.clear();
        for (i, &v) in out.valid.iter().enumerate() {
            if v == 1 {
                self.sorted.push(out.weight[i]);
            }
        }
        let k = (self.params.gc_lowest_fraction * self.sorted.len() as f64).floor() as usize;
        let threshold = if self.params.use_mgc && k > 0 {
            let (_, t, _) = self.sorted.select_nth_unstable_by(k - 1, f32::total_cmp);
            Some(*t)
        } else {
            None
        };
        // Exactly k pixels: all below the k-th value, then ties in scan order.
        let below = threshold.map_or(0, |t| {
            out.valid
                .iter()
                .zip(&out.weight)
                .filter(|(&v, &w)| v == 1 && w < t)
                .count()
        });
        let mut ties_left = k.saturating_sub(below);
        for i in 0..out.valid.len() {
            let low = threshold.is_some_and(|t| {
                let w = out.weight[i];
                if out.valid[i] == 0 || w > t {
                    false
                } else if w < t {
                    true
                } else if ties_left > 0 {
                    ties_left -= 1;
                    true
                } else {
                    false
                }
            });
            out.m_gc[i] = out.valid[i] & (!low) as u8;
        }
    }
}

/// Bilinear sample of a depth map at (x, y); `None` outside or when a used corner is invalid.
fn bilinear(d: &[f32], w: usize, h: usize, x: f64, y: f64) -> Option<f32> {
    if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let c = [
        d[y0 * w + x0],
        d[y0 * w + x1],
        d[y1 * w + x0],
        d[y1 * w + x1],
    ];
    if c.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return None;
    }
    let top = c[0] * (1.0 - fx) + c[1] * fx;
    let bottom = c[2] * (1.0 - fx) + c[3] * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

#[cfg(test)]
mod tests;
