//! Descriptor matching: search by projection (tracking) and brute force (frame ↔ frame), with
//! the best/second ratio test, one query per frame feature, and the rotation-consistency
//! histogram.

use super::{hamming, Descriptor, FeatureGrid, Features, MatchParams};

const NONE: u32 = u32::MAX;

/// A map point (or previous-frame feature) to look for in the current frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectionQuery {
    /// Predicted column (level-0 px).
    pub x: f32,
    /// Predicted row (level-0 px).
    pub y: f32,
    /// Predicted pyramid level.
    pub level: u8,
    /// Search half-window at level 0 (px); multiplied by the scale factor of `level`.
    pub radius: f32,
    /// The point's descriptor.
    pub descriptor: Descriptor,
    /// Orientation (degrees) of the observation the descriptor came from, if the rotation
    /// check should consider this query.
    pub angle: Option<f32>,
}

/// How [`match_by_projection`] accepts a match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectionSearch {
    /// Candidates may lie this many levels below the predicted one.
    pub level_below: u8,
    /// Candidates may lie this many levels above the predicted one.
    pub level_above: u8,
    /// Largest accepted Hamming distance.
    pub max_distance: u32,
    /// Best/second ratio (1.0 disables the test).
    pub ratio: f32,
    /// Apply the rotation-consistency histogram to queries with an angle.
    pub check_orientation: bool,
    /// Histogram bins.
    pub rotation_bins: usize,
    /// Bins kept.
    pub rotation_keep: usize,
}

impl ProjectionSearch {
    /// ORB-SLAM's local-map search: ±1 level, `max_distance_high`, `projection_ratio`, no
    /// rotation check (set `check_orientation` for frame-to-frame tracking).
    pub fn from_params(p: &MatchParams) -> Self {
        Self {
            level_below: 1,
            level_above: 1,
            max_distance: p.max_distance_high,
            ratio: p.projection_ratio,
            check_orientation: false,
            rotation_bins: p.rotation_bins,
            rotation_keep: p.rotation_keep,
        }
    }
}

/// How [`match_brute_force`] accepts a match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BruteForceSearch {
    /// Largest accepted Hamming distance.
    pub max_distance: u32,
    /// Best/second ratio (1.0 disables the test).
    pub ratio: f32,
    /// Keep only mutual nearest neighbours.
    pub cross_check: bool,
    /// Apply the rotation-consistency histogram.
    pub check_orientation: bool,
    /// Histogram bins.
    pub rotation_bins: usize,
    /// Bins kept.
    pub rotation_keep: usize,
}

impl BruteForceSearch {
    /// ORB-SLAM's reference-keyframe matching: `max_distance_low`, `brute_force_ratio`,
    /// rotation check on, no cross check.
    pub fn from_params(p: &MatchParams) -> Self {
        Self {
            max_distance: p.max_distance_low,
            ratio: p.brute_force_ratio,
            cross_check: false,
            check_orientation: true,
            rotation_bins: p.rotation_bins,
            rotation_keep: p.rotation_keep,
        }
    }
}

/// A descriptor match between feature `query` of one set and feature `train` of another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Match {
    /// Index in the first (query) set.
    pub query: u32,
    /// Index in the second (train) set.
    pub train: u32,
    /// Hamming distance.
    pub distance: u32,
}

/// Reusable buffers of the matchers (keep one per caller to avoid per-frame allocation).
#[derive(Debug, Clone, Default)]
pub struct MatchScratch {
    area: Vec<u32>,
    owner: Vec<u32>,
    owner_dist: Vec<u32>,
    reverse: Vec<u32>,
    rot: Vec<(u32, u16)>,
    bins: Vec<u32>,
}

impl MatchScratch {
    /// Reserves room for frames of up to `n_features` features, so that no later call
    /// allocates.
    pub fn reserve(&mut self, n_features: usize) {
        for v in [
            &mut self.area,
            &mut self.owner,
            &mut self.owner_dist,
            &mut self.reverse,
        ] {
            v.reserve(n_features.saturating_sub(v.len()));
        }
        self.rot.reserve(n_features.saturating_sub(self.rot.len()));
        self.bins.reserve(360usize.saturating_sub(self.bins.len()));
    }

    fn reset_owner(&mut self, n: usize) {
        self.owner.clear();
        self.owner.resize(n, NONE);
        self.owner_dist.clear();
        self.owner_dist.resize(n, NONE);
    }
}

/// Best and second-best distance and the best index over `candidates`.
#[inline]
fn best_two(
    d: &Descriptor,
    all: &[Descriptor],
    candidates: impl Iterator<Item = u32>,
) -> (u32, u32, u32) {
    let mut b = BestTwo::new();
    for i in candidates {
        b.offer(hamming(d, &all[i as usize]), i);
    }
    b.get()
}

/// Running best / second-best distance and the best index, independent of the order the
/// candidates come in: the smallest distance, the second smallest of the multiset (equal to
/// the best on a tie) and the lowest index among those at the best distance — what a scan in
/// ascending index order keeping the first best gives.
#[derive(Debug, Clone, Copy)]
struct BestTwo {
    b1: u32,
    b2: u32,
    bi: u32,
}

impl BestTwo {
    #[inline]
    fn new() -> Self {
        Self {
            b1: NONE,
            b2: NONE,
            bi: NONE,
        }
    }

    #[inline]
    fn offer(&mut self, dist: u32, i: u32) {
        if dist < self.b1 {
            self.b2 = self.b1;
            self.b1 = dist;
            self.bi = i;
        } else if dist == self.b1 {
            self.b2 = dist;
            self.bi = self.bi.min(i);
        } else if dist < self.b2 {
            self.b2 = dist;
        }
    }

    #[inline]
    fn get(&self) -> (u32, u32, u32) {
        (self.b1, self.b2, self.bi)
    }
}

#[inline]
fn passes(b1: u32, b2: u32, max_distance: u32, ratio: f32) -> bool {
    b1 <= max_distance && (b2 == NONE || ratio >= 1.0 || (b1 as f32) <= ratio * b2 as f32)
}

/// Finds each query in `frame` (binned in `grid`) inside a window of
/// `query.radius · scale_factors[query.level]` around its predicted position, among features
/// within the allowed levels. `out[i]` is the index in `frame` matched to `queries[i]`, if any;
/// each frame feature goes to at most one query (the closest; the earlier one on ties).
/// Returns the number of matches.
pub fn match_by_projection(
    queries: &[ProjectionQuery],
    frame: &Features,
    grid: &FeatureGrid,
    scale_factors: &[f32],
    search: &ProjectionSearch,
    scratch: &mut MatchScratch,
    out: &mut Vec<Option<u32>>,
) -> usize {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("popcnt") {
        // SAFETY: the CPU has POPCNT (checked above).
        return unsafe {
            match_by_projection_popcnt(queries, frame, grid, scale_factors, search, scratch, out)
        };
    }
    projection_search(queries, frame, grid, scale_factors, search, scratch, out)
}

/// [`match_by_projection`] compiled with POPCNT: `count_ones` of the Hamming distances is one
/// instruction instead of an SSE2 bit-count sequence (~30); same results.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
unsafe fn match_by_projection_popcnt(
    queries: &[ProjectionQuery],
    frame: &Features,
    grid: &FeatureGrid,
    scale_factors: &[f32],
    search: &ProjectionSearch,
    scratch: &mut MatchScratch,
    out: &mut Vec<Option<u32>>,
) -> usize {
    projection_search(queries, frame, grid, scale_factors, search, scratch, out)
}

/// The body of [`match_by_projection`], inlined into each target-feature variant.
#[inline(always)]
fn projection_search(
    queries: &[ProjectionQuery],
    frame: &Features,
    grid: &FeatureGrid,
    scale_factors: &[f32],
    search: &ProjectionSearch,
    scratch: &mut MatchScratch,
    out: &mut Vec<Option<u32>>,
) -> usize {
    out.clear();
    out.resize(queries.len(), None);
    scratch.reset_owner(frame.len());
    for (qi, q) in queries.iter().enumerate() {
        let s = scale_factors.get(q.level as usize).copied().unwrap_or(1.0);
        let lo = q.level.saturating_sub(search.level_below);
        let hi = q.level.saturating_add(search.level_above);
        // Candidates come in grid order; `BestTwo` gives what an ascending scan gives.
        let mut best = BestTwo::new();
        grid.for_each_in_area(q.x, q.y, q.radius * s, lo, hi, |i| {
            if (i as usize) < frame.len() {
                best.offer(hamming(&q.descriptor, &frame.descriptors[i as usize]), i);
            }
        });
        let (b1, b2, bi) = best.get();
        if bi == NONE || !passes(b1, b2, search.max_distance, search.ratio) {
            continue;
        }
        let f = bi as usize;
        if scratch.owner[f] != NONE {
            if scratch.owner_dist[f] <= b1 {
                continue;
            }
            out[scratch.owner[f] as usize] = None;
        }
        scratch.owner[f] = qi as u32;
        scratch.owner_dist[f] = b1;
        out[qi] = Some(bi);
    }
    if search.check_orientation {
        scratch.rot.clear();
        for (qi, m) in out.iter().enumerate() {
            if let (Some(f), Some(a)) = (m, queries[qi].angle) {
                let diff = a - frame.keypoints[*f as usize].angle;
                scratch
                    .rot
                    .push((qi as u32, rotation_bin(diff, search.rotation_bins)));
            }
        }
        let (rot, bins) = (&mut scratch.rot, &mut scratch.bins);
        rotation_filter(
            rot,
            bins,
            search.rotation_bins,
            search.rotation_keep,
            |qi| out[qi as usize] = None,
        );
    }
    out.iter().filter(|m| m.is_some()).count()
}

/// Matches every feature of `query` against all features of `train` (reference-keyframe
/// fallback). Each train feature goes to at most one query. Matches are sorted by query index.
pub fn match_brute_force(
    query: &Features,
    train: &Features,
    search: &BruteForceSearch,
    scratch: &mut MatchScratch,
    out: &mut Vec<Match>,
) {
    out.clear();
    scratch.reset_owner(train.len());
    if search.cross_check {
        scratch.reverse.clear();
        for d in &train.descriptors {
            let (_, _, bi) = best_two(d, &query.descriptors, 0..query.len() as u32);
            scratch.reverse.push(bi);
        }
    }
    // `best[q]` = matched train index; kept in `reverse`-free form through `owner`.
    for (qi, d) in query.descriptors.iter().enumerate() {
        let (b1, b2, bi) = best_two(d, &train.descriptors, 0..train.len() as u32);
        if bi == NONE || !passes(b1, b2, search.max_distance, search.ratio) {
            continue;
        }
        if search.cross_check && scratch.reverse[bi as usize] != qi as u32 {
            continue;
        }
        let f = bi as usize;
        if scratch.owner[f] != NONE && scratch.owner_dist[f] <= b1 {
            continue;
        }
        scratch.owner[f] = qi as u32;
        scratch.owner_dist[f] = b1;
    }
    for (t, (&q, &d)) in scratch.owner.iter().zip(&scratch.owner_dist).enumerate() {
        if q != NONE {
            out.push(Match {
                query: q,
                train: t as u32,
                distance: d,
            });
        }
    }
    out.sort_unstable_by_key(|m| m.query);
    if search.check_orientation {
        scratch.rot.clear();
        for (k, m) in out.iter().enumerate() {
            let diff =
                query.keypoints[m.query as usize].angle - train.keypoints[m.train as usize].angle;
            scratch
                .rot
                .push((k as u32, rotation_bin(diff, search.rotation_bins)));
        }
        let mut drop = std::mem::take(&mut scratch.area);
        drop.clear();
        let (rot, bins) = (&mut scratch.rot, &mut scratch.bins);
        rotation_filter(rot, bins, search.rotation_bins, search.rotation_keep, |k| {
            drop.push(k)
        });
        if !drop.is_empty() {
            let mut k = 0u32;
            let mut j = 0usize;
            out.retain(|_| {
                let keep = !(j < drop.len() && drop[j] == k);
                if !keep {
                    j += 1;
                }
                k += 1;
                keep
            });
        }
        scratch.area = drop;
    }
}

/// Histogram bin of an angle difference (degrees, any range).
#[inline]
fn rotation_bin(diff: f32, bins: usize) -> u16 {
    let d = diff.rem_euclid(360.0);
    let b = (d * bins as f32 / 360.0).floor() as usize;
    b.min(bins - 1) as u16
}

/// Keeps the entries whose bin is among the `keep` most populated (a bin after the first
/// only if it holds more than a tenth of the first's count, as ORB-SLAM); calls `reject` on
/// the ids of the others, in input order.
fn rotation_filter(
    entries: &[(u32, u16)],
    counts: &mut Vec<u32>,
    bins: usize,
    keep: usize,
    mut reject: impl FnMut(u32),
) {
    counts.clear();
    counts.resize(bins, 0);
    for &(_, b) in entries {
        counts[b as usize] += 1;
    }
    // Chosen bins get their count negated-marked by setting a high flag bit.
    const KEPT: u32 = 1 << 31;
    let mut first = 0u32;
    for k in 0..keep {
        let mut best = NONE;
        for b in 0..bins {
            let c = counts[b];
            if c & KEPT == 0 && (best == NONE || c > counts[best as usize]) {
                best = b as u32;
            }
        }
        if best == NONE {
            break;
        }
        let c = counts[best as usize];
        if k == 0 {
            first = c;
        } else if (c as f32) <= 0.1 * first as f32 {
            break;
        }
        if c == 0 {
            break;
        }
        counts[best as usize] |= KEPT;
    }
    for &(id, b) in entries {
        if counts[b as usize] & KEPT == 0 {
            reject(id);
        }
    }
}
