use super::*;

const W: u32 = 200;
const H: u32 = 100;

fn run(labels: &[u8], pts: &[SparsePoint]) -> (Vec<f32>, Vec<u8>, DensifyStats) {
    let mut d = Densifier::new(DensifyParams::default()).unwrap();
    let mut dense = vec![-1.0; (W * H) as usize];
    let mut valid = vec![9; (W * H) as usize];
    let s = d
        .densify(W, H, labels, pts, &mut dense, &mut valid)
        .unwrap();
    (dense, valid, s)
}

fn pt(u: f32, v: f32, depth: f32) -> SparsePoint {
    SparsePoint { u, v, depth }
}

/// A fronto-parallel plane at depth 3 seen by a few points densifies to 3 everywhere.
#[test]
fn constant_plane_fills_every_pixel() {
    let labels = vec![0u8; (W * H) as usize];
    let pts: Vec<_> = (0..12)
        .map(|i| pt(7.0 + 15.0 * i as f32, 3.0 + 8.0 * i as f32, 3.0))
        .collect();
    let (dense, valid, s) = run(&labels, &pts);
    assert_eq!(s.points_used, 12);
    assert_eq!(s.valid_pixels, (W * H) as usize);
    assert!(valid.iter().all(|&v| v == 1));
    assert!(dense.iter().all(|&d| (d - 3.0).abs() < 1e-6));
    assert_eq!(s.filled_direct + s.filled_knn, 400);
}

/// A slanted plane sampled at every cell centre: each cell takes exactly its centre's depth.
#[test]
fn slanted_plane_cell_means() {
    let labels = vec![0u8; (W * H) as usize];
    let depth = |x: f32| 2.0 + 0.01 * x;
    let mut pts = Vec::new();
    for cy in 0..20 {
        for cx in 0..20 {
            let (u, v) = (cx as f32 * 10.0 + 5.0, cy as f32 * 5.0 + 2.0);
            pts.push(pt(u, v, depth(u)));
        }
    }
    let (dense, _, s) = run(&labels, &pts);
    assert_eq!((s.filled_direct, s.filled_knn), (400, 0));
    for y in 0..H as usize {
        for x in 0..W as usize {
            let centre = (x / 10) as f32 * 10.0 + 5.0;
            let got = dense[y * W as usize + x];
            assert!((got - depth(centre)).abs() < 1e-5, "({x},{y}) {got}");
            assert!((got - depth(x as f32)).abs() <= 0.05 + 1e-5);
        }
    }
}

/// Two objects at depths 2 and 5 with a boundary inside a cell column, plus a third class
/// without any sparse point: each object keeps its own depth everywhere (also in cells where
/// only the other object has points), the third class stays invalid.
#[test]
fn two_objects_keep_their_depths() {
    let mut labels = vec![0u8; (W * H) as usize];
    for y in 0..H as usize {
        for x in 0..W as usize {
            labels[y * W as usize + x] = if x < 95 { 1 } else { 2 };
            if (150..160).contains(&x) && (40..50).contains(&y) {
                labels[y * W as usize + x] = 3;
            }
        }
    }
    let pts = [
        pt(5.0, 5.0, 2.0),
        pt(15.0, 5.0, 2.0),
        pt(25.0, 20.0, 2.0),
        pt(92.0, 50.0, 2.0), // in the straddling cell column 9 (x 90..100)
        pt(40.0, 80.0, 2.0),
        pt(60.0, 60.0, 2.0),
        pt(150.0, 10.0, 5.0),
        pt(190.0, 90.0, 5.0),
        pt(120.0, 30.0, 5.0),
    ];
    let (dense, valid, s) = run(&labels, &pts);
    assert!(s.filled_knn > 0 && s.filled_direct == 9, "{s:?}");
    assert!(s.unfilled >= 1);
    for (i, &c) in labels.iter().enumerate() {
        let want = match c {
            1 => 2.0,
            2 => 5.0,
            _ => 0.0,
        };
        assert_eq!(dense[i], want, "pixel {i} class {c}");
        assert_eq!(valid[i], (c != 3) as u8);
    }
}

/// Cells without points take the mean of the 5 nearest same-class points, not of all.
#[test]
fn empty_cells_use_the_five_nearest() {
    let labels = vec![0u8; (W * H) as usize];
    let mut pts = Vec::new();
    for (u, v) in [(2.0, 1.0), (4.0, 1.0), (6.0, 2.0), (8.0, 3.0), (3.0, 4.0)] {
        pts.push(pt(u, v, 1.0));
    }
    for (u, v) in [
        (191.0, 96.0),
        (193.0, 97.0),
        (195.0, 98.0),
        (197.0, 96.0),
        (199.0, 99.0),
    ] {
        pts.push(pt(u, v, 3.0));
    }
    pts.push(pt(7.0, 3.0, 2.0)); // a sixth point in cell (0,0): its direct mean is 7/6
    let (dense, _, s) = run(&labels, &pts);
    assert_eq!(s.filled_direct, 2);
    let at = |x: usize, y: usize| dense[y * W as usize + x];
    assert!((at(1, 1) - 7.0 / 6.0).abs() < 1e-6);
    assert!((at(195, 97) - 3.0).abs() < 1e-6);
    // Cell (2,5): five nearest = the left cluster minus its farthest member → mixes 1s and the 2.
    let near_left = at(25, 27);
    assert!((near_left - 1.2).abs() < 1e-6, "{near_left}");
    assert!((at(175, 77) - 3.0).abs() < 1e-6);
}

#[test]
fn wrong_buffer_size_is_an_error() {
    let mut d = Densifier::new(DensifyParams::default()).unwrap();
    let mut dense = vec![0.0; 10];
    let mut valid = vec![0; (W * H) as usize];
    let labels = vec![0; (W * H) as usize];
    let e = d.densify(W, H, &labels, &[], &mut dense, &mut valid);
    assert!(matches!(
        e,
        Err(AdaptError::BufferSize { name: "dense", .. })
    ));
}

#[test]
fn sparse_raster_marks_only_point_pixels() {
    let mut dense = vec![0.0; (W * H) as usize];
    let mut valid = vec![0; (W * H) as usize];
    let pts = [pt(10.2, 20.4, 2.0), pt(9.8, 19.6, 4.0), pt(300.0, 1.0, 1.0)];
    let n = rasterise_sparse(W, H, &pts, &mut dense, &mut valid).unwrap();
    assert_eq!(n, 1);
    assert_eq!(dense[20 * W as usize + 10], 3.0);
    assert_eq!(valid.iter().map(|&v| v as usize).sum::<usize>(), 1);
}
