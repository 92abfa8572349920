//! Grid- and class-wise densification of sparse depth (paper §III-C, Fig. "SDD").
//!
//! The image is cut into `grid`×`grid` cells. In each cell, every semantic class present takes
//! the mean depth of that class's sparse points inside the cell; when the cell holds none of
//! them, the class takes the mean depth of the `k_nearest` same-class sparse points of the whole
//! image, found with one kiddo KD-tree per class, queried at the centroid of the class's pixels
//! in the cell. A class without any sparse point in the image stays invalid.
//!
//! A sparse point belongs to the pixel `(round(u), round(v))` and to that pixel's class.

use super::triangulate::SparsePoint;
use crate::error::{check_len, AdaptError, Result};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use std::num::NonZero;

const CLASSES: usize = 256;

/// Parameters of the densification.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DensifyParams {
    /// Cells per image side (paper: d = 20).
    pub grid: u32,
    /// Neighbours averaged for cells without same-class points (paper: 5).
    pub k_nearest: u32,
    /// A class never densified (e.g. "unlabelled"); its pixels stay invalid.
    pub ignore_class: Option<u8>,
}

impl Default for DensifyParams {
    fn default() -> Self {
        Self {
            grid: 20,
            k_nearest: 5,
            ignore_class: None,
        }
    }
}

/// What one densification did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DensifyStats {
    /// Sparse points used (inside the image, finite positive depth, not ignored).
    pub points_used: usize,
    /// (cell, class) pairs filled from points inside the cell.
    pub filled_direct: usize,
    /// (cell, class) pairs filled from the k nearest same-class points.
    pub filled_knn: usize,
    /// (cell, class) pairs left invalid (class without any sparse point).
    pub unfilled: usize,
    /// Valid output pixels.
    pub valid_pixels: usize,
}

/// Reusable state of the densification: per-class point lists and per-cell accumulators,
/// kept between frames so a call allocates only the KD-trees.
#[derive(Debug)]
pub struct Densifier {
    params: DensifyParams,
    class_xy: Vec<Vec<[f32; 2]>>,
    class_depth: Vec<Vec<f32>>,
    cell_sum: Vec<f64>,
    cell_count: Vec<u32>,
    col_cell: Vec<u32>,
    row_cell: Vec<u32>,
    class_px: Vec<[f64; 3]>,
    class_val: Vec<f32>,
    touched: Vec<u8>,
}

impl Densifier {
    /// Validates the parameters and allocates the scratch space.
    pub fn new(params: DensifyParams) -> Result<Self> {
        if params.grid == 0 || params.grid > 4096 {
            return Err(AdaptError::InvalidParam {
                name: "grid",
                value: params.grid.to_string(),
                reason: "must be in 1..=4096",
            });
        }
        if params.k_nearest == 0 {
            return Err(AdaptError::InvalidParam {
                name: "k_nearest",
                value: "0".into(),
                reason: "must be positive",
            });
        }
        let cells = (params.grid * params.grid) as usize;
        Ok(Self {
            params,
            class_xy: vec![Vec::new(); CLASSES],
            class_depth: vec![Vec::new(); CLASSES],
            cell_sum: vec![0.0; cells * CLASSES],
            cell_count: vec![0; cells * CLASSES],
            col_cell: Vec::new(),
            row_cell: Vec::new(),
            class_px: vec![[0.0; 3]; CLASSES],
            class_val: vec![f32::NAN; CLASSES],
            touched: Vec::with_capacity(CLASSES),
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &DensifyParams {
        &self.params
    }

    /// Densifies `points` over the `width`×`height` class image `labels` into `dense`
    /// (depth, 0 where invalid) and `valid` (1/0), both row-major and caller-owned.
    pub fn densify(
        &mut self,
        width: u32,
        height: u32,
        labels: &[u8],
        points: &[SparsePoint],
        dense: &mut [f32],
        valid: &mut [u8],
    ) -> Result<DensifyStats> {
        check_len("labels", labels.len(), width, height, 1)?;
        check_len("dense", dense.len(), width, height, 1)?;
        check_len("valid", valid.len(), width, height, 1)?;
        let g = self.params.grid;
        fill_cell_lut(&mut self.col_cell, width, g);
        fill_cell_lut(&mut self.row_cell, height, g);
        let mut stats = DensifyStats {
            points_used: self.bin_points(width, height, labels, points),
            ..Default::default()
        };
        let trees = self.build_trees()?;
        let w = width as usize;
        for cy in 0..g {
            let (y0, y1) = span(cy, height, g);
            for cx in 0..g {
                let (x0, x1) = span(cx, width, g);
                let cell = (cy * g + cx) as usize;
                self.gather_classes(labels, w, (x0, x1), (y0, y1));
                self.resolve_classes(cell, &trees, &mut stats);
                for y in y0..y1 {
                    for x in x0..x1 {
                        let i = y * w + x;
                        let d = self.class_val[labels[i] as usize];
                        let ok = d.is_finite() && d > 0.0;
                        dense[i] = if ok { d } else { 0.0 };
                        valid[i] = ok as u8;
                        stats.valid_pixels += ok as usize;
                    }
                }
                for &c in &self.touched {
                    self.class_px[c as usize] = [0.0; 3];
                    self.class_val[c as usize] = f32::NAN;
                }
            }
        }
        Ok(stats)
    }

    /// Sorts the points into per-class lists and per-(cell, class) sums; returns how many.
    fn bin_points(&mut self, width: u32, height: u32, labels: &[u8], pts: &[SparsePoint]) -> usize {
        for v in &mut self.class_xy {
            v.clear();
        }
        for v in &mut self.class_depth {
            v.clear();
        }
        self.cell_sum.fill(0.0);
        self.cell_count.fill(0);
        let g = self.params.grid as usize;
        let mut used = 0;
        for p in pts {
            let (px, py) = (p.u.round(), p.v.round());
            let inside = px >= 0.0 && py >= 0.0 && px < width as f32 && py < height as f32;
            if !(inside && p.depth.is_finite() && p.depth > 0.0) {
                continue;
            }
            let (px, py) = (px as usize, py as usize);
            let class = labels[py * width as usize + px];
            if Some(class) == self.params.ignore_class {
                continue;
            }
            let cell = self.row_cell[py] as usize * g + self.col_cell[px] as usize;
            let k = cell * CLASSES + class as usize;
            self.cell_sum[k] += p.depth as f64;
            self.cell_count[k] += 1;
            self.class_xy[class as usize].push([p.u, p.v]);
            self.class_depth[class as usize].push(p.depth);
            used += 1;
        }
        used
    }

    /// One KD-tree per class that has sparse points.
    fn build_trees(&self) -> Result<Vec<Option<ImmutableKdTree<f32, 2>>>> {
        self.class_xy
            .iter()
            .enumerate()
            .map(|(c, xy)| {
                if xy.is_empty() {
                    return Ok(None);
                }
                ImmutableKdTree::new_from_slice(xy)
                    .map(Some)
                    .map_err(|e| AdaptError::KdTree {
                        class: c as u8,
                        points: xy.len(),
                        message: e.to_string(),
                    })
            })
            .collect()
    }

    /// Lists the classes present in the cell and their pixel centroids.
    fn gather_classes(&mut self, labels: &[u8], w: usize, xs: (usize, usize), ys: (usize, usize)) {
        self.touched.clear();
        for y in ys.0..ys.1 {
            for x in xs.0..xs.1 {
                let c = labels[y * w + x];
                let acc = &mut self.class_px[c as usize];
                if acc[2] == 0.0 {
                    self.touched.push(c);
                }
                acc[0] += x as f64;
                acc[1] += y as f64;
                acc[2] += 1.0;
            }
        }
    }

    /// Gives each class present in the cell its depth (direct mean, k-NN mean, or none).
    fn resolve_classes(
        &mut self,
        cell: usize,
        trees: &[Option<ImmutableKdTree<f32, 2>>],
        stats: &mut DensifyStats,
    ) {
        for &c in &self.touched {
            let ci = c as usize;
            if Some(c) == self.params.ignore_class {
                continue;
            }
            let k = cell * CLASSES + ci;
            if self.cell_count[k] > 0 {
                self.class_val[ci] = (self.cell_sum[k] / self.cell_count[k] as f64) as f32;
                stats.filled_direct += 1;
                continue;
            }
            let Some(tree) = &trees[ci] else {
                stats.unfilled += 1;
                continue;
            };
            let [sx, sy, n] = self.class_px[ci];
            let q = [(sx / n) as f32, (sy / n) as f32];
            let kn = (self.params.k_nearest as usize).min(self.class_depth[ci].len());
            let Some(kn) = NonZero::new(kn) else {
                stats.unfilled += 1;
                continue;
            };
            let hits = tree
                .query(&q)
                .nearest_n::<SquaredEuclidean<f32>>(kn)
                .execute();
            let depths = &self.class_depth[ci];
            let sum: f64 = hits.iter().map(|h| depths[h.item as usize] as f64).sum();
            self.class_val[ci] = (sum / hits.len().max(1) as f64) as f32;
            stats.filled_knn += 1;
        }
    }
}

/// Pixel range `[start, end)` of cell `i` of `g` along an axis of `n` pixels.
fn span(i: u32, n: u32, g: u32) -> (usize, usize) {
    let a = (i as u64 * n as u64 / g as u64) as usize;
    let b = ((i as u64 + 1) * n as u64 / g as u64) as usize;
    (a, b)
}

/// `lut[x]` = the cell of pixel `x`, consistent with [`span`].
fn fill_cell_lut(lut: &mut Vec<u32>, n: u32, g: u32) {
    lut.clear();
    lut.resize(n as usize, 0);
    for i in 0..g {
        let (a, b) = span(i, n, g);
        lut[a..b].fill(i);
    }
}

/// The "with SDM" ablation: writes the sparse points themselves (nearest pixel) into `dense`
/// and `valid`, everything else invalid; several points on one pixel are averaged.
pub fn rasterise_sparse(
    width: u32,
    height: u32,
    points: &[SparsePoint],
    dense: &mut [f32],
    valid: &mut [u8],
) -> Result<usize> {
    check_len("dense", dense.len(), width, height, 1)?;
    check_len("valid", valid.len(), width, height, 1)?;
    dense.fill(0.0);
    valid.fill(0);
    for p in points {
        let (px, py) = (p.u.round(), p.v.round());
        let inside = px >= 0.0 && py >= 0.0 && px < width as f32 && py < height as f32;
        if inside && p.depth.is_finite() && p.depth > 0.0 {
            let i = py as usize * width as usize + px as usize;
            let n = valid[i] as f32;
            dense[i] = (dense[i] * n + p.depth) / (n + 1.0);
            valid[i] = valid[i].saturating_add(1);
        }
    }
    let mut count = 0;
    for v in valid.iter_mut() {
        if *v > 0 {
            *v = 1;
            count += 1;
        }
    }
    Ok(count)
}

#[cfg(test)]
mod tests;
