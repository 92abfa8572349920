//! Features binned for window search (ORB-SLAM's `GetFeaturesInArea`): one bucket per pyramid
//! level and row band, each bucket sorted by column, so a window search visits only the levels
//! it asks for and, per row band, the contiguous run of features inside the window's columns
//! instead of every cell of the window, most of them empty. Bands are `cell_px × level scale`
//! tall (the scale read from the keypoints' patch size), like the level-scaled search windows,
//! so a window spans about the same few bands at every level.

use super::Keypoint;

/// Patch diameter of a level-0 keypoint (`Keypoint::size = 31 × level scale`).
const PATCH_SIZE: f32 = 31.0;

/// Buckets at most this long are scanned from their start instead of binary-searched.
const LINEAR_SCAN: usize = 8;

/// Slack (px) of the column search; the exact window test runs on every visited entry,
/// so the result does not depend on how `x − r` and `x + r` round.
const SEARCH_SLACK: f32 = 1.0;

/// One binned feature: its level-0 position and index.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Entry {
    x: f32,
    y: f32,
    index: u32,
}

/// The row bands of one level.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct LevelBands {
    /// Bucket index of band 0.
    first: usize,
    /// Number of bands covering the area.
    rows: usize,
    /// Band height (px).
    band: f32,
}

impl LevelBands {
    /// Band of level-0 row `y` (positions outside the area go to the border bands).
    #[inline]
    fn row_of(&self, y: f32, y0: f32) -> usize {
        (((y - y0) / self.band).floor().max(0.0) as usize).min(self.rows - 1)
    }
}

/// Features of one frame binned by level and level-0 row band (bands of `cell_px` px), sorted
/// by column within a band. Rebuilt per frame into the same buffers (counting sort, then a sort
/// of each small band; no allocation once warmed up).
#[derive(Debug, Clone, Default)]
pub struct FeatureGrid {
    /// Left edge of the covered area (0 for the image; negative for undistorted bounds).
    x0: f32,
    /// Top edge of the covered area.
    y0: f32,
    width: f32,
    height: f32,
    cell: f32,
    /// Per binned level (largest keypoint level + 1 of them): its bands.
    levels: Vec<LevelBands>,
    /// `bucket_start[b]..bucket_start[b + 1]` indexes `entries` for bucket
    /// `b = levels[l].first + row`.
    bucket_start: Vec<u32>,
    entries: Vec<Entry>,
    /// Scratch write cursor per bucket.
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
            bucket_start: Vec::new(),
            entries: Vec::new(),
            fill: Vec::new(),
        }
    }

    /// Re-bins `keypoints` (positions outside the covered area go to the border bands).
    pub fn rebuild(&mut self, keypoints: &[Keypoint]) {
        let n_levels = keypoints
            .iter()
            .map(|k| k.level as usize + 1)
            .max()
            .unwrap_or(0);
        self.levels.clear();
        self.levels.resize(n_levels, LevelBands::default());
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
            l.rows = ((self.height / l.band).ceil() as usize).max(1);
            l.first = first;
            first += l.rows;
        }
        let n_buckets = first;
        self.bucket_start.clear();
        self.bucket_start.resize(n_buckets + 1, 0);
        for k in keypoints {
            let b = self.bucket_of(k);
            self.bucket_start[b + 1] += 1;
        }
        for b in 0..n_buckets {
            self.bucket_start[b + 1] += self.bucket_start[b];
        }
        self.entries.clear();
        self.entries.resize(keypoints.len(), Entry::default());
        self.fill.clear();
        self.fill.extend_from_slice(&self.bucket_start[..n_buckets]);
        for (i, k) in keypoints.iter().enumerate() {
            let b = self.bucket_of(k);
            self.entries[self.fill[b] as usize] = Entry {
                x: k.x,
                y: k.y,
                index: i as u32,
            };
            self.fill[b] += 1;
        }
        for b in 0..n_buckets {
            let (s, e) = (
                self.bucket_start[b] as usize,
                self.bucket_start[b + 1] as usize,
            );
            // Stable sort on a total order: NaN columns go to the ends and never pass the
            // window test.
            self.entries[s..e].sort_by(|a, b| a.x.total_cmp(&b.x));
        }
    }

    /// Bucket of a keypoint whose level is binned.
    #[inline]
    fn bucket_of(&self, k: &Keypoint) -> usize {
        let l = &self.levels[k.level as usize];
        l.first + l.row_of(k.y, self.y0)
    }

    /// Number of binned features.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True when no feature is binned.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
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
    /// particular order (level, then row band, then column), without collecting them.
    #[inline]
    pub fn for_each_in_area(
        &self,
        x: f32,
        y: f32,
        r: f32,
        min_level: u8,
        max_level: u8,
        mut f: impl FnMut(u32),
    ) {
        if self.entries.is_empty() || r.is_nan() || r <= 0.0 || !x.is_finite() || !y.is_finite() {
            return;
        }
        if x + r < self.x0
            || y + r < self.y0
            || x - r > self.x0 + self.width
            || y - r > self.y0 + self.height
        {
            return;
        }
        let (lo_x, hi_x) = (x - r - SEARCH_SLACK, x + r + SEARCH_SLACK);
        let last = (max_level as usize).min(self.levels.len().saturating_sub(1));
        for l in self.levels.get(min_level as usize..=last).unwrap_or(&[]) {
            let (r0, r1) = (l.row_of(y - r, self.y0), l.row_of(y + r, self.y0));
            for b in l.first + r0..=l.first + r1 {
                let (s, e) = (
                    self.bucket_start[b] as usize,
                    self.bucket_start[b + 1] as usize,
                );
                let band = &self.entries[s..e];
                let first = if band.len() <= LINEAR_SCAN {
                    0
                } else {
                    band.partition_point(|p| p.x < lo_x)
                };
                for p in &band[first..] {
                    if p.x > hi_x {
                        break;
                    }
                    if (p.x - x).abs() < r && (p.y - y).abs() < r {
                        f(p.index);
                    }
                }
            }
        }
    }
}
