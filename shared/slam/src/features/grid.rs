//! A uniform grid over the image holding feature indices, so a window search touches only the
//! features of the cells it overlaps (ORB-SLAM's `GetFeaturesInArea`).

use super::Keypoint;

/// Features of one frame binned by level-0 position (cells of `cell_px` px). Rebuilt per frame
/// into the same buffers (counting sort, no allocation once warmed up).
#[derive(Debug, Clone, Default)]
pub struct FeatureGrid {
    /// Left edge of the covered area (0 for the image; negative for undistorted bounds).
    x0: f32,
    /// Top edge of the covered area.
    y0: f32,
    width: f32,
    height: f32,
    cell: f32,
    cols: usize,
    rows: usize,
    /// `cell_start[c]..cell_start[c + 1]` indexes `entries` for cell `c` (row-major).
    cell_start: Vec<u32>,
    entries: Vec<u32>,
    /// Copy of (x, y, level) per feature, for the exact window test.
    points: Vec<(f32, f32, u8)>,
    /// Scratch write cursor per cell.
    fill: Vec<u32>,
}

impl FeatureGrid {
    /// An empty grid over a `width × height` image with square cells of `cell_px` px.
    pub fn new(width: usize, height: usize, cell_px: f32) -> Self {
        Self::with_bounds((0.0, 0.0), (width as f32, height as f32), cell_px)
    }

    /// An empty grid over the area `[min.0, max.0) × [min.1, max.1)` (e.g. the undistorted
    /// image bounds, which extend past the image for a barrel lens).
    pub fn with_bounds(min: (f32, f32), max: (f32, f32), cell_px: f32) -> Self {
        let cell = cell_px.max(1.0);
        let (width, height) = ((max.0 - min.0).max(1.0), (max.1 - min.1).max(1.0));
        let cols = ((width / cell).ceil() as usize).max(1);
        let rows = ((height / cell).ceil() as usize).max(1);
        Self {
            x0: min.0,
            y0: min.1,
            width,
            height,
            cell,
            cols,
            rows,
            cell_start: vec![0; cols * rows + 1],
            entries: Vec::new(),
            points: Vec::new(),
            fill: Vec::new(),
        }
    }

    #[inline]
    fn cell_of(&self, x: f32, y: f32) -> (usize, usize) {
        let cx = (((x - self.x0) / self.cell).floor().max(0.0) as usize).min(self.cols - 1);
        let cy = (((y - self.y0) / self.cell).floor().max(0.0) as usize).min(self.rows - 1);
        (cx, cy)
    }

    /// Re-bins `keypoints` (positions outside the covered area go to the border cells).
    pub fn rebuild(&mut self, keypoints: &[Keypoint]) {
        self.points.clear();
        self.points
            .extend(keypoints.iter().map(|k| (k.x, k.y, k.level)));
        let n_cells = self.cols * self.rows;
        self.cell_start.clear();
        self.cell_start.resize(n_cells + 1, 0);
        for &(x, y, _) in &self.points {
            let (cx, cy) = self.cell_of(x, y);
            self.cell_start[cy * self.cols + cx + 1] += 1;
        }
        for c in 0..n_cells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.entries.clear();
        self.entries.resize(self.points.len(), 0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.cell_start[..n_cells]);
        for (i, &(x, y, _)) in self.points.iter().enumerate() {
            let (cx, cy) = self.cell_of(x, y);
            let c = cy * self.cols + cx;
            self.entries[self.fill[c] as usize] = i as u32;
            self.fill[c] += 1;
        }
    }

    /// Number of binned features.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when no feature is binned.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Indices of the features with `|x − fx| < r`, `|y − fy| < r` (a square window, as
    /// ORB-SLAM) and level in `min_level..=max_level`, in ascending order, written to `out`.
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
        if self.points.is_empty() || r.is_nan() || r <= 0.0 || !x.is_finite() || !y.is_finite() {
            return;
        }
        if x + r < self.x0
            || y + r < self.y0
            || x - r > self.x0 + self.width
            || y - r > self.y0 + self.height
        {
            return;
        }
        let (c0, r0) = self.cell_of(x - r, y - r);
        let (c1, r1) = self.cell_of(x + r, y + r);
        for cy in r0..=r1 {
            let row = cy * self.cols;
            for cx in c0..=c1 {
                let (s, e) = (self.cell_start[row + cx], self.cell_start[row + cx + 1]);
                for &i in &self.entries[s as usize..e as usize] {
                    let (fx, fy, l) = self.points[i as usize];
                    if l >= min_level && l <= max_level && (fx - x).abs() < r && (fy - y).abs() < r
                    {
                        out.push(i);
                    }
                }
            }
        }
        out.sort_unstable();
    }
}
