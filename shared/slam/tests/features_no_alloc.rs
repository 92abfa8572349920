//! Once warmed up on an image size, ORB extraction, grid rebuild and both matchers allocate
//! nothing (counted by a per-thread counting allocator; own test binary so the allocator
//! touches no other test).

use sol_slam::features::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

struct Counting;

fn bump() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every method forwards to the system allocator unchanged; counting touches only a
// const-initialised thread-local without destructor.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: forwarded; `ptr` came from this allocator (i.e. from `System`).
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded; `ptr` came from this allocator (i.e. from `System`).
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

fn frames(n: usize) -> (Vec<Vec<u8>>, usize, usize) {
    let shared = std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"));
    let dir = shared.join("data/7scenes-redkitchen/rgb");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    let mut out = Vec::new();
    let (mut w, mut h) = (0, 0);
    for p in names.iter().step_by(7).take(n) {
        let rgb = image::open(p).unwrap().to_rgb8();
        (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let mut g = vec![0u8; w * h];
        rgb_to_gray(rgb.as_raw(), w, h, &mut g).unwrap();
        out.push(g);
    }
    (out, w, h)
}

#[test]
fn steady_state_extraction_and_matching_do_not_allocate() {
    let (imgs, w, h) = frames(6);
    let mut orb = OrbExtractor::new(OrbParams::default()).unwrap();
    let (mut prev, mut cur) = (Features::default(), Features::default());
    let mut grid = FeatureGrid::new(w, h, 10.0);
    let (mut scratch, mut proj, mut bf) = (
        MatchScratch::default(),
        Vec::with_capacity(2000),
        Vec::with_capacity(1000),
    );
    scratch.reserve(2000);
    let mut queries: Vec<ProjectionQuery> = Vec::with_capacity(2000);
    let mut search = ProjectionSearch::from_params(&MatchParams::default());
    search.check_orientation = true;
    let bfs = BruteForceSearch::from_params(&MatchParams::default());
    let scales = orb.scale_factors().to_vec();
    let mut counted = Vec::new();
    for (i, img) in imgs.iter().enumerate() {
        let before = allocs();
        let view = GrayImageView::new(img, w, h).unwrap();
        orb.extract(&view, None, &mut cur).unwrap();
        grid.rebuild(&cur.keypoints);
        queries.clear();
        queries.extend(prev.keypoints.iter().zip(&prev.descriptors).map(|(k, d)| {
            ProjectionQuery {
                x: k.x,
                y: k.y,
                level: k.level,
                radius: 15.0,
                descriptor: *d,
                angle: Some(k.angle),
            }
        }));
        let n = match_by_projection(
            &queries,
            &cur,
            &grid,
            &scales,
            &search,
            &mut scratch,
            &mut proj,
        );
        match_brute_force(&cur, &prev, &bfs, &mut scratch, &mut bf);
        let used = allocs() - before;
        if i >= 3 {
            assert!(
                n > 100 && !bf.is_empty(),
                "frame {i}: {n} projection, {} brute-force matches",
                bf.len()
            );
            counted.push(used);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    assert!(
        counted.iter().all(|&c| c == 0),
        "allocations per steady-state frame: {counted:?}"
    );
}
