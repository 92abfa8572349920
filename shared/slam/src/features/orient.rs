//! Keypoint orientation by the intensity centroid over a disc of radius [`HALF_PATCH`].

/// Radius of the orientation disc (px).
pub(crate) const HALF_PATCH: usize = 15;

/// Half-widths of the disc's rows (`umax[v]` for `|v| ≤ 15`), built as ORB-SLAM does so the
/// disc is symmetric under transposition.
pub(crate) fn disc_half_widths() -> [i32; HALF_PATCH + 1] {
    let hp = HALF_PATCH as f64;
    let vmax = (hp * std::f64::consts::SQRT_2 / 2.0 + 1.0).floor() as usize;
    let vmin = (hp * std::f64::consts::SQRT_2 / 2.0).ceil() as usize;
    let mut umax = [0i32; HALF_PATCH + 1];
    for (v, u) in umax.iter_mut().enumerate().take(vmax + 1) {
        *u = (hp * hp - (v * v) as f64).sqrt().round() as i32;
    }
    let mut v0 = 0usize;
    for v in (vmin..=HALF_PATCH).rev() {
        while umax[v0] == umax[v0 + 1] {
            v0 += 1;
        }
        umax[v] = v0 as i32;
        v0 += 1;
    }
    umax
}

/// Angle (degrees, `[0, 360)`) of the vector from pixel `c` to the intensity centroid of the
/// disc around it, in image axes (x right, y down). Uses AVX2 when the CPU has it (integer
/// sums: same result).
#[inline]
pub(crate) fn ic_angle(img: &[u8], c: usize, stride: usize, umax: &[i32; HALF_PATCH + 1]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected at run time.
        return unsafe { ic_angle_avx2(img, c, stride, umax) };
    }
    ic_angle_generic(img, c, stride, umax)
}

/// [`ic_angle_generic`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn ic_angle_avx2(img: &[u8], c: usize, stride: usize, umax: &[i32; HALF_PATCH + 1]) -> f32 {
    ic_angle_generic(img, c, stride, umax)
}

/// Portable body of [`ic_angle`].
#[inline(always)]
fn ic_angle_generic(img: &[u8], c: usize, stride: usize, umax: &[i32; HALF_PATCH + 1]) -> f32 {
    let r = HALF_PATCH;
    let mut m10: i32 = 0;
    let mut m01: i32 = 0;
    let centre = &img[c - r..=c + r];
    for (u, &p) in centre.iter().enumerate() {
        m10 += (u as i32 - r as i32) * p as i32;
    }
    for v in 1..=r {
        let d = umax[v] as usize;
        let up = &img[c - v * stride - d..=c - v * stride + d];
        let down = &img[c + v * stride - d..=c + v * stride + d];
        let mut vsum: i32 = 0;
        for (i, (&a, &b)) in down.iter().zip(up).enumerate() {
            let (a, b) = (a as i32, b as i32);
            vsum += a - b;
            m10 += (i as i32 - d as i32) * (a + b);
        }
        m01 += v as i32 * vsum;
    }
    let a = (m01 as f32).atan2(m10 as f32).to_degrees();
    if a < 0.0 {
        a + 360.0
    } else if a >= 360.0 {
        a - 360.0
    } else {
        a
    }
}
