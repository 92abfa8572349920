//! Image and depth-PNG decoding into caller-owned, reusable buffers.

use crate::frame::{OutputFormat, PixelFormat};
use image::{ColorType, ImageDecoder, ImageReader};
use std::io::{Cursor, Read};
use std::path::Path;

/// Reusable decode state: the raw file bytes and a conversion scratch buffer.
///
/// Keeping one `Decoder` per source means the per-frame path only allocates when an image is
/// larger than any seen before.
#[derive(Debug, Default)]
pub struct Decoder {
    file: Vec<u8>,
    scratch: Vec<u8>,
}

/// Size and layout of a decoded image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decoded {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Layout written to the output buffer.
    pub format: PixelFormat,
}

impl Decoder {
    /// Reads `path` into the internal file buffer.
    fn load(&mut self, path: &Path) -> Result<(), String> {
        self.file.clear();
        let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
        f.read_to_end(&mut self.file).map_err(|e| e.to_string())?;
        Ok(())
    }

    /// Decodes a PNG or JPEG image at `path` into `out` in the requested format.
    ///
    /// Truncated JPEGs (no end-of-image marker) are rejected rather than returned half grey.
    pub fn decode_image(
        &mut self,
        path: &Path,
        want: OutputFormat,
        out: &mut Vec<u8>,
    ) -> Result<Decoded, String> {
        self.load(path)?;
        decode_bytes(&self.file, &mut self.scratch, want, out)
    }

    /// Decodes a PNG or JPEG image held in memory (e.g. an MJPEG camera frame) into `out` in
    /// the requested format; as [`Self::decode_image`] otherwise.
    pub fn decode_image_bytes(
        &mut self,
        bytes: &[u8],
        want: OutputFormat,
        out: &mut Vec<u8>,
    ) -> Result<Decoded, String> {
        decode_bytes(bytes, &mut self.scratch, want, out)
    }

    /// Decodes a 16-bit single-channel PNG at `path` into metres (`value / factor`, 0 stays 0).
    pub fn decode_depth_png(
        &mut self,
        path: &Path,
        factor: f64,
        out: &mut Vec<f32>,
    ) -> Result<(u32, u32), String> {
        self.load(path)?;
        let reader = ImageReader::new(Cursor::new(&self.file[..]))
            .with_guessed_format()
            .map_err(|e| e.to_string())?;
        let decoder = reader.into_decoder().map_err(|e| e.to_string())?;
        let (width, height) = decoder.dimensions();
        if decoder.color_type() != ColorType::L16 {
            return Err(format!(
                "depth PNG must be 16-bit greyscale, found {:?}",
                decoder.color_type()
            ));
        }
        self.scratch.resize(decoder.total_bytes() as usize, 0);
        decoder
            .read_image(&mut self.scratch)
            .map_err(|e| e.to_string())?;
        let inv = (1.0 / factor) as f32;
        out.clear();
        out.extend(self.scratch.chunks_exact(2).map(|b| {
            let v = u16::from_ne_bytes([b[0], b[1]]);
            v as f32 * inv
        }));
        Ok((width, height))
    }
}

/// Decodes `bytes` (PNG or JPEG) into `out` in format `want`; `scratch` holds a conversion.
fn decode_bytes(
    bytes: &[u8],
    scratch: &mut Vec<u8>,
    want: OutputFormat,
    out: &mut Vec<u8>,
) -> Result<Decoded, String> {
    check_jpeg_complete(bytes)?;
    let reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| e.to_string())?;
    let decoder = reader.into_decoder().map_err(|e| e.to_string())?;
    let (width, height) = decoder.dimensions();
    let color = decoder.color_type();
    let n = width as usize * height as usize;
    let native = match color {
        ColorType::L8 | ColorType::La8 | ColorType::L16 | ColorType::La16 => PixelFormat::Gray8,
        _ => PixelFormat::Rgb8,
    };
    let format = match want {
        OutputFormat::Native => native,
        OutputFormat::Gray8 => PixelFormat::Gray8,
        OutputFormat::Rgb8 => PixelFormat::Rgb8,
    };
    out.resize(n * format.bytes_per_pixel(), 0);
    let direct = matches!(
        (color, format),
        (ColorType::L8, PixelFormat::Gray8) | (ColorType::Rgb8, PixelFormat::Rgb8)
    );
    if direct {
        decoder.read_image(out).map_err(|e| e.to_string())?;
    } else {
        scratch.resize(decoder.total_bytes() as usize, 0);
        decoder.read_image(scratch).map_err(|e| e.to_string())?;
        convert(scratch, color, format, out)?;
    }
    Ok(Decoded {
        width,
        height,
        format,
    })
}

/// Rejects a JPEG whose data does not end in the EOI marker (FF D9), ignoring trailing zeros.
fn check_jpeg_complete(bytes: &[u8]) -> Result<(), String> {
    if bytes.len() < 2 || bytes[0] != 0xFF || bytes[1] != 0xD8 {
        return Ok(()); // not a JPEG
    }
    let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    if end >= 4 && bytes[end - 2] == 0xFF && bytes[end - 1] == 0xD9 {
        Ok(())
    } else {
        Err(format!(
            "truncated JPEG ({} bytes, no end-of-image marker)",
            bytes.len()
        ))
    }
}

/// BT.601 luma in integer arithmetic.
#[inline]
fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8
}

/// Converts decoded pixels of `color` into `format` (`out` already sized).
fn convert(
    src: &[u8],
    color: ColorType,
    format: PixelFormat,
    out: &mut [u8],
) -> Result<(), String> {
    let channels = color.channel_count() as usize;
    let bytes_per_channel = color.bytes_per_pixel() as usize / channels;
    // For 16-bit data take the most significant byte (native-endian u16 samples).
    let sample = |px: &[u8], c: usize| -> u8 {
        if bytes_per_channel == 2 {
            (u16::from_ne_bytes([px[2 * c], px[2 * c + 1]]) >> 8) as u8
        } else {
            px[c]
        }
    };
    let gray_src = channels <= 2;
    let bpp = channels * bytes_per_channel;
    if !matches!(bytes_per_channel, 1 | 2) || src.len() < out.len() / format.bytes_per_pixel() * bpp
    {
        return Err(format!("unsupported colour type {color:?}"));
    }
    match format {
        PixelFormat::Gray8 => {
            for (o, px) in out.iter_mut().zip(src.chunks_exact(bpp)) {
                *o = if gray_src {
                    sample(px, 0)
                } else {
                    luma(sample(px, 0), sample(px, 1), sample(px, 2))
                };
            }
        }
        PixelFormat::Rgb8 => {
            for (o, px) in out.chunks_exact_mut(3).zip(src.chunks_exact(bpp)) {
                if gray_src {
                    o.fill(sample(px, 0));
                } else {
                    o[0] = sample(px, 0);
                    o[1] = sample(px, 1);
                    o[2] = sample(px, 2);
                }
            }
        }
    }
    Ok(())
}

/// Writes a depth map in metres as a 16-bit greyscale PNG storing `round(metres × scale)`.
///
/// This is the prediction format `sol eval depth --pred` reads (scale 5000, file named by the
/// dataset timestamp). Non-finite or non-positive depths become 0 (= no depth); values beyond
/// the u16 range saturate at 65535.
pub fn write_depth_png(
    path: &Path,
    width: u32,
    height: u32,
    depth_m: &[f32],
    scale: f64,
    scratch: &mut Vec<u8>,
) -> Result<(), crate::DatasetError> {
    use image::ImageEncoder;
    let err = |reason: String| crate::DatasetError::Write {
        path: path.to_path_buf(),
        reason,
    };
    let n = width as usize * height as usize;
    if depth_m.len() != n {
        return Err(err(format!(
            "depth has {} values for a {width}×{height} image",
            depth_m.len()
        )));
    }
    scratch.clear();
    scratch.reserve(2 * n);
    for &d in depth_m {
        let v = if d.is_finite() && d > 0.0 {
            (d as f64 * scale).round().min(65535.0) as u16
        } else {
            0
        };
        scratch.extend_from_slice(&v.to_ne_bytes());
    }
    let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let enc = image::codecs::png::PngEncoder::new(std::io::BufWriter::new(file));
    enc.write_image(scratch, width, height, image::ExtendedColorType::L16)
        .map_err(|e| err(e.to_string()))
}

/// Reads the pixel size of an image from its header without decoding it.
pub fn image_dimensions(path: &Path) -> Result<(u32, u32), String> {
    ImageReader::open(path)
        .map_err(|e| e.to_string())?
        .with_guessed_format()
        .map_err(|e| e.to_string())?
        .into_dimensions()
        .map_err(|e| e.to_string())
}
