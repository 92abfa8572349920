//! Lens distortion end to end: images rendered through a strongly distorted camera
//! (EuRoC-like barrel lens, k1 = −0.28) are tracked with RGB-D depth, and the tracked poses are
//! compared with the rendering poses.
//!
//! * with the calibrated lens (keypoints undistorted once per frame) the pose error stays at
//!   millimetres;
//! * with the lens ignored (the same images, the coefficients zeroed) the error is centimetres.
//!
//! Before keypoint undistortion the tracker mixed models (projection search through the lens,
//! pose optimisation on raw pixels with a pinhole) and this test failed on the first case.
//! Only the public API is used.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use sol_geometry::{Distortion, PinholeCamera};
use sol_slam::features::GrayImageView;
use sol_slam::{DepthView, Tracker, TrackerParams};

const W: u32 = 640;
const H: u32 = 480;
const FRAMES: usize = 30;
/// The textured wall is the plane Z = WALL_Z of the world (= first camera) frame.
const WALL_Z: f64 = 2.0;

fn lens() -> Distortion {
    Distortion {
        k1: -0.2834,
        k2: 0.0740,
        p1: 1.9e-4,
        p2: 1.8e-5,
        k3: 0.0,
    }
}

fn camera() -> PinholeCamera {
    PinholeCamera::new(460.0, 458.0, 321.0, 243.0, W, H)
        .unwrap()
        .with_distortion(lens())
}

/// Camera-to-world pose of frame `k`: sideways and upward drift with a slow pan.
fn truth(k: usize) -> Isometry3<f64> {
    let t = k as f64;
    Isometry3::from_parts(
        Translation3::new(0.012 * t, -0.004 * t, 0.006 * t),
        UnitQuaternion::from_euler_angles(0.001 * t, -0.004 * t, 0.0005 * t),
    )
}

fn hash(ix: i64, iy: i64, salt: u64) -> u64 {
    let mut z = (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ salt;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Grey level of the wall at world (x, y): random blocks of two sizes (corners for FAST,
/// no repetition for the descriptors).
fn texture(x: f64, y: f64) -> u8 {
    let big = hash((x / 0.045).floor() as i64, (y / 0.045).floor() as i64, 1) % 200;
    let small = hash((x / 0.013).floor() as i64, (y / 0.013).floor() as i64, 2) % 56;
    (big + small) as u8
}

/// Renders frame `k` through the distorted camera: grey image and depth (z, metres).
fn render(cam: &PinholeCamera, k: usize, image: &mut Vec<u8>, depth: &mut Vec<f32>) {
    let pose = truth(k);
    image.clear();
    depth.clear();
    for v in 0..H {
        for u in 0..W {
            let ray_c = cam.ray(u as f64, v as f64);
            let ray_w = pose.rotation * ray_c;
            let s = (WALL_Z - pose.translation.vector.z) / ray_w.z;
            let pw = pose.translation.vector + ray_w * s;
            image.push(texture(pw.x, pw.y));
            depth.push((ray_c.z * s) as f32);
        }
    }
}

/// Tracks the rendered sequence with `tracking_cam`; returns the worst position error (m) and
/// the worst rotation error (degrees) over the frames, and the number of frames without pose.
fn track(tracking_cam: PinholeCamera) -> (f64, f64, usize) {
    let render_cam = camera();
    let params = TrackerParams {
        lockstep: true,
        ..TrackerParams::default()
    };
    let mut tracker = Tracker::new(tracking_cam, params).unwrap();
    let (mut image, mut depth) = (Vec::new(), Vec::new());
    let (mut worst_t, mut worst_r, mut lost) = (0.0f64, 0.0f64, 0usize);
    for k in 0..FRAMES {
        render(&render_cam, k, &mut image, &mut depth);
        let img = GrayImageView::new(&image, W as usize, H as usize).unwrap();
        let d = DepthView::new(&depth, W as usize, H as usize).unwrap();
        let r = tracker
            .track(k as u64, k as f64 / 20.0, &img, Some(&d), None)
            .unwrap();
        let Some(pose) = r.pose else {
            lost += 1;
            continue;
        };
        let err = truth(k).inverse() * pose;
        worst_t = worst_t.max(err.translation.vector.norm());
        worst_r = worst_r.max(err.rotation.angle().to_degrees());
    }
    (worst_t, worst_r, lost)
}

#[test]
fn undistorted_keypoints_give_the_rendered_poses() {
    let (t_on, r_on, lost_on) = track(camera());
    let (t_off, r_off, lost_off) = track(camera().undistorted());
    eprintln!(
        "lens undistorted: worst position error {:.2} mm, rotation {:.3}°, {lost_on} frames \
         without pose; lens ignored: {:.2} mm, {:.3}°, {lost_off} without pose",
        t_on * 1e3,
        r_on,
        t_off * 1e3,
        r_off
    );
    assert_eq!(lost_on, 0, "frames without pose with the lens model");
    assert!(
        t_on < 0.01 && r_on < 0.3,
        "with undistortion: {t_on} m, {r_on}°"
    );
    // Ignoring the lens is measurably worse (documents what the test guards against).
    assert!(
        t_off > 5.0 * t_on.max(1e-3),
        "without: {t_off} m vs {t_on} m"
    );
}

/// The wall renders where the camera model says: a world point projects (through the lens) to
/// a pixel whose rendered depth matches (guards the renderer itself).
#[test]
fn renderer_agrees_with_the_camera_model() {
    let cam = camera();
    let (mut image, mut depth) = (Vec::new(), Vec::new());
    render(&cam, 3, &mut image, &mut depth);
    let pose_cw = truth(3).inverse();
    let pw = Point3::new(0.2, -0.1, WALL_Z);
    let pc = pose_cw * pw;
    let uv = cam.project(&pc).unwrap();
    let (u, v) = (uv.x.round() as usize, uv.y.round() as usize);
    let z = depth[v * W as usize + u] as f64;
    assert!((z - pc.z).abs() < 0.01, "{z} vs {}", pc.z);
    assert!(Vector3::new(pc.x, pc.y, pc.z).norm() > 1.0);
}
