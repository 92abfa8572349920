//! ORB features: image pyramid, FAST-9, intensity-centroid orientation, steered BRIEF, and
//! matching (Hamming distance, ratio test, rotation-consistency histogram, feature grid, search
//! by projection, brute-force matching).
//!
//! # Extraction
//!
//! An [`OrbExtractor`] owns every buffer it needs (pyramid levels, blurred levels, FAST score
//! maps, candidate lists, quad-tree nodes) and reuses them from frame to frame: once warmed up
//! on a given image size, [`OrbExtractor::extract`] allocates nothing (the caller's
//! [`Features`] keeps its capacity too).
//!
//! 1. Pyramid: `n_levels` (8) levels, each `scale_factor` (1.2) smaller than the previous one,
//!    bilinear resampling with OpenCV's pixel-centre convention, each level stored with a
//!    reflected border of [`BORDER`] pixels.
//! 2. FAST-9 (16-pixel Bresenham circle of radius 3, 9 contiguous) with threshold
//!    `fast_threshold` (20) over the whole level; cells of `fast_cell_size` (30) px that hold
//!    fewer than `fast_min_cell_corners` (1) corners are searched again with
//!    `fast_min_threshold` (7). Score = the largest threshold at which the pixel is still a
//!    corner; 3×3 non-maximum suppression on that score.
//! 3. Features masked out (level-0 mask pixel non-zero) are dropped, then each level keeps its
//!    ORB-SLAM share `N (1-f) f^l / (1-f^L)` (f = 1/scale) spread over the image by a quad-tree
//!    (one strongest corner per leaf).
//! 4. Orientation = angle of the intensity centroid over a disc of radius 15.
//! 5. 256-bit steered BRIEF on the level smoothed by a 7×7 Gaussian (σ = 2, integer separable),
//!    with the project's sampling pattern ([`pattern`]: fixed seed, documented generator)
//!    pre-rotated into 30 orientation bins of 12°.
//!
//! Keypoint coordinates are level-0 pixels (exact inverse of the resampling map), with level,
//! angle (degrees, `[0, 360)`), response (FAST score) and size (31 px × level scale).
//!
//! # Matching
//!
//! [`hamming`] (u64 popcount), [`FeatureGrid`] (features binned by position for
//! [`FeatureGrid::features_in_area`]), [`match_by_projection`] (for tracking: predicted 2-D
//! positions + predicted levels + descriptors → indices into the frame's features, search radius
//! scaled by the level's scale factor) and [`match_brute_force`] (frame ↔ frame, for the
//! reference-keyframe fallback). Both use a best/second ratio test, keep each frame feature for
//! at most one query, and optionally apply the rotation-consistency histogram (30 bins, keep the
//! 3 strongest, as ORB-SLAM).
//!
//! # Conventions for callers
//!
//! - The mask has the input image's size (one byte per pixel, row-major, `width` per row);
//!   resize a network-resolution mask before passing it.
//! - Information of a level-`l` reprojection residual: [`OrbExtractor::inv_level_sigma2`]`[l]`
//!   (`1 / 1.2^(2l)`); predicted level of a map point from its distance: use
//!   [`OrbExtractor::scale_factors`].
//! - Keep one [`MatchScratch`] (and the output vectors) per caller and call
//!   [`MatchScratch::reserve`] once: matching then allocates nothing per frame.
//! - The rotation check compares `query.angle − feature.angle` across matches; pass `None` as
//!   a query angle to exempt it.
//! - [`OrbParams`] is `sol_config::orb::OrbConfig`, the `[slam.orb]` section: one definition of
//!   the fields, defaults and range checks.
//! - x86-64: FAST, blur, pyramid interpolation and the orientation sums use AVX2 when the CPU
//!   has it (FAST falls back to SSE2, the baseline). All paths are integer and give identical
//!   results.
//!
//! ```no_run
//! use sol_slam::features::*;
//! let mut orb = OrbExtractor::new(OrbParams::default()).unwrap();
//! let pixels = vec![0u8; 640 * 480];
//! let image = GrayImageView::new(&pixels, 640, 480).unwrap();
//! let mut feats = Features::default();
//! orb.extract(&image, None, &mut feats).unwrap();
//! let mut grid = FeatureGrid::new(640, 480, 10.0);
//! grid.rebuild(&feats.keypoints);
//! let mut nearby = Vec::new();
//! grid.features_in_area(320.0, 240.0, 15.0, 0, 7, &mut nearby);
//! ```

mod blur;
mod descriptor;
mod distribute;
mod error;
mod extractor;
mod fast;
mod grid;
mod image;
mod level;
mod matching;
mod orient;
mod params;
pub mod pattern;
mod pyramid;

#[cfg(test)]
mod tests;

pub use descriptor::{hamming, Descriptor};
pub use error::FeatureError;
pub use extractor::{Features, Keypoint, OrbExtractor};
pub use grid::FeatureGrid;
pub use image::{rgb_to_gray, GrayImageView};
pub use matching::{
    match_brute_force, match_by_projection, BruteForceSearch, Match, MatchScratch, ProjectionQuery,
    ProjectionSearch,
};
pub use params::{check as check_params, MatchParams, OrbParams};
pub use pyramid::BORDER;
