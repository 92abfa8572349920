//! Synthetic-scene tests of the local BA.

use super::*;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use sol_geometry::se3;

fn cam() -> PinholeCamera {
    PinholeCamera::new(525.0, 525.0, 319.5, 239.5, 640, 480).unwrap()
}

/// Keyframes moving sideways (world-to-camera), points in a slab in front of them.
struct Scene {
    poses: Vec<Isometry3<f64>>,
    points: Vec<Vector3<f64>>,
    obs: Vec<BaObservation>,
}

fn scene(n_kf: usize, n_pts: usize, pixel_sigma: f64, seed: u64) -> Scene {
    let cam = cam();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, pixel_sigma.max(1e-12)).unwrap();
    let poses: Vec<Isometry3<f64>> = (0..n_kf)
        .map(|k| {
            let c = k as f64;
            se3::exp(&Vector6::new(
                -0.15 * c,
                0.02 * c,
                0.03 * c,
                0.01 * c,
                -0.02 * c,
                0.0,
            ))
        })
        .collect();
    let points: Vec<Vector3<f64>> = (0..n_pts)
        .map(|_| {
            Vector3::new(
                rng.random_range(-2.0..3.0),
                rng.random_range(-1.5..1.5),
                rng.random_range(2.0..6.0),
            )
        })
        .collect();
    let mut obs = Vec::new();
    for (k, t) in poses.iter().enumerate() {
        for (p, pw) in points.iter().enumerate() {
            let pc = t.rotation * pw + t.translation.vector;
            if pc.z <= 0.1 {
                continue;
            }
            let uv = project(&cam, &pc);
            if uv.x < 0.0 || uv.y < 0.0 || uv.x > 640.0 || uv.y > 480.0 {
                continue;
            }
            let level = (p % 3) as i32;
            let s2 = 1.2f64.powi(2 * level);
            let n = Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)) * s2.sqrt();
            obs.push(BaObservation {
                keyframe: k,
                point: p,
                pixel: uv + n,
                inv_sigma2: 1.0 / s2,
            });
        }
    }
    Scene { poses, points, obs }
}

fn perturb(s: &Scene, seed: u64, fixed: usize) -> (Vec<BaKeyframe>, Vec<Vector3<f64>>) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let kfs = s
        .poses
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let fixed = k < fixed;
            let pose_cw = if fixed {
                *t
            } else {
                let xi = Vector6::from_fn(|i, _| {
                    rng.random_range(-1.0..1.0) * if i < 3 { 0.03 } else { 0.01 }
                });
                se3::exp(&xi) * t
            };
            BaKeyframe { pose_cw, fixed }
        })
        .collect();
    let pts = s
        .points
        .iter()
        .map(|p| p + Vector3::from_fn(|_, _| rng.random_range(-0.05..0.05)))
        .collect();
    (kfs, pts)
}

#[test]
fn converges_to_ground_truth_with_two_fixed_keyframes() {
    let s = scene(6, 250, 0.5, 11);
    let (mut kfs, mut pts) = perturb(&s, 5, 2);
    let rep = local_bundle_adjust(
        &cam(),
        &mut kfs,
        &mut pts,
        &s.obs,
        &LocalBaParams::default(),
    );
    assert!(rep.final_cost < rep.initial_cost * 0.05, "{rep:?}");
    // At the optimum the cost is at the noise level: E[χ²] = 2·0.5² per observation.
    assert!(rep.final_cost < 0.5 * s.obs.len() as f64 * 1.3, "{rep:?}");
    for (k, t) in kfs.iter().zip(&s.poses) {
        let err = se3::log(&(k.pose_cw * t.inverse()));
        assert!(
            err.fixed_rows::<3>(0).norm() < 0.01,
            "translation error {err}"
        );
        assert!(
            err.fixed_rows::<3>(3).norm() < 0.002,
            "rotation error {err}"
        );
    }
    assert!(
        rep.outliers.len() < s.obs.len() / 50,
        "{} outliers",
        rep.outliers.len()
    );
}

#[test]
fn noise_free_scene_converges_exactly() {
    let s = scene(5, 200, 0.0, 13);
    let (mut kfs, mut pts) = perturb(&s, 6, 2);
    let rep = local_bundle_adjust(
        &cam(),
        &mut kfs,
        &mut pts,
        &s.obs,
        &LocalBaParams::default(),
    );
    assert!(rep.final_cost < 1e-6, "{rep:?}");
    for (k, t) in kfs.iter().zip(&s.poses) {
        assert!(se3::log(&(k.pose_cw * t.inverse())).norm() < 1e-5);
    }
    // Points seen by one keyframe only have an unobservable depth; check the others.
    let seen = |p: usize| s.obs.iter().filter(|o| o.point == p).count();
    let worst = (0..pts.len())
        .filter(|&p| seen(p) >= 2)
        .map(|p| (pts[p] - s.points[p]).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "worst point error {worst}");
}

#[test]
fn rejects_gross_outliers() {
    let mut s = scene(5, 200, 0.5, 21);
    let mut bad = Vec::new();
    for (i, o) in s.obs.iter_mut().enumerate().filter(|(i, _)| i % 17 == 0) {
        o.pixel += Vector2::new(40.0, -35.0);
        bad.push(i);
    }
    let (mut kfs, mut pts) = perturb(&s, 8, 2);
    let rep = local_bundle_adjust(
        &cam(),
        &mut kfs,
        &mut pts,
        &s.obs,
        &LocalBaParams::default(),
    );
    let caught = bad.iter().filter(|i| rep.outliers.contains(i)).count();
    assert!(
        caught * 10 >= bad.len() * 9,
        "caught {caught} of {}",
        bad.len()
    );
    for (k, t) in kfs.iter().zip(&s.poses) {
        let err = se3::log(&(k.pose_cw * t.inverse()));
        assert!(
            err.fixed_rows::<3>(0).norm() < 0.01,
            "translation error {err}"
        );
    }
}

#[test]
fn wrong_depth_scale_is_a_zero_cost_solution() {
    // Map and free keyframe translations all ×1.3 about the single fixed keyframe (the
    // world origin): the plain 2-D residual is unchanged, so BA stays there instead of
    // fighting the scale, and the relative rotations stay exact.
    let s = scene(4, 150, 0.0, 31);
    let mut kfs: Vec<BaKeyframe> = s
        .poses
        .iter()
        .enumerate()
        .map(|(k, t)| {
            let mut p = *t;
            p.translation.vector *= 1.3;
            BaKeyframe {
                pose_cw: p,
                fixed: k == 0,
            }
        })
        .collect();
    let mut pts: Vec<Vector3<f64>> = s.points.iter().map(|p| p * 1.3).collect();
    // Perturb one free pose; BA must pull it back to the scaled solution.
    kfs[2].pose_cw =
        se3::exp(&Vector6::new(0.02, -0.01, 0.01, 0.005, 0.0, -0.004)) * kfs[2].pose_cw;
    let rep = local_bundle_adjust(
        &cam(),
        &mut kfs,
        &mut pts,
        &s.obs,
        &LocalBaParams::default(),
    );
    assert!(rep.final_cost < 1e-3, "{rep:?}");
    assert!(rep.outliers.is_empty());
    for (k, t) in kfs.iter().zip(&s.poses) {
        assert!(k.pose_cw.rotation.angle_to(&t.rotation) < 1e-4);
        let ratio = k.pose_cw.translation.vector.norm() / t.translation.vector.norm().max(1e-12);
        if t.translation.vector.norm() > 1e-9 {
            assert!((ratio - 1.3).abs() < 0.02, "translation ratio {ratio}");
        }
    }
}

#[test]
fn out_of_range_observations_are_outliers_not_panics() {
    let s = scene(3, 50, 0.5, 41);
    let (mut kfs, mut pts) = perturb(&s, 2, 1);
    let mut obs = s.obs.clone();
    obs.push(BaObservation {
        keyframe: 99,
        point: 0,
        pixel: Vector2::zeros(),
        inv_sigma2: 1.0,
    });
    let rep = local_bundle_adjust(&cam(), &mut kfs, &mut pts, &obs, &LocalBaParams::default());
    assert!(rep.outliers.contains(&(obs.len() - 1)));
}
