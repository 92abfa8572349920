//! Stand-in for the SLAM's 2-D matches while `sol-slam` keyframe events are not wired here:
//! corners of the target image (best Shi-Tomasi response per 16×16 cell) searched along their
//! epipolar line in the source image with the *dataset's ground-truth* relative pose, by 7×7
//! NCC over inverse depth. No dataset depth is used; the match pixels are then triangulated by
//! `sol-adapt` exactly as SLAM matches would be.

use nalgebra::{Isometry3, Point3};
use sol_adapt::sdd::PixelMatch;
use sol_geometry::camera::PinholeCamera;

/// Search parameters.
#[derive(Debug, Clone, Copy)]
pub struct MatchParams {
    /// Corner cell size (pixels).
    pub cell: usize,
    /// Patch half-size (3 → 7×7).
    pub half: usize,
    /// Depth search range (metres, GT-pose units).
    pub min_depth: f64,
    /// Depth search range upper end.
    pub max_depth: f64,
    /// Coarse inverse-depth samples.
    pub steps: usize,
    /// Minimum NCC of an accepted match.
    pub min_ncc: f64,
    /// The best NCC must beat any other peak (outside ±2 steps) by this much.
    pub margin: f64,
    /// Minimum Shi-Tomasi response of a corner.
    pub min_corner: f64,
}

impl Default for MatchParams {
    fn default() -> Self {
        Self {
            cell: 16,
            half: 3,
            min_depth: 0.3,
            max_depth: 8.0,
            steps: 128,
            min_ncc: 0.9,
            margin: 0.05,
            min_corner: 200.0,
        }
    }
}

/// A grey image borrowed as f32.
pub struct Gray<'a> {
    /// Pixels, row-major.
    pub data: &'a [f32],
    /// Width.
    pub w: usize,
    /// Height.
    pub h: usize,
}

impl Gray<'_> {
    fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.w + x]
    }
}

/// Shi-Tomasi corners: the best pixel of each cell above `min_corner`.
fn corners(img: &Gray<'_>, p: &MatchParams) -> Vec<(usize, usize)> {
    let m = p.half + 2;
    let mut out = Vec::new();
    for cy in (m..img.h - m).step_by(p.cell) {
        for cx in (m..img.w - m).step_by(p.cell) {
            let mut best = (p.min_corner, None);
            for y in cy..(cy + p.cell).min(img.h - m) {
                for x in cx..(cx + p.cell).min(img.w - m) {
                    let s = min_eig(img, x, y);
                    if s > best.0 {
                        best = (s, Some((x, y)));
                    }
                }
            }
            if let Some(c) = best.1 {
                out.push(c);
            }
        }
    }
    out
}

/// Smaller eigenvalue of the 3×3 structure tensor (central differences).
fn min_eig(img: &Gray<'_>, x: usize, y: usize) -> f64 {
    let (mut a, mut b, mut c) = (0f64, 0f64, 0f64);
    for yy in y - 1..=y + 1 {
        for xx in x - 1..=x + 1 {
            let gx = 0.5 * (img.at(xx + 1, yy) - img.at(xx - 1, yy)) as f64;
            let gy = 0.5 * (img.at(xx, yy + 1) - img.at(xx, yy - 1)) as f64;
            a += gx * gx;
            b += gx * gy;
            c += gy * gy;
        }
    }
    let tr = 0.5 * (a + c);
    tr - (0.25 * (a - c) * (a - c) + b * b).sqrt()
}

/// NCC of the patches around (x0, y0) in `a` and (x1, y1) in `b`.
fn ncc(a: &Gray<'_>, x0: usize, y0: usize, b: &Gray<'_>, x1: usize, y1: usize, half: usize) -> f64 {
    let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0f64, 0f64, 0f64, 0f64, 0f64);
    let n = ((2 * half + 1) * (2 * half + 1)) as f64;
    for dy in 0..=2 * half {
        for dx in 0..=2 * half {
            let va = a.at(x0 + dx - half, y0 + dy - half) as f64;
            let vb = b.at(x1 + dx - half, y1 + dy - half) as f64;
            sa += va;
            sb += vb;
            saa += va * va;
            sbb += vb * vb;
            sab += va * vb;
        }
    }
    let cov = sab - sa * sb / n;
    let var = (saa - sa * sa / n) * (sbb - sb * sb / n);
    if var <= 1e-9 {
        return -1.0;
    }
    cov / var.sqrt()
}

/// Matches corners of `tgt` into `src` along epipolar lines; pixel coordinates are in `cam`.
pub fn epipolar_matches(
    cam: &PinholeCamera,
    tgt: &Gray<'_>,
    src: &Gray<'_>,
    t_s_from_t: &Isometry3<f64>,
    p: &MatchParams,
) -> Vec<PixelMatch> {
    let (inv_lo, inv_hi) = (1.0 / p.max_depth, 1.0 / p.min_depth);
    let m = p.half as f64 + 1.0;
    let project = |u: usize, v: usize, inv: f64| -> Option<(f64, f64)> {
        let x = t_s_from_t * Point3::from(cam.ray(u as f64, v as f64) / inv);
        let q = cam.project(&x)?;
        let inside = q.x >= m && q.y >= m && q.x < src.w as f64 - m && q.y < src.h as f64 - m;
        inside.then_some((q.x, q.y))
    };
    let score = |u: usize, v: usize, inv: f64| -> f64 {
        project(u, v, inv).map_or(-2.0, |(qx, qy)| {
            ncc(
                tgt,
                u,
                v,
                src,
                qx.round() as usize,
                qy.round() as usize,
                p.half,
            )
        })
    };
    let mut out = Vec::new();
    for (u, v) in corners(tgt, p) {
        let step = (inv_hi - inv_lo) / (p.steps - 1) as f64;
        let scores: Vec<f64> = (0..p.steps)
            .map(|i| score(u, v, inv_lo + step * i as f64))
            .collect();
        let (bi, best) =
            scores.iter().enumerate().fold(
                (0, -2.0),
                |acc, (i, &s)| if s > acc.1 { (i, s) } else { acc },
            );
        let rival = scores
            .iter()
            .enumerate()
            .filter(|(i, _)| i.abs_diff(bi) > 2)
            .map(|(_, &s)| s)
            .fold(-2.0, f64::max);
        if best < p.min_ncc || rival > best - p.margin {
            continue;
        }
        // Refine in 1/8 steps around the coarse peak.
        let centre = inv_lo + step * bi as f64;
        let (mut inv_best, mut s_best) = (centre, best);
        for k in -8i32..=8 {
            let inv = centre + step * k as f64 / 8.0;
            if inv <= 0.0 {
                continue;
            }
            let s = score(u, v, inv);
            if s > s_best {
                (inv_best, s_best) = (inv, s);
            }
        }
        if let Some((qx, qy)) = project(u, v, inv_best) {
            out.push(PixelMatch {
                u_kf: u as f32,
                v_kf: v as f32,
                u_nb: qx as f32,
                v_nb: qy as f32,
            });
        }
    }
    out
}
