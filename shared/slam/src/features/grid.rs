//! Features binned for window search (ORB-SLAM's `GetFeaturesInArea`): per pyramid level a
//! grid of cells, `cell_px × level scale` tall (the scale read from the keypoints' patch size,
//! like the level-scaled search windows, so a window spans about the same few rows at every
//! level) and [`COLUMN_BANDS`] times as wide. Cells are stored row-major, so the cells a window
//! covers in one row are one contiguous run of entries: a window search visits only the levels
//! it asks for and, per row, one run, tested [`LANES`] entries at a time without a branch per
//! entry (no binary search, no per-entry exit test: both cost a mispredicted branch per band
//! in the 7-Scenes local-map search, ~13 per query).

use super::Keypoint;

/// Patch diameter of a level-0 keypoint (`Keypoint::size = 31 × level scale`).
const PATCH_SIZE: f32 = 31.0;

/// Entries tested per step of the window search (one SSE2 register of `f32`).
const LANES: usize = 4;

/// Width of a cell in row heights.
const COLUMN_BANDS: f32 = 2.0;

/// The cells of one level.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct LevelCells {
    /// Index of the level's first cell (row 0, column 0).
    first: usize,
    /// Rows covering the area.
    rows: usize,
    /// Columns covering the area.
    cols: usize,
    /// Row height (px).
    band: f32,
    /// `1 / band`.
    inv_band: f32,
    /// `1 / (COLUMN_BANDS · band)`.
    inv_width: f32,
}

impl LevelCells {
    /// Row of level-0 ordinate `y` (positions outside the area go to the border rows).
    #[inline]
    fn row_of(&self, y: f32, y0: f32) -> usize {
        clamp_index((y - y0) * self.inv_band, self.rows)
    }

    /// Column of level-0 abscissa `x` (positions outside the area go to the border columns).
    #[inline]
    fn col_of(&self, x: f32, x0: f32) -> usize {
        clamp_index((x - x0) * self.inv_width, self.cols)
    }

    /// Cell of a keypoint of this level.
    #[inline]
    fn cell_of(&self, x: f32, y: f32, origin: (f32, f32)) -> usize {
        self.first + self.row_of(y, origin.1) * self.cols + self.col_of(x, origin.0)
    }
}

/// `⌊v⌋` clamped to `0..n`: a monotonic function of `v`, used for binning and searching alike,
/// which is all the search needs. The cast truncates, which is the floor for non-negative
/// values; negative values and NaN clamp to 0 (no `floorf` call: SSE2 has no rounding
/// instruction, and the call was 2 % of a frame's tracking time).
#[inline]
fn clamp_index(v: f32, n: usize) -> usize {
    // `if` rather than `f32::max` (one `maxss`, no NaN fix-up: NaN > 0 is false), and through
    // `i32` (one `cvttss2si`; a `usize` conversion needs two and a select): the same index,
    // values past `i32::MAX` saturate and clamp to `n - 1` as before.
    let v = if v > 0.0 { v } else { 0.0 };
    (v as i32 as usize).min(n - 1)
}

/// Widening of a window's bounds before they are mapped to rows and columns, so that every
/// entry passing the window test `|e − x| < r` (computed in `f32`) lies in a visited cell
/// however `x ± r` rounds: relative rounding errors are below 2⁻²⁴, this allows 2⁻²⁰.
#[inline]
fn bound_slack(v: f32, r: f32) -> f32 {
    (v.abs() + r) * (1.0 / 1_048_576.0)
}

/// Features of one frame binned by level, row and column (see the module doc). Rebuilt per
/// frame into the same buffers (a counting sort; no allocation once warmed up).
#[derive(Debug, Clone, Default)]
pub struct FeatureGrid {
    /// Left edge of the covered area (0 for the image; negative for undistorted bounds).
    x0: f32,
    /// Top edge of the covered area.
    y0: f32,
    width: f32,
    height: f32,
    cell: f32,
    /// Per binned level (largest keypoint level + 1 of them): its cells.
    levels: Vec<LevelCells>,
    /// `cell_start[c]..cell_start[c + 1]` indexes the entries of cell `c`.
    cell_start: Vec<u32>,
    /// Binned features in cell order, as columns, each followed by [`LANES`] NaN / zero pads so
    /// that a window test of `LANES` entries starting at any entry stays inside the vectors.
    xs: Vec<f32>,
    ys: Vec<f32>,
    indices: Vec<u32>,
    /// Scratch: cell of each keypoint, write cursor per cell.
    cell_of: Vec<u32>,
    fill: Vec<u32>,
}

impl FeatureGrid {
    /// An empty grid over a `width × height` image with row bands of `cell_px` px.
    pub fn new(width: usize, height: usize, cell_px: f32) -> Self {
        Self::with_bounds((0.0, 0.0), (width as f32, height as f32), cell_px)
    }

    /// An empty grid over the area `[min.0, max.0) × [min.1, max.1)` (e.g. the undistorted
    /// image bounds, which extend past the image for a barrel lens).
    pub fn with_bounds(min: (f32, f32), max: (f32, f32), cell_px: f32) -> Self {
        let cell = cell_px.max(1.0);
        let (width, height) = ((max.0 - min.0).max(1.0), (max.1 - min.1).max(1.0));
        Self {
            x0: min.0,
            y0: min.1,
            width,
            height,
            cell,
            levels: Vec::new(),
            cell_start: Vec::new(),
            xs: Vec::new(),
            ys: Vec::new(),
            indices: Vec::new(),
            cell_of: Vec::new(),
            fill: Vec::new(),
        }
    }

    /// Re-bins `keypoints` (positions outside the covered area go to the border cells).
    pub fn rebuild(&mut self, keypoints: &[Keypoint]) {
        let n_levels = keypoints
            .iter()
            .map(|k| k.level as usize + 1)
            .max()
            .unwrap_or(0);
        self.levels.clear();
        self.levels.resize(n_levels, LevelCells::default());
        for k in keypoints {
            let l = &mut self.levels[k.level as usize];
            let scale = k.size / PATCH_SIZE;
            if scale.is_finite() && scale > l.band {
                l.band = scale;
            }
        }
        let mut first = 0;
        for l in &mut self.levels {
            l.band = self.cell * l.band.max(1.0);
            l.inv_band = 1.0 / l.band;
            l.inv_width = 1.0 / (COLUMN_BANDS * l.band);
            l.rows = ((self.height * l.inv_band).ceil() as usize).max(1);
            l.cols = ((self.width * l.inv_width).ceil() as usize).max(1);
            l.first = first;
            first += l.rows * l.cols;
        }
        let n_cells = first;
        let origin = (self.x0, self.y0);
        self.cell_start.clear();
        self.cell_start.resize(n_cells + 1, 0);
        self.cell_of.clear();
        for k in keypoints {
            let c = self.levels[k.level as usize].cell_of(k.x, k.y, origin);
            self.cell_of.push(c as u32);
            self.cell_start[c + 1] += 1;
        }
        for c in 0..n_cells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        let n = keypoints.len();
        self.fill.clear();
        self.fill.extend_from_slice(&self.cell_start[..n_cells]);
        for v in [&mut self.xs, &mut self.ys] {
            v.clear();
            v.resize(n + LANES, f32::NAN);
        }
        self.indices.clear();
        self.indices.resize(n + LANES, 0);
        for (i, (k, &c)) in keypoints.iter().zip(&self.cell_of).enumerate() {
            let at = self.fill[c as usize] as usize;
            self.fill[c as usize] += 1;
            self.xs[at] = k.x;
            self.ys[at] = k.y;
            self.indices[at] = i as u32;
        }
    }

    /// Number of binned features.
    pub fn len(&self) -> usize {
        self.cell_of.len()
    }

    /// True when no feature is binned.
    pub fn is_empty(&self) -> bool {
        self.cell_of.is_empty()
    }

    /// Indices of the features with `|x − fx| < r`, `|y − fy| < r` (a square window, as
    /// ORB-SLAM) and level in `min_level..=max_level`, in ascending order, written to `out`.
    /// A window entirely outside the covered area finds nothing.
    pub fn features_in_area(
        &self,
        x: f32,
        y: f32,
        r: f32,
        min_level: u8,
        max_level: u8,
        out: &mut Vec<u32>,
    ) {
        out.clear();
        self.for_each_in_area(x, y, r, min_level, max_level, |i| out.push(i));
        out.sort_unstable();
    }

    /// Calls `f` with the index of every feature [`FeatureGrid::features_in_area`] finds, in no
    /// particular order (level, then row, then cell), without collecting them. Always inlined,
    /// so that `f` and the search compile with the caller's target features (POPCNT in
    /// [`super::match_by_projection`]).
    #[inline(always)]
    pub fn for_each_in_area(
        &self,
        x: f32,
        y: f32,
        r: f32,
        min_level: u8,
        max_level: u8,
        mut f: impl FnMut(u32),
    ) {
        if self.is_empty() || r.is_nan() || r <= 0.0 || !x.is_finite() || !y.is_finite() {
            return;
        }
        if x + r < self.x0
            || y + r < self.y0
            || x - r > self.x0 + self.width
            || y - r > self.y0 + self.height
        {
            return;
        }
        let (sx, sy) = (bound_slack(x, r), bound_slack(y, r));
        let (lo_x, hi_x) = (x - r - sx, x + r + sx);
        let (lo_y, hi_y) = (y - r - sy, y + r + sy);
        let last = (max_level as usize).min(self.levels.len().saturating_sub(1));
        for l in self.levels.get(min_level as usize..=last).unwrap_or(&[]) {
            let (r0, r1) = (l.row_of(lo_y, self.y0), l.row_of(hi_y, self.y0));
            let (c0, c1) = (l.col_of(lo_x, self.x0), l.col_of(hi_x, self.x0));
            for row in r0..=r1 {
                let base = l.first + row * l.cols;
                let (s, e) = (
                    self.cell_start[base + c0] as usize,
                    self.cell_start[base + c1 + 1] as usize,
                );
                // `LANES` entries per step, the exact window test on each (lanes past the
                // run's end masked off).
                let mut k = s;
                while k < e {
                    let mut m = window_mask(&self.xs, &self.ys, k, x, y, r) & tail_mask(e - k);
                    while m != 0 {
                        f(self.indices[k + m.trailing_zeros() as usize]);
                        m &= m - 1;
                    }
                    k += LANES;
                }
            }
        }
    }
}

/// Bits `0..n` set (at most [`LANES`] of them): the lanes of a step that are in the band.
#[inline]
fn tail_mask(n: usize) -> u32 {
    (1u32 << n.min(LANES)) - 1
}

/// Bit `l` set when entry `k + l` (`l < LANES`) passes `|x − px| < r` and `|y − py| < r`:
/// the same IEEE operations as the scalar test (subtract, clear the sign bit, compare), so the
/// same entries pass, NaN never. Needs `k + LANES <= xs.len(), ys.len()` (the pads).
#[inline]
fn window_mask(xs: &[f32], ys: &[f32], k: usize, x: f32, y: f32, r: f32) -> u32 {
    let (xs, ys) = (&xs[k..k + LANES], &ys[k..k + LANES]);
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        // SAFETY: SSE2 is part of the x86-64 baseline; both loads read the `LANES` floats of
        // the slices just bounds-checked.
        unsafe {
            let sign_off = _mm_castsi128_ps(_mm_set1_epi32(0x7fff_ffff));
            let rr = _mm_set1_ps(r);
            let dx = _mm_and_ps(
                _mm_sub_ps(_mm_loadu_ps(xs.as_ptr()), _mm_set1_ps(x)),
                sign_off,
            );
            let dy = _mm_and_ps(
                _mm_sub_ps(_mm_loadu_ps(ys.as_ptr()), _mm_set1_ps(y)),
                sign_off,
            );
            _mm_movemask_ps(_mm_and_ps(_mm_cmplt_ps(dx, rr), _mm_cmplt_ps(dy, rr))) as u32
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let mut m = 0;
        for l in 0..LANES {
            if (xs[l] - x).abs() < r && (ys[l] - y).abs() < r {
                m |= 1 << l;
            }
        }
        m
    }
}
