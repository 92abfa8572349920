//! Shared fixtures of the unit tests: a toy trainable depth model and a textured plane.

use crate::adapter::TrainableDepth;
use crate::worker::SnapshotDepth;
use candle_core::{Device, Tensor, Var};
use sol_geometry::camera::PinholeCamera;

pub const W: usize = 32;
pub const H: usize = 24;

/// Depth = exp(c0 + c1·x̂) with x̂ ∈ [−1, 1] across the image: a slanted plane.
pub struct Slant {
    c: Var,
    xs: Tensor,
}

impl Slant {
    pub fn new(c1: f32) -> Self {
        let xs: Vec<f32> = (0..H * W)
            .map(|i| 2.0 * (i % W) as f32 / (W - 1) as f32 - 1.0)
            .collect();
        Self {
            c: Var::from_vec(vec![0.5f32, c1], 2, &Device::Cpu).unwrap(),
            xs: Tensor::from_vec(xs, (1, 1, H, W), &Device::Cpu).unwrap(),
        }
    }
    pub fn c1(&self) -> f32 {
        self.c.as_tensor().to_vec1::<f32>().unwrap()[1]
    }
}

impl TrainableDepth for Slant {
    fn forward_train(&self, images: &Tensor) -> candle_core::Result<Tensor> {
        let n = images.dim(0)?;
        let c = self.c.as_tensor();
        let log = self
            .xs
            .broadcast_mul(&c.narrow(0, 1, 1)?.reshape((1, 1, 1, 1))?)?
            .broadcast_add(&c.narrow(0, 0, 1)?.reshape((1, 1, 1, 1))?)?;
        log.exp()?.broadcast_as((n, 1, H, W))?.contiguous()
    }
    fn trainable_vars(&self) -> Vec<Var> {
        vec![self.c.clone()]
    }
}

/// RGB8 texture of the plane Z = 2 seen from a camera at x-offset `cx`.
pub fn render(cam: &PinholeCamera, cx: f64) -> Vec<u8> {
    let mut v = vec![0u8; 3 * H * W];
    for y in 0..H {
        for x in 0..W {
            let r = cam.ray(x as f64, y as f64) * 2.0;
            let (xw, yw) = (cx + r.x, r.y);
            for c in 0..3 {
                let s = 0.5 + 0.35 * (3.0 * xw + c as f64).sin() * (2.3 * yw + 0.4).cos();
                v[3 * (y * W + x) + c] = (s * 255.0) as u8;
            }
        }
    }
    v
}

impl SnapshotDepth for Slant {
    type Snapshot = Vec<f32>;
    fn snapshot(&self) -> candle_core::Result<Vec<f32>> {
        self.c.as_tensor().to_vec1::<f32>()
    }
}

/// Matches of a grid of keyframe pixels on the plane Z = 2, keyframe camera at x = `tx`,
/// neighbour at the origin.
pub fn plane_matches(cam: &PinholeCamera, tx: f64) -> Vec<crate::sdd::PixelMatch> {
    let mut matches = Vec::new();
    for y in (2..H).step_by(4) {
        for x in (2..W).step_by(4) {
            let p = cam.unproject(x as f64, y as f64, 2.0);
            let q = cam
                .project(&nalgebra::Point3::new(p.x + tx, p.y, p.z))
                .unwrap();
            matches.push(crate::sdd::PixelMatch {
                u_kf: x as f32,
                v_kf: y as f32,
                u_nb: q.x as f32,
                v_nb: q.y as f32,
            });
        }
    }
    matches
}
