use super::*;
use crate::optim::epnp::{epnp, EpnpScratch};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use sol_geometry::se3;

fn cam() -> PinholeCamera {
    PinholeCamera::new(525.0, 525.0, 319.5, 239.5, 640, 480).unwrap()
}

fn truth() -> Isometry3<f64> {
    se3::exp(&nalgebra::Vector6::new(0.4, -0.2, 0.3, 0.3, -0.5, 0.2))
}

/// `n` points in front of a camera at `truth` (depth 1–6 m), observed with level-scaled pixel
/// noise `sigma`; the first `n_out` get a random pixel instead.
fn scene(n: usize, n_out: usize, sigma: f64, seed: u64) -> Vec<PoseObservation> {
    let cam = cam();
    let truth = truth();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma.max(1e-12)).unwrap();
    let inv = truth.inverse();
    (0..n)
        .map(|i| {
            let u = rng.random_range(0.0..640.0);
            let v = rng.random_range(0.0..480.0);
            let z = rng.random_range(1.0..6.0);
            let pw = inv * cam.unproject(u, v, z);
            let level = rng.random_range(0..4);
            let s = 1.2f64.powi(level);
            let pixel = if i < n_out {
                Vector2::new(rng.random_range(0.0..640.0), rng.random_range(0.0..480.0))
            } else {
                Vector2::new(u, v)
                    + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)) * s
            };
            PoseObservation {
                point_world: pw.coords,
                pixel,
                inv_sigma2: 1.0 / (s * s),
                depth: 0.0,
            }
        })
        .collect()
}

fn errors(pose: &Isometry3<f64>) -> (f64, f64) {
    let e = se3::log(&(pose * truth().inverse()));
    (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm())
}

fn normalized(obs: &[PoseObservation]) -> (Vec<Vector3<f64>>, Vec<Vector2<f64>>) {
    let c = cam();
    let w = obs.iter().map(|o| o.point_world).collect();
    let n = obs
        .iter()
        .map(|o| Vector2::new((o.pixel.x - c.cx) / c.fx, (o.pixel.y - c.cy) / c.fy))
        .collect();
    (w, n)
}

#[test]
fn epnp_is_exact_without_noise_for_5_6_and_many_points() {
    for n in [5, 6, 50] {
        let obs = scene(n, 0, 0.0, 11 + n as u64);
        let (w, uv) = normalized(&obs);
        let pose = epnp(&w, &uv, &mut EpnpScratch::default()).unwrap();
        let (t, r) = errors(&pose);
        assert!(t < 1e-5 && r < 1e-5, "n {n}: translation {t}, rotation {r}");
    }
}

#[test]
fn epnp_refuses_too_few_points() {
    let obs = scene(3, 0, 0.0, 1);
    let (w, uv) = normalized(&obs);
    assert!(epnp(&w, &uv, &mut EpnpScratch::default()).is_none());
}

#[test]
fn ransac_recovers_the_pose_with_40_percent_outliers() {
    let obs = scene(300, 120, 1.0, 5);
    let mut outlier = vec![false; obs.len()];
    let mut scratch = PnpScratch::default();
    let r = solve_pnp_ransac(
        &cam(),
        &obs,
        &PnpParams::default(),
        &mut scratch,
        &mut outlier,
    )
    .unwrap();
    let (t, rot) = errors(&r.pose_cw);
    assert!(t < 0.02, "translation error {t} m");
    assert!(rot < 0.005, "rotation error {rot} rad");
    let flagged = outlier[..120].iter().filter(|&&o| o).count();
    assert!(flagged >= 110, "only {flagged} of 120 outliers rejected");
    let kept = outlier[120..].iter().filter(|&&o| !o).count();
    assert!(kept >= 160, "only {kept} of 180 inliers kept");
    assert!(r.rmse_px < 2.5, "inlier rmse {} px", r.rmse_px);
    assert!(r.iterations < PnpParams::default().max_iterations);
}

#[test]
fn ransac_is_deterministic() {
    let obs = scene(200, 80, 1.0, 9);
    let run = || {
        let mut outlier = vec![false; obs.len()];
        solve_pnp_ransac(
            &cam(),
            &obs,
            &PnpParams::default(),
            &mut PnpScratch::default(),
            &mut outlier,
        )
        .map(|r| (r, outlier))
    };
    assert_eq!(run(), run());
}

#[test]
fn ransac_refuses_a_pose_on_too_few_inliers() {
    // 12 good correspondences among 100 random ones: below the 15-inlier floor.
    let mut obs = scene(100, 100, 1.0, 3);
    obs.extend(scene(12, 0, 0.5, 4));
    let mut outlier = vec![false; obs.len()];
    let r = solve_pnp_ransac(
        &cam(),
        &obs,
        &PnpParams::default(),
        &mut PnpScratch::default(),
        &mut outlier,
    );
    assert!(r.is_none(), "accepted {r:?}");
}

#[test]
fn adaptive_iterations_follow_the_inlier_ratio() {
    assert_eq!(adaptive_iterations(1.0, 5, 0.99), 1);
    let k = adaptive_iterations(0.6, 5, 0.99);
    assert!((55..=58).contains(&k), "{k}");
    assert_eq!(adaptive_iterations(0.0, 5, 0.99), usize::MAX);
}
