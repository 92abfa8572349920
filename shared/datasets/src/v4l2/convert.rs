//! Pixel conversions of camera formats into sol's frames: packed YUYV 4:2:2 (BT.601,
//! limited range, as UVC cameras send it) to RGB or grey. MJPEG frames go through
//! [`crate::Decoder::decode_image_bytes`].

use crate::frame::PixelFormat;

#[inline]
fn clip(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// Full-range luma of a limited-range Y' (16..235 → 0..255).
#[inline]
fn expand_luma(y: u8) -> i32 {
    298 * (i32::from(y) - 16)
}

/// BT.601 limited-range Y'CbCr to RGB (integer form of R = 1.164(Y−16) + 1.596(V−128), …).
#[inline]
fn rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = expand_luma(y);
    let (d, e) = (i32::from(u) - 128, i32::from(v) - 128);
    [
        clip((c + 409 * e + 128) >> 8),
        clip((c - 100 * d - 208 * e + 128) >> 8),
        clip((c + 516 * d + 128) >> 8),
    ]
}

/// Converts a YUYV frame of `width × height` (rows of `stride` bytes, ≥ 2·width) into `out`
/// as `format`, packed. `Err` names the sizes when `src` is too short or the width is odd.
pub fn yuyv_to(
    src: &[u8],
    width: u32,
    height: u32,
    stride: usize,
    format: PixelFormat,
    out: &mut Vec<u8>,
) -> Result<(), String> {
    let (w, h) = (width as usize, height as usize);
    let row = 2 * w;
    let stride = stride.max(row);
    if w % 2 != 0 {
        return Err(format!("YUYV needs an even width, got {w}"));
    }
    let need = stride * h.saturating_sub(1) + row;
    if h == 0 || src.len() < need {
        return Err(format!(
            "YUYV frame of {} bytes, {w}×{h} needs {need}",
            src.len()
        ));
    }
    out.clear();
    out.reserve(w * h * format.bytes_per_pixel());
    for r in 0..h {
        let line = &src[r * stride..r * stride + row];
        for q in line.chunks_exact(4) {
            let (y0, u, y1, v) = (q[0], q[1], q[2], q[3]);
            match format {
                PixelFormat::Gray8 => {
                    out.push(clip((expand_luma(y0) + 128) >> 8));
                    out.push(clip((expand_luma(y1) + 128) >> 8));
                }
                PixelFormat::Rgb8 => {
                    out.extend_from_slice(&rgb(y0, u, v));
                    out.extend_from_slice(&rgb(y1, u, v));
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_reference_colours_convert_to_rgb_and_grey() {
        // Black, white, and the BT.601 limited-range codes of pure red and blue.
        let px = [
            (16, 128, 128, [0, 0, 0]),
            (235, 128, 128, [255, 255, 255]),
            (81, 90, 240, [255, 0, 0]),
            (41, 240, 110, [0, 0, 255]),
        ];
        for (y, u, v, want) in px {
            let got = rgb(y, u, v);
            for (g, w) in got.iter().zip(want) {
                assert!(
                    (i32::from(*g) - w).abs() <= 2,
                    "{y} {u} {v}: {got:?} vs {want:?}"
                );
            }
        }
        // Two pixels of one macropixel share U and V; rows may carry padding.
        let src = [235, 128, 16, 128, 0, 0, 81, 90, 81, 240, 0, 0];
        let mut out = Vec::new();
        yuyv_to(&src, 2, 2, 6, PixelFormat::Rgb8, &mut out).unwrap();
        assert_eq!(out.len(), 12);
        assert_eq!(&out[..6], &[255, 255, 255, 0, 0, 0]);
        assert!(out[6] >= 253 && out[7] <= 2 && out[8] <= 2, "{out:?}");
        yuyv_to(&src, 2, 2, 6, PixelFormat::Gray8, &mut out).unwrap();
        assert_eq!(&out[..2], &[255, 0]);
        assert_eq!(out.len(), 4);
    }

    #[test]
    fn short_or_odd_frames_are_errors_not_panics() {
        let mut out = Vec::new();
        let e = yuyv_to(&[0; 10], 4, 2, 8, PixelFormat::Rgb8, &mut out).unwrap_err();
        assert!(e.contains("10 bytes") && e.contains("16"), "{e}");
        assert!(yuyv_to(&[0; 64], 3, 2, 6, PixelFormat::Rgb8, &mut out).is_err());
        assert!(yuyv_to(&[], 2, 0, 4, PixelFormat::Gray8, &mut out).is_err());
    }
}
