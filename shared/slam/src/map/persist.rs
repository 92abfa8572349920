//! The map as bytes: what a restarted SLAM service reloads so that a crash costs no offset.
//!
//! A little-endian binary format, versioned and checksummed, that holds exactly the map's
//! state (keyframe and point slabs with their gaps, so ids keep their meaning; covisibility,
//! spanning tree, database). Decoding checks every count against the bytes left and every id
//! against the slabs before anything is allocated or indexed, so a truncated, corrupted or
//! hostile file is a [`MapDecodeError`], never a panic or a map whose ids point nowhere.
//!
//! Layout: `MAGIC`, `u32 version`, `f32 scale_factor`, `u32 n_levels`, the keyframe slab, the
//! point slab, the database ids, then an FNV-1a 64 checksum of everything before it.

use super::{KeyFrame, Map, MapPoint};
use crate::features::{Descriptor, Keypoint};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use std::collections::BTreeMap;

/// First bytes of a map file.
pub const MAGIC: &[u8; 8] = b"SOLMAP\0\x01";
/// Format version written by [`Map::encode`].
pub const VERSION: u32 = 1;
/// Marker of an empty slot or an absent id.
const NONE: u32 = u32::MAX;

/// Why bytes are not a map.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapDecodeError {
    /// Not a map file (wrong first bytes).
    #[error("not a sol map file (bad magic)")]
    Magic,
    /// A map file of another format version.
    #[error("map file version {found}, this build reads version {expected}")]
    Version {
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        expected: u32,
    },
    /// The bytes end before the map does (a torn or truncated file).
    #[error("map file truncated: {what} needs {need} bytes at offset {at}, {left} left")]
    Truncated {
        /// What was being read.
        what: &'static str,
        /// Bytes needed.
        need: usize,
        /// Offset in the file.
        at: usize,
        /// Bytes left.
        left: usize,
    },
    /// The checksum does not match the content.
    #[error("map file checksum mismatch (file corrupted)")]
    Checksum,
    /// A value that cannot be right (an id outside its slab, a non-finite pose, …).
    #[error("map file invalid: {0}")]
    Invalid(String),
}

/// FNV-1a, 64 bit: a cheap, dependency-free check that the file is the one written.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Appends little-endian values.
struct Writer<'a>(&'a mut Vec<u8>);

impl Writer<'_> {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn id(&mut self, v: Option<usize>) {
        self.u32(v.map_or(NONE, |v| v as u32));
    }
    fn vec3(&mut self, v: &Vector3<f64>) {
        for x in v.iter() {
            self.f64(*x);
        }
    }
    fn descriptor(&mut self, d: &Descriptor) {
        for w in d.0 {
            self.u64(w);
        }
    }
    fn pose(&mut self, p: &Isometry3<f64>) {
        let t = p.translation.vector;
        let q = p.rotation.quaternion();
        for v in [t.x, t.y, t.z, q.i, q.j, q.k, q.w] {
            self.f64(v);
        }
    }
}

/// Reads little-endian values with bounds checks.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], MapDecodeError> {
        let left = self.bytes.len() - self.at;
        if n > left {
            return Err(MapDecodeError::Truncated {
                what,
                need: n,
                at: self.at,
                left,
            });
        }
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], MapDecodeError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }
    fn u8(&mut self, what: &'static str) -> Result<u8, MapDecodeError> {
        Ok(self.array::<1>(what)?[0])
    }
    fn u32(&mut self, what: &'static str) -> Result<u32, MapDecodeError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    fn u64(&mut self, what: &'static str) -> Result<u64, MapDecodeError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    fn f32(&mut self, what: &'static str) -> Result<f32, MapDecodeError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }
    fn f64(&mut self, what: &'static str) -> Result<f64, MapDecodeError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    /// A count of records of `record_bytes` each that must fit in the bytes left (so a bad
    /// count cannot make the decoder allocate more than the file holds).
    fn count(&mut self, record_bytes: usize, what: &'static str) -> Result<usize, MapDecodeError> {
        let n = self.u32(what)? as usize;
        let left = self.bytes.len() - self.at;
        if n.saturating_mul(record_bytes.max(1)) > left {
            return Err(MapDecodeError::Truncated {
                what,
                need: n.saturating_mul(record_bytes.max(1)),
                at: self.at,
                left,
            });
        }
        Ok(n)
    }
    fn id(&mut self, what: &'static str) -> Result<Option<usize>, MapDecodeError> {
        let v = self.u32(what)?;
        Ok((v != NONE).then_some(v as usize))
    }
    fn vec3(&mut self, what: &'static str) -> Result<Vector3<f64>, MapDecodeError> {
        let v = Vector3::new(self.f64(what)?, self.f64(what)?, self.f64(what)?);
        finite(v.iter().copied(), what)?;
        Ok(v)
    }
    fn descriptor(&mut self) -> Result<Descriptor, MapDecodeError> {
        let what = "descriptor";
        Ok(Descriptor([
            self.u64(what)?,
            self.u64(what)?,
            self.u64(what)?,
            self.u64(what)?,
        ]))
    }
    fn pose(&mut self) -> Result<Isometry3<f64>, MapDecodeError> {
        let mut v = [0.0; 7];
        for x in &mut v {
            *x = self.f64("pose")?;
        }
        finite(v.iter().copied(), "pose")?;
        let q = Quaternion::new(v[6], v[3], v[4], v[5]);
        if (q.norm() - 1.0).abs() > 1e-3 {
            return Err(MapDecodeError::Invalid(format!(
                "pose rotation is not a unit quaternion (norm {})",
                q.norm()
            )));
        }
        Ok(Isometry3::from_parts(
            Translation3::new(v[0], v[1], v[2]),
            UnitQuaternion::from_quaternion(q),
        ))
    }
}

fn finite(v: impl Iterator<Item = f64>, what: &str) -> Result<(), MapDecodeError> {
    for x in v {
        if !x.is_finite() {
            return Err(MapDecodeError::Invalid(format!("non-finite {what}")));
        }
    }
    Ok(())
}

/// Bytes of one keypoint record (x, y, level, angle, response, size).
const KEYPOINT_BYTES: usize = 4 * 5 + 1;
/// Bytes of one descriptor.
const DESCRIPTOR_BYTES: usize = 32;

impl Map {
    /// Appends the map's bytes to `out` (see the module docs for the layout).
    pub fn encode(&self, out: &mut Vec<u8>) {
        let start = out.len();
        let mut w = Writer(out);
        w.0.extend_from_slice(MAGIC);
        w.u32(VERSION);
        w.f32(self.scale_factor);
        w.u32(self.n_levels as u32);
        w.u32(self.keyframes.len() as u32);
        for slot in &self.keyframes {
            let Some(k) = slot else {
                w.u8(0);
                continue;
            };
            w.u8(1);
            w.u64(k.frame_seq);
            w.f64(k.timestamp);
            w.pose(&k.pose_cw);
            w.u32(k.keypoints.len() as u32);
            for kp in &k.keypoints {
                w.f32(kp.x);
                w.f32(kp.y);
                w.u8(kp.level);
                w.f32(kp.angle);
                w.f32(kp.response);
                w.f32(kp.size);
            }
            for d in &k.descriptors {
                w.descriptor(d);
            }
            for z in &k.depth {
                w.f32(*z);
            }
            for p in &k.map_points {
                w.id(*p);
            }
            w.u32(k.covisibility.len() as u32);
            for (&other, &weight) in &k.covisibility {
                w.u32(other as u32);
                w.u32(weight as u32);
            }
            w.id(k.parent);
        }
        w.u32(self.points.len() as u32);
        for slot in &self.points {
            let Some(p) = slot else {
                w.u8(0);
                continue;
            };
            w.u8(1);
            w.vec3(&p.position);
            w.descriptor(&p.descriptor);
            w.u32(p.observations.len() as u32);
            for (&kf, &idx) in &p.observations {
                w.u32(kf as u32);
                w.u32(idx as u32);
            }
            w.vec3(&p.normal);
            w.f64(p.min_distance);
            w.f64(p.max_distance);
            w.u32(p.reference_kf as u32);
            w.u32(p.first_kf as u32);
            w.u32(p.visible);
            w.u32(p.found);
        }
        w.u32(self.database.len() as u32);
        for kf in self.database.keyframes() {
            w.u32(kf as u32);
        }
        let sum = fnv1a(&out[start..]);
        out.extend_from_slice(&sum.to_le_bytes());
    }

    /// Reads a map written by [`Map::encode`]; every id in it refers to a live slot.
    pub fn decode(bytes: &[u8]) -> Result<Map, MapDecodeError> {
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            return Err(MapDecodeError::Magic);
        }
        if bytes.len() < MAGIC.len() + 4 + 8 {
            return Err(MapDecodeError::Truncated {
                what: "header",
                need: MAGIC.len() + 12,
                at: 0,
                left: bytes.len(),
            });
        }
        let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if version != VERSION {
            return Err(MapDecodeError::Version {
                found: version,
                expected: VERSION,
            });
        }
        let (body, sum) = bytes.split_at(bytes.len() - 8);
        let mut sum_bytes = [0u8; 8];
        sum_bytes.copy_from_slice(sum);
        if fnv1a(body) != u64::from_le_bytes(sum_bytes) {
            return Err(MapDecodeError::Checksum);
        }
        let mut r = Reader {
            bytes: body,
            at: MAGIC.len() + 4,
        };
        let scale_factor = r.f32("scale factor")?;
        let n_levels = r.u32("levels")? as usize;
        if !(scale_factor.is_finite() && scale_factor >= 1.0) || n_levels == 0 || n_levels > 32 {
            return Err(MapDecodeError::Invalid(format!(
                "pyramid {n_levels} levels × {scale_factor}"
            )));
        }
        let mut map = Map::new(scale_factor, n_levels);
        let n_kf = r.count(1, "keyframe slots")?;
        map.keyframes.reserve(n_kf);
        for id in 0..n_kf {
            if r.u8("keyframe slot")? == 0 {
                map.keyframes.push(None);
                continue;
            }
            let frame_seq = r.u64("keyframe seq")?;
            let timestamp = r.f64("keyframe time")?;
            let pose_cw = r.pose()?;
            let n = r.count(KEYPOINT_BYTES + DESCRIPTOR_BYTES + 8, "keypoints")?;
            let mut keypoints = Vec::with_capacity(n);
            for _ in 0..n {
                let what = "keypoint";
                let kp = Keypoint {
                    x: r.f32(what)?,
                    y: r.f32(what)?,
                    level: r.u8(what)?,
                    angle: r.f32(what)?,
                    response: r.f32(what)?,
                    size: r.f32(what)?,
                };
                if kp.level as usize >= n_levels {
                    return Err(MapDecodeError::Invalid(format!(
                        "keyframe {id}: keypoint level {} of {n_levels}",
                        kp.level
                    )));
                }
                keypoints.push(kp);
            }
            let descriptors = (0..n)
                .map(|_| r.descriptor())
                .collect::<Result<Vec<_>, _>>()?;
            let depth = (0..n)
                .map(|_| r.f32("keypoint depth"))
                .collect::<Result<Vec<_>, _>>()?;
            let map_points = (0..n)
                .map(|_| r.id("keypoint point"))
                .collect::<Result<Vec<_>, _>>()?;
            let n_cov = r.count(8, "covisibility")?;
            let mut covisibility = BTreeMap::new();
            for _ in 0..n_cov {
                let other = r.u32("covisible keyframe")? as usize;
                let weight = r.u32("covisibility weight")? as usize;
                covisibility.insert(other, weight);
            }
            let parent = r.id("parent keyframe")?;
            map.keyframes.push(Some(KeyFrame {
                id,
                frame_seq,
                timestamp,
                pose_cw,
                keypoints,
                descriptors,
                depth,
                map_points,
                covisibility,
                parent,
            }));
        }
        let n_points = r.count(1, "point slots")?;
        map.points.reserve(n_points);
        for id in 0..n_points {
            if r.u8("point slot")? == 0 {
                map.points.push(None);
                continue;
            }
            let position = r.vec3("point position")?;
            let descriptor = r.descriptor()?;
            let n_obs = r.count(8, "observations")?;
            let mut observations = BTreeMap::new();
            for _ in 0..n_obs {
                let kf = r.u32("observing keyframe")? as usize;
                let idx = r.u32("observing keypoint")? as usize;
                observations.insert(kf, idx);
            }
            let normal = r.vec3("point normal")?;
            let min_distance = r.f64("point range")?;
            let max_distance = r.f64("point range")?;
            let reference_kf = r.u32("point reference keyframe")? as usize;
            let first_kf = r.u32("point first keyframe")? as usize;
            let visible = r.u32("point visible")?;
            let found = r.u32("point found")?;
            map.points.push(Some(MapPoint {
                id,
                position,
                descriptor,
                observations,
                normal,
                min_distance,
                max_distance,
                reference_kf,
                first_kf,
                visible,
                found,
            }));
        }
        let n_db = r.count(4, "database")?;
        for _ in 0..n_db {
            let kf = r.u32("database keyframe")? as usize;
            if map.keyframe(kf).is_none() {
                return Err(MapDecodeError::Invalid(format!(
                    "database names keyframe {kf}, which is not in the map"
                )));
            }
            map.database.add(kf);
        }
        if r.at != body.len() {
            return Err(MapDecodeError::Invalid(format!(
                "{} bytes after the map",
                body.len() - r.at
            )));
        }
        map.sanitize_links()?;
        Ok(map)
    }

    /// Makes every link of a decoded map point somewhere: a keypoint index outside its
    /// keyframe is an error (a live map never holds one); a link to a slot that is empty (a
    /// point or keyframe erased while a stale reference survived, which the SLAM tolerates
    /// at run time) is dropped, as the live map would treat it.
    fn sanitize_links(&mut self) -> Result<(), MapDecodeError> {
        let n_kf = self.keyframes.len();
        let live_kf: Vec<bool> = self.keyframes.iter().map(Option::is_some).collect();
        let live_pt: Vec<bool> = self.points.iter().map(Option::is_some).collect();
        let kp_len: Vec<usize> = self
            .keyframes
            .iter()
            .map(|k| k.as_ref().map_or(0, |k| k.keypoints.len()))
            .collect();
        let is_kf = |id: usize| id < n_kf && live_kf[id];
        for k in self.keyframes.iter_mut().flatten() {
            for p in k.map_points.iter_mut() {
                if p.is_some_and(|p| !live_pt.get(p).copied().unwrap_or(false)) {
                    *p = None;
                }
            }
            k.covisibility.retain(|&other, _| is_kf(other));
            if k.parent.is_some_and(|p| !is_kf(p)) {
                k.parent = None;
            }
        }
        for p in self.points.iter_mut().flatten() {
            p.observations.retain(|&kf, _| is_kf(kf));
            if let Some((&kf, &i)) = p.observations.iter().find(|(&kf, &i)| i >= kp_len[kf]) {
                return Err(MapDecodeError::Invalid(format!(
                    "point {}: keyframe {kf} has no keypoint {i}",
                    p.id
                )));
            }
        }
        Ok(())
    }
}
