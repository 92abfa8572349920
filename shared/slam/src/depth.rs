//! A borrowed depth map whose resolution may differ from the image's (network outputs).

use crate::error::SlamError;

/// Depth in metres, row-major, 0 (or non-finite) = invalid. When its size differs from the
/// image, lookups scale image coordinates onto it (nearest sample), so a 224×224 network output
/// serves a 640×480 frame directly.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    data: &'a [f32],
    width: usize,
    height: usize,
}

impl<'a> DepthView<'a> {
    /// Wraps `data` (`width × height` values); errors when the length does not match.
    pub fn new(data: &'a [f32], width: usize, height: usize) -> Result<Self, SlamError> {
        if width == 0 || height == 0 || data.len() != width * height {
            return Err(SlamError::DepthSize {
                width,
                height,
                len: data.len(),
            });
        }
        Ok(Self {
            data,
            width,
            height,
        })
    }

    /// Width in samples.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in samples.
    pub fn height(&self) -> usize {
        self.height
    }

    /// True when at least one sample is a valid depth (finite and positive). Stops at the first
    /// one, so it is cheap on a normal map; used to tell an empty (all-zero) map from a scene
    /// the tracker cannot use.
    pub fn has_valid(&self) -> bool {
        self.data.iter().any(|d| d.is_finite() && *d > 0.0)
    }

    /// Depth at image pixel (u, v) of an image `img_w × img_h`; `None` if invalid or outside.
    #[inline]
    pub fn at(&self, u: f32, v: f32, img_w: usize, img_h: usize) -> Option<f32> {
        let x = ((u + 0.5) * self.width as f32 / img_w as f32 - 0.5).round();
        let y = ((v + 0.5) * self.height as f32 / img_h as f32 - 0.5).round();
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x, y) = (x as usize, y as usize);
        if x >= self.width || y >= self.height {
            return None;
        }
        let d = self.data[y * self.width + x];
        (d.is_finite() && d > 0.0).then_some(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookup_scales_and_rejects_invalid() {
        let mut data = vec![1.0f32; 4 * 2];
        data[3] = 0.0;
        data[4] = f32::NAN;
        let d = DepthView::new(&data, 4, 2).unwrap();
        assert_eq!(d.at(0.0, 0.0, 8, 4), Some(1.0));
        assert_eq!(d.at(7.0, 0.0, 8, 4), None); // sample (3,0) is 0
        assert_eq!(d.at(0.0, 3.0, 8, 4), None); // sample (0,1) is NaN
        assert_eq!(d.at(-3.0, 0.0, 8, 4), None);
        assert!(DepthView::new(&data, 3, 3).is_err());
        assert!(d.has_valid());
        let empty = [0.0f32, f32::NAN, -1.0, 0.0];
        assert!(!DepthView::new(&empty, 2, 2).unwrap().has_valid());
    }
}
