//! Minimal reader for NumPy `.npy` arrays and `.npz` archives (stored or deflate-compressed zip).
//!
//! Only what the datasets need: little-endian `f4`/`f8`/`u2` arrays in C order, returned as `f32`.
//! The archive is parsed through its central directory (zip64 sizes supported), and the member
//! is inflated into a reusable buffer.

use std::path::Path;

/// Reusable buffers for reading `.npz` members.
#[derive(Debug, Default)]
pub struct NpzReader {
    file: Vec<u8>,
    member: Vec<u8>,
}

/// Shape of a 2-D array read by [`NpzReader::read_f32`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape2 {
    /// Rows (image height).
    pub rows: usize,
    /// Columns (image width).
    pub cols: usize,
}

fn u16_at(b: &[u8], o: usize) -> Result<u16, String> {
    b.get(o..o + 2)
        .map(|s| u16::from_le_bytes([s[0], s[1]]))
        .ok_or_else(|| format!("zip structure truncated at byte {o}"))
}

fn u32_at(b: &[u8], o: usize) -> Result<u32, String> {
    b.get(o..o + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        .ok_or_else(|| format!("zip structure truncated at byte {o}"))
}

fn u64_at(b: &[u8], o: usize) -> Result<u64, String> {
    Ok(u32_at(b, o)? as u64 | (u32_at(b, o + 4)? as u64) << 32)
}

/// One central-directory entry: where the member's data is and how it is stored.
struct Member {
    method: u16,
    compressed: usize,
    uncompressed: usize,
    local_offset: usize,
}

/// Finds `name` in the zip central directory of `b`.
fn find_member(b: &[u8], name: &str) -> Result<Member, String> {
    const EOCD: u32 = 0x0605_4b50;
    let min = b.len().saturating_sub(22 + 65_535);
    let eocd = (min..=b.len().saturating_sub(22))
        .rev()
        .find(|&i| u32_at(b, i).ok() == Some(EOCD))
        .ok_or("not a zip archive (no end-of-central-directory record)")?;
    let entries = u16_at(b, eocd + 10)? as usize;
    let mut p = u32_at(b, eocd + 16)? as usize;
    let mut names = Vec::new();
    for _ in 0..entries {
        if u32_at(b, p)? != 0x0201_4b50 {
            return Err("corrupt zip central directory".into());
        }
        let method = u16_at(b, p + 10)?;
        let mut compressed = u32_at(b, p + 20)? as u64;
        let mut uncompressed = u32_at(b, p + 24)? as u64;
        let name_len = u16_at(b, p + 28)? as usize;
        let extra_len = u16_at(b, p + 30)? as usize;
        let comment_len = u16_at(b, p + 32)? as usize;
        let mut local = u32_at(b, p + 42)? as u64;
        let entry_name = b
            .get(p + 46..p + 46 + name_len)
            .ok_or("zip entry name truncated")?;
        let entry_name = String::from_utf8_lossy(entry_name);
        // Zip64 extended information: fields present only for values saturated at 0xFFFFFFFF.
        let mut e = p + 46 + name_len;
        let extra_end = e + extra_len;
        while e + 4 <= extra_end {
            let (id, size) = (u16_at(b, e)?, u16_at(b, e + 2)? as usize);
            if id == 1 {
                let mut q = e + 4;
                for field in [&mut uncompressed, &mut compressed, &mut local] {
                    if *field == 0xFFFF_FFFF && q + 8 <= e + 4 + size {
                        *field = u64_at(b, q)?;
                        q += 8;
                    }
                }
            }
            e += 4 + size;
        }
        if entry_name == name {
            return Ok(Member {
                method,
                compressed: compressed as usize,
                uncompressed: uncompressed as usize,
                local_offset: local as usize,
            });
        }
        names.push(entry_name.into_owned());
        p = extra_end + comment_len;
    }
    Err(format!("archive has no member {name} (members: {names:?})"))
}

impl NpzReader {
    /// Reads the 2-D array `key` (e.g. `velodyne_depth`) of the `.npz` at `path` into `out` as f32.
    pub fn read_f32(
        &mut self,
        path: &Path,
        key: &str,
        out: &mut Vec<f32>,
    ) -> Result<Shape2, String> {
        self.file.clear();
        let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
        std::io::Read::read_to_end(&mut f, &mut self.file).map_err(|e| e.to_string())?;
        let m = find_member(&self.file, &format!("{key}.npy"))?;
        let lo = m.local_offset;
        if u32_at(&self.file, lo)? != 0x0403_4b50 {
            return Err("corrupt zip local header".into());
        }
        let start =
            lo + 30 + u16_at(&self.file, lo + 26)? as usize + u16_at(&self.file, lo + 28)? as usize;
        let data = self
            .file
            .get(start..start + m.compressed)
            .ok_or("zip member data truncated")?;
        self.member.resize(m.uncompressed, 0);
        match m.method {
            0 => self.member.copy_from_slice(
                data.get(..m.uncompressed)
                    .ok_or("stored member truncated")?,
            ),
            8 => {
                let n = miniz_oxide::inflate::decompress_slice_iter_to_slice(
                    &mut self.member,
                    std::iter::once(data),
                    false,
                    true,
                )
                .map_err(|s| format!("inflate failed: {s:?}"))?;
                if n != m.uncompressed {
                    return Err(format!("inflated {n} bytes, expected {}", m.uncompressed));
                }
            }
            other => return Err(format!("unsupported zip compression method {other}")),
        }
        parse_npy_f32(&self.member, out)
    }
}

/// Parses a `.npy` byte image holding a 2-D C-order array into f32 values.
pub fn parse_npy_f32(b: &[u8], out: &mut Vec<f32>) -> Result<Shape2, String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("not a .npy array (bad magic)".into());
    }
    let (hlen, hstart) = match b[6] {
        1 => (u16_at(b, 8)? as usize, 10),
        2 | 3 => (u32_at(b, 8)? as usize, 12),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = b
        .get(hstart..hstart + hlen)
        .ok_or(".npy header truncated")?;
    let header = std::str::from_utf8(header).map_err(|_| ".npy header not UTF-8")?;
    let descr = dict_value(header, "descr").ok_or(".npy header lacks descr")?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    if dict_value(header, "fortran_order").map(str::trim) != Some("False") {
        return Err("Fortran-order .npy arrays are not supported".into());
    }
    let shape = dict_value(header, "shape").ok_or(".npy header lacks shape")?;
    let dims: Vec<usize> = shape
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("bad shape {shape}")))
        .collect::<Result<_, _>>()?;
    let shape2 = match dims[..] {
        [r, c] => Shape2 { rows: r, cols: c },
        [r, c, 1] => Shape2 { rows: r, cols: c },
        _ => return Err(format!("expected a 2-D array, shape is {shape}")),
    };
    let data = &b[hstart + hlen..];
    let elem = match descr {
        "<f4" => 4,
        "<f8" => 8,
        "<u2" => 2,
        d => return Err(format!("unsupported dtype {d}")),
    };
    // A shape whose size overflows would wrap in release builds and read a short buffer.
    let (n, bytes) = shape2
        .rows
        .checked_mul(shape2.cols)
        .and_then(|n| Some((n, n.checked_mul(elem)?)))
        .ok_or_else(|| format!("shape {shape} is too large"))?;
    if data.len() < bytes {
        return Err(format!(
            "array data truncated: {} bytes for {n} × {elem}",
            data.len()
        ));
    }
    out.clear();
    let data = &data[..bytes];
    match elem {
        4 => out.extend(
            data.chunks_exact(4)
                .map(|s| f32::from_le_bytes([s[0], s[1], s[2], s[3]])),
        ),
        8 => out.extend(data.chunks_exact(8).map(|s| {
            let mut a = [0u8; 8];
            a.copy_from_slice(s);
            f64::from_le_bytes(a) as f32
        })),
        _ => out.extend(
            data.chunks_exact(2)
                .map(|s| u16::from_le_bytes([s[0], s[1]]) as f32),
        ),
    }
    Ok(shape2)
}

/// The text after `'key':` in a Python dict literal, up to the next top-level comma.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let i = header.find(&format!("'{key}'"))?;
    let rest = header[i + key.len() + 2..]
        .trim_start()
        .strip_prefix(':')?
        .trim_start();
    let mut depth = 0i32;
    for (j, c) in rest.char_indices() {
        match c {
            '(' => depth += 1,
            ')' => {
                depth -= 1;
                if depth == 0 {
                    return Some(&rest[..=j]);
                }
            }
            ',' | '}' if depth == 0 => return Some(&rest[..j]),
            _ => {}
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_npy_header_and_data() {
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }";
        let mut h = h.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        for v in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.5] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let mut out = Vec::new();
        let s = parse_npy_f32(&b, &mut out).unwrap();
        assert_eq!(s, Shape2 { rows: 2, cols: 3 });
        assert_eq!(out, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
        assert!(parse_npy_f32(&b[..b.len() - 4], &mut out).is_err());
    }

    /// A shape whose element count overflows is an error, not a wrapped size and a short read.
    #[test]
    fn rejects_a_shape_that_overflows() {
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967297), }\n";
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        b.extend_from_slice(&[0u8; 16]);
        let mut out = Vec::new();
        let e = parse_npy_f32(&b, &mut out).unwrap_err();
        assert!(e.contains("too large"), "{e}");
        let h = "{'descr': '<f8', 'fortran_order': False, 'shape': (2305843009213693952, 1), }\n";
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        let e = parse_npy_f32(&b, &mut out).unwrap_err();
        assert!(e.contains("too large"), "{e}");
    }

    #[test]
    fn rejects_non_zip() {
        let mut r = NpzReader::default();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.npz");
        std::fs::write(&p, b"hello world, not a zip file at all").unwrap();
        assert!(r.read_f32(&p, "velodyne_depth", &mut Vec::new()).is_err());
    }
}
