//! Separable 7×7 Gaussian smoothing with integer arithmetic (two passes, 8-bit weights
//! summing to 256, rounded to u8 after each pass). Written over equal-length slices so the
//! compiler vectorises both passes into u16 lanes.

/// Integer 7-tap Gaussian weights for `sigma`, summing to exactly 256 (the rounding residue
/// goes to the centre tap).
pub(crate) fn kernel(sigma: f32) -> [u16; 7] {
    let s = sigma as f64;
    let g: Vec<f64> = (0..7)
        .map(|i| {
            let x = i as f64 - 3.0;
            (-x * x / (2.0 * s * s)).exp()
        })
        .collect();
    let total: f64 = g.iter().sum();
    let mut k = [0u16; 7];
    for i in 0..3 {
        let w = (g[i] / total * 256.0).round() as u16;
        k[i] = w;
        k[6 - i] = w;
    }
    k[3] = 256 - 2 * (k[0] + k[1] + k[2]);
    k
}

/// Horizontal pass on one row: `dst[x] = round(Σ k[j] src[x + j - 3] / 256)` for
/// `x ∈ [3, len - 3)`; the outer three pixels on each side are copied.
#[inline(always)]
pub(crate) fn row_pass(src: &[u8], dst: &mut [u8], k: &[u16; 7]) {
    let n = src.len().min(dst.len());
    if n < 7 {
        dst[..n].copy_from_slice(&src[..n]);
        return;
    }
    let m = n - 6;
    let (a0, a1, a2, a3) = (&src[0..m], &src[1..m + 1], &src[2..m + 2], &src[3..m + 3]);
    let (a4, a5, a6) = (&src[4..m + 4], &src[5..m + 5], &src[6..m + 6]);
    let out = &mut dst[3..m + 3];
    for i in 0..m {
        let s = k[0] * (a0[i] as u16 + a6[i] as u16)
            + k[1] * (a1[i] as u16 + a5[i] as u16)
            + k[2] * (a2[i] as u16 + a4[i] as u16)
            + k[3] * a3[i] as u16;
        out[i] = ((s + 128) >> 8) as u8;
    }
    dst[..3].copy_from_slice(&src[..3]);
    dst[n - 3..n].copy_from_slice(&src[n - 3..n]);
}

/// Vertical pass: `out[x] = round(Σ k[j] rows[j][x] / 256)` over seven source rows.
#[inline(always)]
pub(crate) fn column_pass(rows: [&[u8]; 7], out: &mut [u8], k: &[u16; 7]) {
    let n = rows
        .iter()
        .map(|r| r.len())
        .min()
        .unwrap_or(0)
        .min(out.len());
    let [r0, r1, r2, r3, r4, r5, r6] = rows.map(|r| &r[..n]);
    let out = &mut out[..n];
    for i in 0..n {
        let s = k[0] * (r0[i] as u16 + r6[i] as u16)
            + k[1] * (r1[i] as u16 + r5[i] as u16)
            + k[2] * (r2[i] as u16 + r4[i] as u16)
            + k[3] * r3[i] as u16;
        out[i] = ((s + 128) >> 8) as u8;
    }
}
