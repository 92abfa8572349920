use super::*;
use nalgebra::{Translation3, Vector3};

const W: u32 = 320;
const H: u32 = 240;

/// A fronto-parallel rectangle `x0..x1 × y0..y1` at depth `z` (world), instance `id`.
struct Rect {
    x: (f64, f64),
    y: (f64, f64),
    z: f64,
    id: u8,
}

/// Renders depth and instances for a camera at world position `c` (no rotation),
/// background plane at z = 5 with instance 0.
fn render(cam: &PinholeCamera, c: Vector3<f64>, rects: &[Rect]) -> (Vec<f32>, Vec<u8>) {
    let n = (W * H) as usize;
    let (mut depth, mut inst) = (vec![0f32; n], vec![0u8; n]);
    for v in 0..H {
        for u in 0..W {
            let r = cam.ray(u as f64, v as f64);
            let (mut best, mut id) = (5.0 - c.z, 0u8);
            for rect in rects {
                let t = rect.z - c.z;
                let (x, y) = (c.x + r.x * t, c.y + r.y * t);
                let inside = x >= rect.x.0 && x < rect.x.1 && y >= rect.y.0 && y < rect.y.1;
                if inside && t < best {
                    (best, id) = (t, rect.id);
                }
            }
            let i = (v * W + u) as usize;
            depth[i] = best as f32;
            inst[i] = id;
        }
    }
    (depth, inst)
}

fn mean_over(values: &[f32], inst: &[u8], id: u8) -> f64 {
    let (mut s, mut n) = (0.0, 0.0);
    for (v, &i) in values.iter().zip(inst) {
        if i == id {
            s += *v as f64;
            n += 1.0;
        }
    }
    s / n
}

/// Two objects, object 2 moves between the frames: 2 is masked by M_sc, 1 and the background
/// are kept; W_s is low on the moving object; M_gc masks exactly the lowest 20 %.
#[test]
fn moving_object_is_masked_static_is_kept() {
    let cam = PinholeCamera::new(250.0, 250.0, 160.0, 120.0, W, H).unwrap();
    let a = Rect {
        x: (-1.0, -0.3),
        y: (-0.4, 0.4),
        z: 2.0,
        id: 1,
    };
    let b_src = Rect {
        x: (0.3, 0.9),
        y: (-0.4, 0.4),
        z: 2.0,
        id: 2,
    };
    let b_tgt = Rect {
        x: (0.5, 1.1),
        ..b_src
    };
    let (c_src, c_tgt) = (Vector3::zeros(), Vector3::new(0.1, 0.0, 0.0));
    let (depth_s, inst_s) = render(&cam, c_src, &[Rect { ..a }, b_src]);
    let (depth_t, inst_t) = render(&cam, c_tgt, &[a, b_tgt]);
    // Target-camera point X_t = X_w − c_tgt; source X_s = X_w − c_src = X_t + c_tgt.
    let t_s_from_t = Isometry3::from_parts(Translation3::from(c_tgt - c_src), Default::default());
    let mut dce = Dce::new(DceParams::default());
    let mut maps = DceMaps::new(W, H);
    let input = DceInput {
        camera: &cam,
        depth_t: &depth_t,
        depth_s: &depth_s,
        instances_t: &inst_t,
        instances_s: &inst_s,
        t_s_from_t: &t_s_from_t,
    };
    let scores = dce.compute(&input, &mut maps).unwrap().to_vec();
    assert_eq!(scores.len(), 2);
    let (s1, s2) = (scores[0], scores[1]);
    assert!(
        s1.consistent && s1.best_match == 1 && s1.iou > 0.9,
        "{s1:?}"
    );
    assert!(!s2.consistent && s2.iou < 0.85, "{s2:?}");
    for (i, &id) in inst_t.iter().enumerate() {
        if maps.valid[i] == 0 {
            continue;
        }
        assert_eq!(maps.m_sc[i], (id != 2) as u8, "pixel {i}");
        assert_eq!(maps.mask[i], maps.m_sc[i] & maps.m_gc[i]);
    }
    // The static object projects onto itself: W_s ≈ 1; the moving one sees the background.
    let w1 = mean_over(&maps.weight, &inst_t, 1);
    let w2 = mean_over(&maps.weight, &inst_t, 2);
    // 1/3 of object 2 moved onto background (W_s = 1 − 3/7), 2/3 still overlaps itself.
    assert!(
        w1 > 0.99 && (w2 - (2.0 / 3.0 + 4.0 / 21.0)).abs() < 0.02,
        "{w1} {w2}"
    );
    let valid = maps.valid.iter().filter(|&&v| v == 1).count();
    let masked = maps
        .valid
        .iter()
        .zip(&maps.m_gc)
        .filter(|(&v, &g)| v == 1 && g == 0)
        .count();
    let want = valid / 5;
    assert_eq!(masked, want, "{masked} of {valid}");
    // The projected depth of the static object is its true depth in the source camera.
    let centre = (120 * W + 60) as usize;
    assert_eq!(inst_t[centre], 1);
    assert!((maps.projected_depth[centre] - 2.0).abs() < 1e-5);
}

/// With both masks switched off every valid pixel is kept.
#[test]
fn ablation_switches_keep_everything_valid() {
    let cam = PinholeCamera::new(250.0, 250.0, 160.0, 120.0, W, H).unwrap();
    let b_src = Rect {
        x: (0.3, 0.9),
        y: (-0.4, 0.4),
        z: 2.0,
        id: 2,
    };
    let b_tgt = Rect {
        x: (0.6, 1.2),
        ..b_src
    };
    let (depth_s, inst_s) = render(&cam, Vector3::zeros(), &[b_src]);
    let (depth_t, inst_t) = render(&cam, Vector3::zeros(), &[b_tgt]);
    let pose = Isometry3::identity();
    let mut dce = Dce::new(DceParams {
        use_msc: false,
        use_mgc: false,
        ..Default::default()
    });
    let mut maps = DceMaps::new(W, H);
    let input = DceInput {
        camera: &cam,
        depth_t: &depth_t,
        depth_s: &depth_s,
        instances_t: &inst_t,
        instances_s: &inst_s,
        t_s_from_t: &pose,
    };
    dce.compute(&input, &mut maps).unwrap();
    assert_eq!(maps.mask, maps.valid);
    assert!(maps.valid.iter().filter(|&&v| v == 1).count() > (W * H) as usize * 9 / 10);
}

#[test]
fn wrong_sizes_are_errors() {
    let cam = PinholeCamera::new(250.0, 250.0, 160.0, 120.0, W, H).unwrap();
    let short = vec![1.0f32; 10];
    let full = vec![1.0f32; (W * H) as usize];
    let inst = vec![0u8; (W * H) as usize];
    let pose = Isometry3::identity();
    let input = DceInput {
        camera: &cam,
        depth_t: &full,
        depth_s: &short,
        instances_t: &inst,
        instances_s: &inst,
        t_s_from_t: &pose,
    };
    let mut dce = Dce::new(DceParams::default());
    let mut maps = DceMaps::default();
    let e = dce.compute(&input, &mut maps);
    assert!(matches!(
        e,
        Err(crate::AdaptError::BufferSize {
            name: "depth_s",
            ..
        })
    ));
}
