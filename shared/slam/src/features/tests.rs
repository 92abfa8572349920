//! Behaviour tests of the ORB front end (synthetic and real 7-Scenes frames).

use super::pattern::{self, N_PAIRS, PATTERN_RADIUS};
use super::*;
use std::path::PathBuf;

fn shared_dir() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
}

/// Grey 7-Scenes frame `i` (0-based, sorted file names) as (pixels, width, height).
fn frame(i: usize) -> (Vec<u8>, usize, usize) {
    let dir = shared_dir().join("data/7scenes-redkitchen/rgb");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    let rgb = ::image::open(&names[i]).unwrap().to_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let mut gray = vec![0u8; w * h];
    rgb_to_gray(rgb.as_raw(), w, h, &mut gray).unwrap();
    (gray, w, h)
}

fn extract(img: &[u8], w: usize, h: usize, mask: Option<&[u8]>) -> Features {
    let mut orb = OrbExtractor::new(OrbParams::default()).unwrap();
    let mut f = Features::default();
    orb.extract(&GrayImageView::new(img, w, h).unwrap(), mask, &mut f)
        .unwrap();
    f
}

/// Bilinear sample with 0 outside.
fn sample(img: &[u8], w: usize, h: usize, x: f32, y: f32) -> u8 {
    if x < 0.0 || y < 0.0 || x > (w - 1) as f32 || y > (h - 1) as f32 {
        return 0;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let p = |x: usize, y: usize| img[y * w + x] as f32;
    let v = p(x0, y0) * (1.0 - fx) * (1.0 - fy)
        + p(x1, y0) * fx * (1.0 - fy)
        + p(x0, y1) * (1.0 - fx) * fy
        + p(x1, y1) * fx * fy;
    v.round() as u8
}

/// Fraction of brute-force matches that agree with the known warp `map` (old → new px) within
/// `tol` px × level scale, and their number.
fn warp_agreement(
    a: &Features,
    b: &Features,
    map: impl Fn(f32, f32) -> (f32, f32),
    tol: f32,
) -> (f32, usize) {
    let mut scratch = MatchScratch::default();
    let mut m = Vec::new();
    let search = BruteForceSearch::from_params(&MatchParams::default());
    match_brute_force(a, b, &search, &mut scratch, &mut m);
    let good = m
        .iter()
        .filter(|m| {
            let (ka, kb) = (a.keypoints[m.query as usize], b.keypoints[m.train as usize]);
            let (x, y) = map(ka.x, ka.y);
            let s = 1.2f32.powi(ka.level as i32);
            (x - kb.x).hypot(y - kb.y) < tol * s
        })
        .count();
    (good as f32 / m.len().max(1) as f32, good)
}

#[test]
fn extracts_requested_number_with_levels_and_bounds() {
    let (img, w, h) = frame(0);
    let f = extract(&img, w, h, None);
    assert!(f.len() >= 950 && f.len() <= 1000, "{} features", f.len());
    assert_eq!(f.keypoints.len(), f.descriptors.len());
    let mut per_level = [0usize; 8];
    for k in &f.keypoints {
        assert!(
            k.x >= 0.0 && k.y >= 0.0 && k.x < w as f32 && k.y < h as f32,
            "{k:?}"
        );
        assert!((0.0..360.0).contains(&k.angle));
        assert!(k.response >= 7.0);
        per_level[k.level as usize] += 1;
    }
    assert!(per_level.iter().all(|&n| n > 20), "{per_level:?}");
    assert!(per_level[0] > per_level[7], "{per_level:?}");
}

#[test]
fn output_is_deterministic_and_buffers_are_reused() {
    let (img, w, h) = frame(10);
    let (img2, _, _) = frame(20);
    let view = GrayImageView::new(&img, w, h).unwrap();
    let mut orb = OrbExtractor::new(OrbParams::default()).unwrap();
    let (mut a, mut b) = (Features::default(), Features::default());
    orb.extract(&view, None, &mut a).unwrap();
    orb.extract(&GrayImageView::new(&img2, w, h).unwrap(), None, &mut b)
        .unwrap();
    let cap = (b.keypoints.capacity(), b.descriptors.capacity());
    orb.extract(&view, None, &mut b).unwrap();
    assert_eq!(a, b, "same image, same extractor, different history");
    assert_eq!(cap, (b.keypoints.capacity(), b.descriptors.capacity()));
    assert_eq!(a, extract(&img, w, h, None), "fresh extractor");
}

#[test]
fn parallel_levels_give_the_sequential_features() {
    let (img, w, h) = frame(10);
    let (img2, _, _) = frame(40);
    let mut mask = vec![0u8; w * h];
    for y in h / 3..h / 2 {
        mask[y * w..y * w + w / 2].fill(1);
    }
    let one = extract(&img, w, h, Some(&mask));
    for threads in [2, 3] {
        let p = OrbParams {
            threads,
            ..OrbParams::default()
        };
        let mut orb = OrbExtractor::new(p).unwrap();
        let mut f = Features::default();
        // A different frame first: per-level buffers keep no state across frames.
        orb.extract(&GrayImageView::new(&img2, w, h).unwrap(), None, &mut f)
            .unwrap();
        orb.extract(
            &GrayImageView::new(&img, w, h).unwrap(),
            Some(&mask),
            &mut f,
        )
        .unwrap();
        assert_eq!(f, one, "{threads} threads");
    }
    let zero = OrbParams {
        threads: 0,
        ..OrbParams::default()
    };
    assert!(matches!(
        OrbExtractor::new(zero),
        Err(FeatureError::InvalidParam { name, .. }) if name == "slam.orb.threads"
    ));
}

#[test]
fn masked_features_are_dropped() {
    let (img, w, h) = frame(0);
    let mut mask = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w / 2 {
            mask[y * w + x] = 255;
        }
    }
    let f = extract(&img, w, h, Some(&mask));
    assert!(f.len() > 300, "{}", f.len());
    for k in &f.keypoints {
        assert!(k.x.round() as usize >= w / 2, "{k:?}");
    }
    let wrong = vec![0u8; 10];
    let mut orb = OrbExtractor::new(OrbParams::default()).unwrap();
    let err = orb.extract(
        &GrayImageView::new(&img, w, h).unwrap(),
        Some(&wrong),
        &mut Features::default(),
    );
    assert!(matches!(err, Err(FeatureError::MaskSize { len: 10, .. })));
}

#[test]
fn features_are_spread_over_the_image() {
    let (img, w, h) = frame(0);
    let f = extract(&img, w, h, None);
    let mut cells = [0usize; 16];
    for k in &f.keypoints {
        let (cx, cy) = (
            (k.x * 4.0 / w as f32) as usize,
            (k.y * 4.0 / h as f32) as usize,
        );
        cells[cy.min(3) * 4 + cx.min(3)] += 1;
    }
    let max = *cells.iter().max().unwrap();
    assert!(
        max * 5 < f.len(),
        "one of 16 cells holds {max} of {}: {cells:?}",
        f.len()
    );
    assert!(cells.iter().filter(|&&c| c > 0).count() >= 14, "{cells:?}");
}

#[test]
fn rotation_by_90_and_30_degrees_is_recovered() {
    let (img, w, h) = frame(0);
    let a = extract(&img, w, h, None);
    // 90° clockwise: new (x', y') = old (y', h - 1 - x'), size h × w.
    let mut r90 = vec![0u8; w * h];
    for yn in 0..w {
        for xn in 0..h {
            r90[yn * h + xn] = img[(h - 1 - xn) * w + yn];
        }
    }
    let b = extract(&r90, h, w, None);
    let (frac, good) = warp_agreement(&a, &b, |x, y| (h as f32 - 1.0 - y, x), 2.0);
    eprintln!("90°: {frac} agree, {good} good");
    assert!(
        frac > 0.8 && good > 200,
        "90°: {frac} of matches agree ({good})"
    );
    // 30° about the centre, same size, black outside.
    let (c, s) = (30f32.to_radians().cos(), 30f32.to_radians().sin());
    let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
    let mut r30 = vec![0u8; w * h];
    for yn in 0..h {
        for xn in 0..w {
            let (dx, dy) = (xn as f32 - cx, yn as f32 - cy);
            // inverse rotation: old = R(-θ)(new - c) + c
            let (xo, yo) = (c * dx + s * dy + cx, -s * dx + c * dy + cy);
            r30[yn * w + xn] = sample(&img, w, h, xo, yo);
        }
    }
    let b = extract(&r30, w, h, None);
    let fwd = |x: f32, y: f32| {
        let (dx, dy) = (x - cx, y - cy);
        (c * dx - s * dy + cx, s * dx + c * dy + cy)
    };
    let (frac, good) = warp_agreement(&a, &b, fwd, 2.5);
    eprintln!("30°: {frac} agree, {good} good");
    assert!(
        frac > 0.8 && good > 100,
        "30°: {frac} of matches agree ({good})"
    );
}

#[test]
fn scale_change_is_recovered() {
    let (img, w, h) = frame(0);
    let a = extract(&img, w, h, None);
    let k = 0.7f32;
    let (ws, hs) = (
        (w as f32 * k).round() as usize,
        (h as f32 * k).round() as usize,
    );
    let mut small = vec![0u8; ws * hs];
    for y in 0..hs {
        for x in 0..ws {
            let (xo, yo) = ((x as f32 + 0.5) / k - 0.5, (y as f32 + 0.5) / k - 0.5);
            // box-ish prefilter: average of a 2×2 bilinear neighbourhood
            let v = [(-0.35, -0.35), (0.35, -0.35), (-0.35, 0.35), (0.35, 0.35)]
                .iter()
                .map(|(dx, dy)| sample(&img, w, h, xo + dx, yo + dy) as u32)
                .sum::<u32>();
            small[y * ws + x] = ((v + 2) / 4) as u8;
        }
    }
    let b = extract(&small, ws, hs, None);
    let (frac, good) = warp_agreement(
        &a,
        &b,
        |x, y| ((x + 0.5) * k - 0.5, (y + 0.5) * k - 0.5),
        2.0,
    );
    eprintln!("scale {k}: {frac} agree, {good} good");
    assert!(
        frac > 0.7 && good > 150,
        "scale 0.7: {frac} of matches agree ({good})"
    );
}

#[test]
fn consecutive_frames_match_by_projection() {
    let (img, w, h) = frame(0);
    let (img2, _, _) = frame(3);
    let a = extract(&img, w, h, None);
    let b = extract(&img2, w, h, None);
    let mut grid = FeatureGrid::new(w, h, 10.0);
    grid.rebuild(&b.keypoints);
    let queries: Vec<ProjectionQuery> = a
        .keypoints
        .iter()
        .zip(&a.descriptors)
        .map(|(k, d)| ProjectionQuery {
            x: k.x,
            y: k.y,
            level: k.level,
            radius: 15.0,
            descriptor: *d,
            angle: Some(k.angle),
        })
        .collect();
    let scales: Vec<f32> = (0..8).map(|l| 1.2f32.powi(l)).collect();
    let mut search = ProjectionSearch::from_params(&MatchParams::default());
    search.check_orientation = true;
    let (mut scratch, mut out) = (MatchScratch::default(), Vec::new());
    let n = match_by_projection(
        &queries,
        &b,
        &grid,
        &scales,
        &search,
        &mut scratch,
        &mut out,
    );
    assert!(n > 400, "{n} matches between frames 0 and 3");
    let mut used = std::collections::HashSet::new();
    for (q, m) in queries.iter().zip(&out) {
        if let Some(i) = m {
            assert!(used.insert(*i), "feature {i} matched twice");
            let k = b.keypoints[*i as usize];
            let r = q.radius * scales[q.level as usize];
            assert!((k.x - q.x).abs() < r && (k.y - q.y).abs() < r);
            assert!(hamming(&q.descriptor, &b.descriptors[*i as usize]) <= 100);
        }
    }
}

#[test]
fn grid_search_equals_brute_force() {
    let (img, w, h) = frame(5);
    let f = extract(&img, w, h, None);
    let mut grid = FeatureGrid::new(w, h, 10.0);
    grid.rebuild(&f.keypoints);
    assert_eq!(grid.len(), f.len());
    let mut out = Vec::new();
    let mut s = 7u64;
    for _ in 0..500 {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let x = (s >> 40) as f32 % (w as f32 + 40.0) - 20.0;
        let y = (s >> 20 & 0xfffff) as f32 % (h as f32 + 40.0) - 20.0;
        let r = 1.0 + (s & 0x3f) as f32;
        let (lo, hi) = (((s >> 8) % 4) as u8, ((s >> 8) % 4 + (s >> 12) % 5) as u8);
        grid.features_in_area(x, y, r, lo, hi, &mut out);
        let expect: Vec<u32> = (0..f.len() as u32)
            .filter(|&i| {
                let k = f.keypoints[i as usize];
                (k.x - x).abs() < r && (k.y - y).abs() < r && k.level >= lo && k.level <= hi
            })
            .collect();
        assert_eq!(out, expect, "window ({x}, {y}) r {r} levels {lo}..={hi}");
    }
}

/// The banded grid equals the plain window test (plus the outside-the-area early exit) on a
/// real frame's features, over an area offset from the image (undistorted bounds), with
/// keypoints outside it, large level-scaled radii and every level range.
#[test]
fn grid_with_bounds_equals_brute_force() {
    let (img, w, h) = frame(40);
    let mut f = extract(&img, w, h, None);
    // Shift some features outside the covered area [-30, w - 50) x [-20, h - 40).
    for (i, k) in f.keypoints.iter_mut().enumerate() {
        if i % 7 == 0 {
            k.x -= 45.0;
        }
        if i % 11 == 0 {
            k.y += 30.0;
        }
    }
    let mut grid =
        FeatureGrid::with_bounds((-30.0, -20.0), (w as f32 - 50.0, h as f32 - 40.0), 10.0);
    grid.rebuild(&f.keypoints);
    let mut out = Vec::new();
    let mut s = 99u64;
    for _ in 0..2000 {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let x = (s >> 40) as f32 % (w as f32 + 120.0) - 80.0 + 0.37;
        let y = (s >> 20 & 0xfffff) as f32 % (h as f32 + 120.0) - 80.0 + 0.61;
        let r = 0.5 + (s & 0x7f) as f32 * 0.41;
        let (lo, hi) = (((s >> 8) % 8) as u8, ((s >> 8) % 8 + (s >> 12) % 4) as u8);
        grid.features_in_area(x, y, r, lo, hi, &mut out);
        let outside =
            x + r < -30.0 || y + r < -20.0 || x - r > w as f32 - 50.0 || y - r > h as f32 - 40.0;
        let expect: Vec<u32> = (0..f.len() as u32)
            .filter(|&i| {
                let k = f.keypoints[i as usize];
                !outside
                    && (k.x - x).abs() < r
                    && (k.y - y).abs() < r
                    && k.level >= lo
                    && k.level <= hi
            })
            .collect();
        assert_eq!(out, expect, "window ({x}, {y}) r {r} levels {lo}..={hi}");
    }
}

#[test]
fn hamming_counts_differing_bits() {
    let a = Descriptor([0, 0, 0, 0]);
    let b = Descriptor([u64::MAX, 1, 0b1011, 1 << 63]);
    assert_eq!(hamming(&a, &b), 64 + 1 + 3 + 1);
    assert_eq!(hamming(&b, &b), 0);
    let mut s = 99u64;
    for _ in 0..100 {
        let mut d = [[0u64; 4]; 2];
        for v in d.iter_mut().flatten() {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
            *v = s;
        }
        let slow = (0..256)
            .filter(|&i| (d[0][i / 64] >> (i % 64)) & 1 != (d[1][i / 64] >> (i % 64)) & 1)
            .count() as u32;
        assert_eq!(hamming(&Descriptor(d[0]), &Descriptor(d[1])), slow);
    }
}

#[test]
fn pattern_is_pinned() {
    let p = pattern::generate(pattern::DEFAULT_SEED);
    assert_eq!(p.len(), N_PAIRS);
    for q in &p {
        for (x, y) in [(q[0], q[1]), (q[2], q[3])] {
            let (x, y) = (x as i32, y as i32);
            assert!(x * x + y * y <= PATTERN_RADIUS * PATTERN_RADIUS);
        }
        assert_ne!((q[0], q[1]), (q[2], q[3]));
    }
    assert_eq!(p, pattern::generate(pattern::DEFAULT_SEED));
    assert_ne!(p, pattern::generate(1));
    let sum: i64 = p
        .iter()
        .enumerate()
        .map(|(i, q)| {
            (i as i64 + 1)
                * (q[0] as i64 * 3 + q[1] as i64 * 5 + q[2] as i64 * 7 + q[3] as i64 * 11)
        })
        .sum();
    assert_eq!(
        sum, PINNED_PATTERN_CHECKSUM,
        "the default BRIEF pattern changed"
    );
}

/// Checksum of the default pattern (see `pattern_is_pinned`).
const PINNED_PATTERN_CHECKSUM: i64 = -108_678;

#[test]
fn bad_inputs_are_typed_errors() {
    let p = OrbParams {
        scale_factor: 0.9,
        ..OrbParams::default()
    };
    assert!(matches!(
        OrbExtractor::new(p),
        Err(FeatureError::InvalidParam { name, .. }) if name == "slam.orb.scale_factor"
    ));
    assert!(GrayImageView::new(&[0u8; 10], 4, 4).is_err());
    let tiny = vec![0u8; 100 * 80];
    let mut orb = OrbExtractor::new(OrbParams::default()).unwrap();
    let err = orb.extract(
        &GrayImageView::new(&tiny, 100, 80).unwrap(),
        None,
        &mut Features::default(),
    );
    assert!(
        matches!(err, Err(FeatureError::ImageTooSmall { .. })),
        "{err:?}"
    );
    let flat = vec![128u8; 640 * 480];
    let mut f = Features::default();
    orb.extract(&GrayImageView::new(&flat, 640, 480).unwrap(), None, &mut f)
        .unwrap();
    assert!(f.is_empty());
}

#[test]
fn kitti_frame_wide_and_grey() {
    let p = shared_dir().join("data/kitti-odometry-07/sequences/07/image_0/000000.png");
    let g = ::image::open(&p).unwrap().to_luma8();
    let (w, h) = (g.width() as usize, g.height() as usize);
    let f = extract(g.as_raw(), w, h, None);
    assert!(f.len() >= 900, "{} features on {w}x{h}", f.len());
    let right = f.keypoints.iter().filter(|k| k.x > 0.75 * w as f32).count();
    assert!(right > 100, "{right} features in the right quarter");
}

/// Synthetic feature set: `n` keypoints on a grid with distinct random descriptors.
fn synthetic(n: usize, seed: u64) -> Features {
    let mut s = seed;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        s
    };
    let mut f = Features::default();
    for i in 0..n {
        f.keypoints.push(Keypoint {
            x: (i % 40) as f32 * 15.0 + 10.0,
            y: (i / 40) as f32 * 15.0 + 10.0,
            level: 0,
            angle: 10.0,
            response: 20.0,
            size: 31.0,
        });
        f.descriptors
            .push(Descriptor([next(), next(), next(), next()]));
    }
    f
}

#[test]
fn rotation_histogram_drops_inconsistent_matches() {
    let a = synthetic(200, 1);
    let mut b = a.clone();
    // 180 matches rotated by +40°, 20 spread over 60° far from it (≤ 4 per 12° bin).
    for (i, k) in b.keypoints.iter_mut().enumerate() {
        k.angle = if i < 180 {
            50.0
        } else {
            200.0 + (i - 180) as f32 * 3.0
        };
    }
    let mut search = BruteForceSearch::from_params(&MatchParams::default());
    let (mut scratch, mut m) = (MatchScratch::default(), Vec::new());
    search.check_orientation = false;
    match_brute_force(&a, &b, &search, &mut scratch, &mut m);
    assert_eq!(m.len(), 200);
    assert!(m.iter().all(|m| m.query == m.train && m.distance == 0));
    search.check_orientation = true;
    match_brute_force(&a, &b, &search, &mut scratch, &mut m);
    // Bins with > 10 % of the largest bin survive: only the 180 consistent ones here.
    assert_eq!(m.len(), 180, "{m:?}");
    assert!(m.iter().all(|m| m.query < 180));
}

#[test]
fn ratio_test_and_uniqueness() {
    let a = synthetic(50, 2);
    // Train set: each descriptor twice, the copy with 2 bits flipped.
    let mut b = a.clone();
    for (k, d) in a.keypoints.iter().zip(&a.descriptors) {
        b.keypoints.push(*k);
        b.descriptors
            .push(Descriptor([d.0[0] ^ 0b11, d.0[1], d.0[2], d.0[3]]));
    }
    let mut search = BruteForceSearch::from_params(&MatchParams::default());
    search.check_orientation = false;
    let (mut scratch, mut m) = (MatchScratch::default(), Vec::new());
    match_brute_force(&a, &b, &search, &mut scratch, &mut m);
    assert_eq!(m.len(), 50, "best 0 vs second 2 passes 0 <= 0.7·2");
    assert!(m.iter().all(|m| m.query == m.train));
    // Make best and runner-up close: best 4, runner-up 5, and 4 > 0.7·5.
    let mut c = b.clone();
    for d in c.descriptors.iter_mut().take(50) {
        d.0[1] ^= 0b1111;
    }
    for d in c.descriptors.iter_mut().skip(50) {
        d.0[2] ^= 0b111;
    }
    match_brute_force(&a, &c, &search, &mut scratch, &mut m);
    assert!(
        m.is_empty(),
        "ambiguous matches survived the ratio test: {m:?}"
    );
    search.ratio = 1.0;
    match_brute_force(&a, &c, &search, &mut scratch, &mut m);
    assert_eq!(m.len(), 50);
    // Two queries with the same descriptor: only one gets the train feature.
    let mut q = a.clone();
    q.keypoints.push(a.keypoints[0]);
    q.descriptors.push(a.descriptors[0]);
    match_brute_force(&q, &a, &search, &mut scratch, &mut m);
    assert_eq!(m.iter().filter(|m| m.train == 0).count(), 1);
    assert_eq!(m.iter().find(|m| m.train == 0).map(|m| m.query), Some(0));
}

#[test]
fn image_size_may_change_between_frames() {
    let (img, w, h) = frame(0);
    let mut orb = OrbExtractor::new(OrbParams::default()).unwrap();
    let mut f = Features::default();
    let full = extract(&img, w, h, None);
    // Same width, fewer rows; then a taller image; then the original again.
    let short = &img[..w * 360];
    let mut tall = img.clone();
    tall.extend_from_slice(&img[..w * 120]);
    for (data, rows) in [
        (&img[..], h),
        (short, 360),
        (&tall[..], h + 120),
        (&img[..], h),
    ] {
        orb.extract(&GrayImageView::new(data, w, rows).unwrap(), None, &mut f)
            .unwrap();
        assert!(f.len() > 900, "{} features at {w}x{rows}", f.len());
        assert!(f.keypoints.iter().all(|k| k.y < rows as f32));
    }
    assert_eq!(f, full, "back to the first size gives the first result");
}

/// FAST on real 7-Scenes frames: the 32-lane AVX2 path, the 16-lane SSE2 path (scalar
/// elsewhere) and the first-pass variant that does not read the score map all give exactly the
/// corners (positions, scores, order) of the plain per-pixel score, at the first-pass and the
/// fallback threshold, over the whole image, an odd-sized cell and cells narrower than 32 px.
#[test]
fn fast_paths_equal_reference_on_real_frames() {
    use super::fast::{circle_offsets, corner_score, detect_unscored, detect_with_width, Corner};
    for i in [0usize, 500, 999] {
        let (img, w, h) = frame(i);
        let offs = circle_offsets(w);
        for t in [7u8, 20] {
            // The whole image, an odd cell, fallback-sized cells narrower than 32 px (one
            // masked 32-lane call per row) inside, at the right edge and at the bottom rows.
            for (xs, ys) in [
                ((3, w - 3), (3, h - 3)),
                ((37, 37 + 45), (101, 101 + 31)),
                ((37, 37 + 30), (101, 101 + 30)),
                ((w - 33, w - 3), (3, 40)),
                ((3, 20), (h - 33, h - 3)),
            ] {
                let mut reference = Vec::new();
                for y in ys.0..ys.1 {
                    for x in xs.0..xs.1 {
                        let s = corner_score(&img, y * w + x, &offs);
                        if s >= t {
                            reference.push(Corner {
                                x: x as u16,
                                y: y as u16,
                                score: s,
                            });
                        }
                    }
                }
                let whole = xs.1 - xs.0 > 100;
                assert!(
                    !whole || reference.len() > 100,
                    "frame {i} t {t}: {} corners",
                    reference.len()
                );
                for wide in [false, true] {
                    let (mut scores, mut got) = (vec![0u8; w * h], Vec::new());
                    detect_with_width(&img, w, 0, xs, ys, t, &mut scores, &mut got, wide);
                    assert_eq!(got, reference, "frame {i} t {t} wide {wide} {xs:?} {ys:?}");
                }
                let (mut scores, mut got) = (vec![0u8; w * h], Vec::new());
                detect_unscored(&img, w, 0, xs, ys, t, &mut scores, &mut got);
                assert_eq!(got, reference, "frame {i} t {t} unscored {xs:?} {ys:?}");
            }
        }
    }
}

/// FNV-1a over every field of every feature (positions, level, angle, response and size by
/// their bits, then the descriptor words), in output order.
fn digest(f: &Features) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |v: u64| {
        for b in v.to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    };
    for (k, d) in f.keypoints.iter().zip(&f.descriptors) {
        for v in [k.x, k.y, k.angle, k.response, k.size] {
            eat(v.to_bits() as u64);
        }
        eat(k.level as u64);
        for w in d.0 {
            eat(w);
        }
    }
    h
}

/// The whole extraction is pinned bit for bit on real frames (7-Scenes 0, 250, 500, 750, 999
/// and KITTI-07 frame 0: keypoints, order and descriptors), with one and two threads: a faster
/// pyramid, FAST, selection or descriptor must give exactly these features. The digests were
/// taken from the extractor before the row-wise resampling shuffle and the single-pass FAST
/// scores (commit 20054ac); a deliberate change of the output must say why it changes them.
#[test]
fn extraction_is_pinned_on_real_frames() {
    let kitti = shared_dir().join("data/kitti-odometry-07/sequences/07/image_0/000000.png");
    let g = ::image::open(&kitti).unwrap().to_luma8();
    let mut images: Vec<(Vec<u8>, usize, usize)> = [0usize, 250, 500, 750, 999]
        .into_iter()
        .map(frame)
        .collect();
    images.push((g.as_raw().clone(), g.width() as usize, g.height() as usize));
    let expected: [u64; 6] = [
        0x5f05_dd44_4d4c_eb40,
        0x3f50_e80d_1589_e5be,
        0x36a7_7c46_1207_6fd3,
        0x6043_75a1_9114_f381,
        0x68ca_0b99_c85a_d6d2,
        0xaa8a_32b8_912b_37cd,
    ];
    for threads in [1usize, 2] {
        let mut orb = OrbExtractor::new(OrbParams {
            threads,
            ..OrbParams::default()
        })
        .unwrap();
        let mut got = Vec::new();
        let mut f = Features::default();
        for (img, w, h) in &images {
            orb.extract(&GrayImageView::new(img, *w, *h).unwrap(), None, &mut f)
                .unwrap();
            assert!(f.len() >= 900, "{} features", f.len());
            got.push(digest(&f));
        }
        assert_eq!(got, expected, "{threads} threads");
    }
}

/// Queries of a local-map search on real data: frame `a`'s features looked for in frame `b`
/// at their own positions, nudged, at the local-map radii (7.5 and 12 px × level scale) and
/// repeated so that there are as many as a 7-Scenes frame sends (~5000).
fn local_map_queries(a: &Features) -> Vec<ProjectionQuery> {
    let mut q = Vec::new();
    for rep in 0..5 {
        for (i, (k, d)) in a.keypoints.iter().zip(&a.descriptors).enumerate() {
            q.push(ProjectionQuery {
                x: k.x + 0.37 * rep as f32 - 0.7,
                y: k.y - 0.23 * rep as f32 + 0.4,
                level: k.level,
                radius: if (i + rep) % 3 == 0 { 12.0 } else { 7.5 },
                descriptor: *d,
                angle: (rep % 2 == 0).then_some(k.angle),
            });
        }
    }
    q
}

/// `match_by_projection` as its contract states it, by brute force over every feature.
fn reference_projection(
    queries: &[ProjectionQuery],
    frame: &Features,
    scale_factors: &[f32],
    search: &ProjectionSearch,
) -> Vec<Option<u32>> {
    let mut out = vec![None; queries.len()];
    let mut owner: Vec<Option<(usize, u32)>> = vec![None; frame.len()];
    for (qi, q) in queries.iter().enumerate() {
        let r = q.radius * scale_factors[q.level as usize];
        let (lo, hi) = (q.level.saturating_sub(1), q.level + 1);
        let (mut b1, mut b2, mut bi) = (u32::MAX, u32::MAX, None);
        for (i, k) in frame.keypoints.iter().enumerate() {
            if (k.x - q.x).abs() < r && (k.y - q.y).abs() < r && k.level >= lo && k.level <= hi {
                let d = hamming(&q.descriptor, &frame.descriptors[i]);
                if d < b1 {
                    (b2, b1, bi) = (b1, d, Some(i));
                } else if d < b2 || d == b1 {
                    b2 = d;
                }
            }
        }
        let Some(f) = bi else { continue };
        let ratio_ok =
            b2 == u32::MAX || search.ratio >= 1.0 || b1 as f32 <= search.ratio * b2 as f32;
        if b1 > search.max_distance || !ratio_ok {
            continue;
        }
        if let Some((prev, pd)) = owner[f] {
            if pd <= b1 {
                continue;
            }
            out[prev] = None;
        }
        owner[f] = Some((qi, b1));
        out[qi] = Some(f as u32);
    }
    out
}

/// The grid-based local-map search gives the brute-force reference's matches on real frames
/// (no rotation check: that is a filter after the search and tested on its own).
#[test]
fn projection_search_equals_reference_on_real_frames() {
    let orb = OrbExtractor::new(OrbParams::default()).unwrap();
    let scales = orb.scale_factors().to_vec();
    let search = ProjectionSearch::from_params(&MatchParams::default());
    let mut scratch = MatchScratch::default();
    let mut out = Vec::new();
    for (ia, ib) in [(0, 3), (40, 44), (120, 121)] {
        let (img, w, h) = frame(ia);
        let a = extract(&img, w, h, None);
        let (img, w, h) = frame(ib);
        let b = extract(&img, w, h, None);
        let mut grid = FeatureGrid::new(w, h, 10.0);
        grid.rebuild(&b.keypoints);
        let q = local_map_queries(&a);
        let n = match_by_projection(&q, &b, &grid, &scales, &search, &mut scratch, &mut out);
        let expect = reference_projection(&q, &b, &scales, &search);
        assert_eq!(out, expect, "frames {ia} -> {ib}");
        assert!(n > 300, "frames {ia} -> {ib}: only {n} matches");
    }
}

/// Time of the local-map search on real frames (ns per query, wall time, best of 5 runs: a
/// loaded machine inflates a run, rarely all five): `cargo test --release -p sol-slam projection_search_time -- --ignored --nocapture`.
#[test]
#[ignore]
fn projection_search_time() {
    let orb = OrbExtractor::new(OrbParams::default()).unwrap();
    let scales = orb.scale_factors().to_vec();
    let search = ProjectionSearch::from_params(&MatchParams::default());
    let (img, w, h) = frame(40);
    let a = extract(&img, w, h, None);
    let (img, w, h) = frame(44);
    let b = extract(&img, w, h, None);
    let mut grid = FeatureGrid::new(w, h, 10.0);
    grid.rebuild(&b.keypoints);
    let q = local_map_queries(&a);
    let mut scratch = MatchScratch::default();
    let mut out = Vec::new();
    let mut best = f64::INFINITY;
    let mut n = 0;
    for _ in 0..5 {
        let t = std::time::Instant::now();
        for _ in 0..200 {
            n = match_by_projection(&q, &b, &grid, &scales, &search, &mut scratch, &mut out);
        }
        best = best.min(t.elapsed().as_nanos() as f64 / (200 * q.len()) as f64);
    }
    println!(
        "projection search: {best:.1} ns per query ({} queries, {n} matches)",
        q.len()
    );
}
