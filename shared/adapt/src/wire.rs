//! A keyframe pair ([`AdaptJob`]) as bytes, so that the learner can run in another process or
//! on another host (issue 16: the learner off the robot) and receive the same jobs the depth
//! service hands its learner thread today.
//!
//! One job is one self-describing, versioned byte string, little-endian throughout:
//!
//! | bytes | field |
//! |---|---|
//! | 4 | magic `SOLJ` |
//! | 2 | [`JOB_WIRE_VERSION`] |
//! | 2 | flags: bit 0 = full-resolution keyframe present, bit 1 = neighbour present |
//! | 8 + 8 | `seq_t`, `seq_s` |
//! | 4 + 4 | network width, height (every network-resolution section is sized by them) |
//! | 7 × 8 | `t_t_from_s`: unit quaternion `i j k w`, translation `x y z` (f64, bit-exact) |
//! | 4 + n | `rgb_t` (3·w·h bytes), then `rgb_s` the same |
//! | 4 + 4n | `depth_t` (w·h f32), then `depth_s` the same |
//! | 4 + n | `classes_t`, `instances_t`, `instances_s` (0 or w·h bytes each: empty = none) |
//! | 4 + 16n | `matches` (n × `u_kf v_kf u_nb v_nb`, f32) |
//! | per flag | full frame: width u32, height u32, layout u8 (0 grey, 1 RGB), 3 zero bytes, 4 + n pixels |
//!
//! Every count is a `u32` before its section. [`decode_job`] checks each one against the buffer
//! and the image size it must describe, so a truncated, corrupted or foreign buffer is a typed
//! [`WireError`] naming the field, never a panic or a job whose buffers disagree with its size.
//! Decoding reuses the destination job's buffers: a learner decoding job after job allocates
//! only while its buffers grow.
//!
//! A 7-Scenes job (224 × 224 network input, 300 matches, both 640 × 480 RGB frames attached for
//! the learner's segmentation, as the depth service hands them to its learner) is
//! [`encoded_len`] = 2 550 616 bytes, 1 843 200 of them the two full frames; with the labels
//! made by the sender instead of the frames, 857 912 bytes (test `seven_scenes_job_size`).

use crate::labels::FullFrame;
use crate::sdd::PixelMatch;
use crate::worker::AdaptJob;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use sol_networks::PixelLayout;

/// The first four bytes of every encoded job.
pub const JOB_MAGIC: [u8; 4] = *b"SOLJ";

/// The layout version [`encode_job`] writes and [`decode_job`] reads (bumped on any change).
pub const JOB_WIRE_VERSION: u16 = 1;

/// Flag: the keyframe's full-resolution frame follows the matches.
const HAS_FRAME_T: u16 = 1;
/// Flag: the neighbour's full-resolution frame follows.
const HAS_FRAME_S: u16 = 2;

/// How far a decoded rotation's quaternion may be from unit length (an f64 round trip is
/// exact; anything further is not a rotation that was encoded here).
const UNIT_TOLERANCE: f64 = 1e-9;

/// Largest image side accepted on either resolution (a corrupted size cannot ask for a huge
/// allocation before the length checks see that the bytes are not there).
pub const MAX_SIDE: u32 = 16_384;

/// Why a job could not be encoded or decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// The buffer ends inside `field`.
    #[error("encoded job truncated in `{field}`: {need} bytes needed, {have} left")]
    Truncated {
        /// The field being read.
        field: &'static str,
        /// Bytes it needs.
        need: usize,
        /// Bytes left in the buffer.
        have: usize,
    },
    /// The buffer does not start with [`JOB_MAGIC`].
    #[error("not an encoded keyframe job (magic {0:02x?})")]
    Magic([u8; 4]),
    /// Written by another layout version.
    #[error("encoded job version {got}, this build reads version {JOB_WIRE_VERSION}")]
    Version {
        /// The buffer's version.
        got: u16,
    },
    /// Unknown flag bits (a newer writer, or corruption).
    #[error("encoded job has unknown flags {0:#06x}")]
    Flags(u16),
    /// A section's length does not fit the image size it describes.
    #[error("`{field}` has {got} elements, expected {expected}")]
    Length {
        /// The section.
        field: &'static str,
        /// Its length.
        got: usize,
        /// What the image size implies.
        expected: String,
    },
    /// An image size that is zero or above [`MAX_SIDE`].
    #[error("`{field}` size {width}x{height} is outside 1..={MAX_SIDE}")]
    Size {
        /// Which image.
        field: &'static str,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// The pose is not finite or its rotation is not a unit quaternion.
    #[error("`t_t_from_s` is not a rigid transform: {0}")]
    Pose(String),
    /// A full frame's pixel layout byte is unknown.
    #[error("`{field}` has unknown pixel layout {value}")]
    Layout {
        /// Which frame.
        field: &'static str,
        /// The byte.
        value: u8,
    },
    /// Bytes left after the last section.
    #[error("{0} bytes after the end of the encoded job")]
    Trailing(usize),
    /// A section longer than a `u32` count can say.
    #[error("`{field}` has {len} elements, more than the wire format's u32 count")]
    TooLong {
        /// The section.
        field: &'static str,
        /// Its length.
        len: usize,
    },
}

/// Bytes [`encode_job`] writes for `job` (the buffers it carries, whatever their validity).
pub fn encoded_len(job: &AdaptJob) -> usize {
    // Magic, version, flags, the two sequence numbers, the size and the pose.
    const HEADER: usize = 4 + 2 + 2 + 8 + 8 + 4 + 4 + 7 * 8;
    // The u32 count before each of the eight network-resolution and match sections.
    const COUNTS: usize = 8 * 4;
    let frame = |f: &Option<FullFrame>| f.as_ref().map_or(0, |f| 4 + 4 + 4 + 4 + f.pixels.len());
    HEADER
        + COUNTS
        + job.rgb_t.len()
        + job.rgb_s.len()
        + 4 * (job.depth_t.len() + job.depth_s.len())
        + job.classes_t.len()
        + job.instances_t.len()
        + job.instances_s.len()
        + 16 * job.matches.len()
        + frame(&job.frame_t)
        + frame(&job.frame_s)
}

/// Appends `job` to `out` (cleared first) for a network input of `width` × `height`, after
/// checking that every buffer fits that size (the receiver checks the same again).
pub fn encode_job(
    job: &AdaptJob,
    (width, height): (u32, u32),
    out: &mut Vec<u8>,
) -> Result<(), WireError> {
    check_size("network input", width, height)?;
    let n = width as usize * height as usize;
    check_len("rgb_t", job.rgb_t.len(), &[3 * n])?;
    check_len("rgb_s", job.rgb_s.len(), &[3 * n])?;
    check_len("depth_t", job.depth_t.len(), &[n])?;
    check_len("depth_s", job.depth_s.len(), &[n])?;
    check_len("classes_t", job.classes_t.len(), &[0, n])?;
    check_len("instances_t", job.instances_t.len(), &[0, n])?;
    check_len("instances_s", job.instances_s.len(), &[0, n])?;
    for (field, f) in [("frame_t", &job.frame_t), ("frame_s", &job.frame_s)] {
        if let Some(f) = f {
            let (w, h) = (side(field, f.width)?, side(field, f.height)?);
            check_size(field, w, h)?;
            check_len(
                field,
                f.pixels.len(),
                &[f.width * f.height * channels(f.layout)],
            )?;
        }
    }
    check_pose(&job.t_t_from_s)?;
    out.clear();
    out.reserve(encoded_len(job));
    out.extend_from_slice(&JOB_MAGIC);
    out.extend_from_slice(&JOB_WIRE_VERSION.to_le_bytes());
    let flags = u16::from(job.frame_t.is_some()) * HAS_FRAME_T
        + u16::from(job.frame_s.is_some()) * HAS_FRAME_S;
    out.extend_from_slice(&flags.to_le_bytes());
    out.extend_from_slice(&job.seq_t.to_le_bytes());
    out.extend_from_slice(&job.seq_s.to_le_bytes());
    out.extend_from_slice(&width.to_le_bytes());
    out.extend_from_slice(&height.to_le_bytes());
    let q = job.t_t_from_s.rotation.quaternion().coords;
    let t = job.t_t_from_s.translation.vector;
    for v in [q[0], q[1], q[2], q[3], t[0], t[1], t[2]] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    put_bytes(out, "rgb_t", &job.rgb_t)?;
    put_bytes(out, "rgb_s", &job.rgb_s)?;
    put_f32s(out, "depth_t", &job.depth_t)?;
    put_f32s(out, "depth_s", &job.depth_s)?;
    put_bytes(out, "classes_t", &job.classes_t)?;
    put_bytes(out, "instances_t", &job.instances_t)?;
    put_bytes(out, "instances_s", &job.instances_s)?;
    put_count(out, "matches", job.matches.len())?;
    for m in &job.matches {
        for v in [m.u_kf, m.v_kf, m.u_nb, m.v_nb] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    for (field, f) in [("frame_t", &job.frame_t), ("frame_s", &job.frame_s)] {
        if let Some(f) = f {
            out.extend_from_slice(&side(field, f.width)?.to_le_bytes());
            out.extend_from_slice(&side(field, f.height)?.to_le_bytes());
            out.extend_from_slice(&[layout_byte(f.layout), 0, 0, 0]);
            put_bytes(out, field, &f.pixels)?;
        }
    }
    Ok(())
}

/// Decodes `bytes` into `job` (its buffers reused) and returns the network input size the
/// job was encoded for; on error `job` holds partial contents and must not be used.
pub fn decode_job(bytes: &[u8], job: &mut AdaptJob) -> Result<(u32, u32), WireError> {
    let mut r = Reader { bytes, at: 0 };
    let magic: [u8; 4] = r.array("magic")?;
    if magic != JOB_MAGIC {
        return Err(WireError::Magic(magic));
    }
    let version = u16::from_le_bytes(r.array("version")?);
    if version != JOB_WIRE_VERSION {
        return Err(WireError::Version { got: version });
    }
    let flags = u16::from_le_bytes(r.array("flags")?);
    if flags & !(HAS_FRAME_T | HAS_FRAME_S) != 0 {
        return Err(WireError::Flags(flags));
    }
    job.seq_t = u64::from_le_bytes(r.array("seq_t")?);
    job.seq_s = u64::from_le_bytes(r.array("seq_s")?);
    let width = u32::from_le_bytes(r.array("width")?);
    let height = u32::from_le_bytes(r.array("height")?);
    check_size("network input", width, height)?;
    let n = width as usize * height as usize;
    let mut pose = [0f64; 7];
    for v in &mut pose {
        *v = f64::from_le_bytes(r.array("t_t_from_s")?);
    }
    job.t_t_from_s = pose_from(pose)?;
    r.bytes_into("rgb_t", &[3 * n], &mut job.rgb_t)?;
    r.bytes_into("rgb_s", &[3 * n], &mut job.rgb_s)?;
    r.f32s_into("depth_t", n, &mut job.depth_t)?;
    r.f32s_into("depth_s", n, &mut job.depth_s)?;
    r.bytes_into("classes_t", &[0, n], &mut job.classes_t)?;
    r.bytes_into("instances_t", &[0, n], &mut job.instances_t)?;
    r.bytes_into("instances_s", &[0, n], &mut job.instances_s)?;
    let count = r.count("matches")?;
    let body = r.take("matches", count.saturating_mul(16))?;
    job.matches.clear();
    job.matches.extend(body.chunks_exact(16).map(|c| {
        let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
        PixelMatch {
            u_kf: f(0),
            v_kf: f(4),
            u_nb: f(8),
            v_nb: f(12),
        }
    }));
    for (field, flag, frame) in [
        ("frame_t", HAS_FRAME_T, &mut job.frame_t),
        ("frame_s", HAS_FRAME_S, &mut job.frame_s),
    ] {
        if flags & flag == 0 {
            *frame = None;
            continue;
        }
        let w = u32::from_le_bytes(r.array(field)?);
        let h = u32::from_le_bytes(r.array(field)?);
        check_size(field, w, h)?;
        let [layout, ..] = r.array::<4>(field)?;
        let layout = match layout {
            0 => PixelLayout::Gray8,
            1 => PixelLayout::Rgb8,
            value => return Err(WireError::Layout { field, value }),
        };
        let (w, h) = (w as usize, h as usize);
        // The frame's old pixel buffer is reused when there is one.
        let mut pixels = frame.take().map(|f| f.pixels).unwrap_or_default();
        r.bytes_into(field, &[w * h * channels(layout)], &mut pixels)?;
        *frame = Some(FullFrame {
            width: w,
            height: h,
            layout,
            pixels,
        });
    }
    match bytes.len() - r.at {
        0 => Ok((width, height)),
        extra => Err(WireError::Trailing(extra)),
    }
}

/// A cursor over the encoded bytes.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, field: &'static str, need: usize) -> Result<&'a [u8], WireError> {
        let have = self.bytes.len() - self.at;
        if need > have {
            return Err(WireError::Truncated { field, need, have });
        }
        let s = &self.bytes[self.at..self.at + need];
        self.at += need;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], WireError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(field, N)?);
        Ok(a)
    }

    fn count(&mut self, field: &'static str) -> Result<usize, WireError> {
        Ok(u32::from_le_bytes(self.array(field)?) as usize)
    }

    /// A counted byte section whose length must be one of `allowed`.
    fn bytes_into(
        &mut self,
        field: &'static str,
        allowed: &[usize],
        out: &mut Vec<u8>,
    ) -> Result<(), WireError> {
        let len = self.count(field)?;
        check_len(field, len, allowed)?;
        let s = self.take(field, len)?;
        out.clear();
        out.extend_from_slice(s);
        Ok(())
    }

    /// A counted f32 section of exactly `n` values.
    fn f32s_into(
        &mut self,
        field: &'static str,
        n: usize,
        out: &mut Vec<f32>,
    ) -> Result<(), WireError> {
        let len = self.count(field)?;
        check_len(field, len, &[n])?;
        let s = self.take(field, 4 * len)?;
        out.clear();
        out.extend(
            s.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
        );
        Ok(())
    }
}

fn put_count(out: &mut Vec<u8>, field: &'static str, len: usize) -> Result<(), WireError> {
    let n = u32::try_from(len).map_err(|_| WireError::TooLong { field, len })?;
    out.extend_from_slice(&n.to_le_bytes());
    Ok(())
}

fn put_bytes(out: &mut Vec<u8>, field: &'static str, v: &[u8]) -> Result<(), WireError> {
    put_count(out, field, v.len())?;
    out.extend_from_slice(v);
    Ok(())
}

fn put_f32s(out: &mut Vec<u8>, field: &'static str, v: &[f32]) -> Result<(), WireError> {
    put_count(out, field, v.len())?;
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
    Ok(())
}

fn check_len(field: &'static str, got: usize, allowed: &[usize]) -> Result<(), WireError> {
    if allowed.contains(&got) {
        return Ok(());
    }
    let expected = allowed
        .iter()
        .map(|a| a.to_string())
        .collect::<Vec<_>>()
        .join(" or ");
    Err(WireError::Length {
        field,
        got,
        expected,
    })
}

fn check_size(field: &'static str, width: u32, height: u32) -> Result<(), WireError> {
    if (1..=MAX_SIDE).contains(&width) && (1..=MAX_SIDE).contains(&height) {
        Ok(())
    } else {
        Err(WireError::Size {
            field,
            width,
            height,
        })
    }
}

/// A full frame's side as the wire's `u32`.
fn side(field: &'static str, v: usize) -> Result<u32, WireError> {
    u32::try_from(v).map_err(|_| WireError::Size {
        field,
        width: u32::MAX,
        height: u32::MAX,
    })
}

fn channels(layout: PixelLayout) -> usize {
    match layout {
        PixelLayout::Gray8 => 1,
        PixelLayout::Rgb8 => 3,
    }
}

fn layout_byte(layout: PixelLayout) -> u8 {
    match layout {
        PixelLayout::Gray8 => 0,
        PixelLayout::Rgb8 => 1,
    }
}

fn check_pose(p: &Isometry3<f64>) -> Result<(), WireError> {
    let q = p.rotation.quaternion().coords;
    let t = p.translation.vector;
    if q.iter().chain(t.iter()).any(|v| !v.is_finite()) {
        return Err(WireError::Pose("a component is not finite".into()));
    }
    Ok(())
}

/// The pose from `i j k w x y z`, kept bit for bit (no renormalisation) when the quaternion
/// is a unit one.
fn pose_from([i, j, k, w, x, y, z]: [f64; 7]) -> Result<Isometry3<f64>, WireError> {
    if [i, j, k, w, x, y, z].iter().any(|v| !v.is_finite()) {
        return Err(WireError::Pose("a component is not finite".into()));
    }
    let q = Quaternion::new(w, i, j, k);
    let norm = q.norm();
    if (norm - 1.0).abs() > UNIT_TOLERANCE {
        return Err(WireError::Pose(format!(
            "rotation quaternion has norm {norm}"
        )));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::new_unchecked(q),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    const W: u32 = 8;
    const H: u32 = 6;

    /// A job whose every buffer holds distinct values (so a swapped or shifted section shows).
    fn job(frames: bool) -> AdaptJob {
        let n = (W * H) as usize;
        let bytes = |seed: u8, len: usize| -> Vec<u8> {
            (0..len).map(|i| (i as u8).wrapping_mul(7) ^ seed).collect()
        };
        let floats = |seed: f32| -> Vec<f32> { (0..n).map(|i| seed + i as f32 * 0.25).collect() };
        let frame = |layout, seed| FullFrame {
            width: 5,
            height: 3,
            layout,
            pixels: bytes(seed, 15 * channels(layout)),
        };
        AdaptJob {
            seq_t: 120,
            seq_s: u64::MAX - 3,
            rgb_t: bytes(1, 3 * n),
            rgb_s: bytes(2, 3 * n),
            depth_t: floats(0.5),
            depth_s: floats(-1.5),
            classes_t: bytes(3, n),
            instances_t: bytes(4, n),
            instances_s: Vec::new(),
            frame_t: frames.then(|| frame(PixelLayout::Rgb8, 5)),
            frame_s: frames.then(|| frame(PixelLayout::Gray8, 6)),
            matches: (0..5)
                .map(|i| PixelMatch {
                    u_kf: i as f32,
                    v_kf: 0.5 + i as f32,
                    u_nb: -(i as f32),
                    v_nb: f32::MIN_POSITIVE * i as f32,
                })
                .collect(),
            t_t_from_s: Isometry3::new(
                Vector3::new(0.1, -0.2, 0.05),
                Vector3::new(0.03, -0.02, 0.01),
            ),
        }
    }

    /// Field-by-field equality (the job type has no `PartialEq`: its pose is compared by its
    /// bits, which a round trip must keep).
    fn assert_same(a: &AdaptJob, b: &AdaptJob) {
        assert_eq!((a.seq_t, a.seq_s), (b.seq_t, b.seq_s));
        assert_eq!((&a.rgb_t, &a.rgb_s), (&b.rgb_t, &b.rgb_s));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.depth_t), bits(&b.depth_t));
        assert_eq!(bits(&a.depth_s), bits(&b.depth_s));
        assert_eq!(
            (&a.classes_t, &a.instances_t, &a.instances_s),
            (&b.classes_t, &b.instances_t, &b.instances_s)
        );
        assert_eq!((&a.frame_t, &a.frame_s), (&b.frame_t, &b.frame_s));
        assert_eq!(a.matches, b.matches);
        let pose = |p: &Isometry3<f64>| {
            let q = p.rotation.quaternion().coords;
            let t = p.translation.vector;
            [q[0], q[1], q[2], q[3], t[0], t[1], t[2]].map(f64::to_bits)
        };
        assert_eq!(pose(&a.t_t_from_s), pose(&b.t_t_from_s));
    }

    #[test]
    fn a_job_survives_the_round_trip_bit_for_bit() {
        for frames in [false, true] {
            let original = job(frames);
            let mut bytes = Vec::new();
            encode_job(&original, (W, H), &mut bytes).unwrap();
            assert_eq!(bytes.len(), encoded_len(&original), "frames {frames}");
            let mut back = AdaptJob::default();
            assert_eq!(decode_job(&bytes, &mut back), Ok((W, H)));
            assert_same(&original, &back);
        }
    }

    #[test]
    fn decoding_reuses_the_destination_buffers() {
        let mut bytes = Vec::new();
        encode_job(&job(true), (W, H), &mut bytes).unwrap();
        let mut back = AdaptJob::default();
        decode_job(&bytes, &mut back).unwrap();
        let ptrs = |j: &AdaptJob| {
            (
                j.rgb_t.as_ptr(),
                j.depth_s.as_ptr(),
                j.matches.as_ptr(),
                j.frame_t.as_ref().map(|f| f.pixels.as_ptr()),
            )
        };
        let before = ptrs(&back);
        decode_job(&bytes, &mut back).unwrap();
        assert_eq!(
            ptrs(&back),
            before,
            "a second job of the same size reallocated"
        );
    }

    /// Every prefix of a valid job is refused with an error (not a panic, not a job), as is
    /// the job with a byte too many.
    #[test]
    fn every_truncation_is_a_typed_error() {
        let mut bytes = Vec::new();
        encode_job(&job(true), (W, H), &mut bytes).unwrap();
        let mut back = AdaptJob::default();
        for cut in 0..bytes.len() {
            let e = decode_job(&bytes[..cut], &mut back).unwrap_err();
            assert!(matches!(e, WireError::Truncated { .. }), "cut {cut}: {e}");
        }
        bytes.push(0);
        assert_eq!(decode_job(&bytes, &mut back), Err(WireError::Trailing(1)));
    }

    #[test]
    fn foreign_or_corrupted_headers_are_refused_by_name() {
        let mut good = Vec::new();
        encode_job(&job(false), (W, H), &mut good).unwrap();
        let mut back = AdaptJob::default();
        let with = |at: usize, b: &[u8]| {
            let mut v = good.clone();
            v[at..at + b.len()].copy_from_slice(b);
            v
        };
        let e = decode_job(&with(0, b"PNG\0"), &mut back).unwrap_err();
        assert_eq!(e, WireError::Magic(*b"PNG\0"));
        let e = decode_job(&with(4, &2u16.to_le_bytes()), &mut back).unwrap_err();
        assert_eq!(e, WireError::Version { got: 2 });
        let e = decode_job(&with(6, &4u16.to_le_bytes()), &mut back).unwrap_err();
        assert_eq!(e, WireError::Flags(4));
        // A width that the sections do not fit: rgb_t is the first to disagree.
        let e = decode_job(&with(24, &(W + 1).to_le_bytes()), &mut back).unwrap_err();
        assert!(matches!(e, WireError::Length { field: "rgb_t", .. }), "{e}");
        let e = decode_job(&with(24, &0u32.to_le_bytes()), &mut back).unwrap_err();
        assert!(matches!(e, WireError::Size { width: 0, .. }), "{e}");
        // A quaternion scaled by 2 is no rotation; a NaN translation no pose.
        let q0 = f64::from_le_bytes(good[32..40].try_into().unwrap());
        let e = decode_job(&with(32, &(2.0 * q0 + 1.0).to_le_bytes()), &mut back).unwrap_err();
        assert!(matches!(e, WireError::Pose(_)), "{e}");
        let e = decode_job(&with(64, &f64::NAN.to_le_bytes()), &mut back).unwrap_err();
        assert!(matches!(e, WireError::Pose(_)), "{e}");
        // A label section of neither 0 nor w·h bytes.
        let classes_at = 88 + 2 * (4 + 3 * 48) + 2 * (4 + 4 * 48);
        let e = decode_job(&with(classes_at, &7u32.to_le_bytes()), &mut back).unwrap_err();
        assert_eq!(
            e,
            WireError::Length {
                field: "classes_t",
                got: 7,
                expected: "0 or 48".into()
            }
        );
    }

    #[test]
    fn a_job_that_disagrees_with_its_size_is_not_encoded() {
        let mut out = Vec::new();
        let mut j = job(false);
        j.depth_s.pop();
        let e = encode_job(&j, (W, H), &mut out).unwrap_err();
        assert!(
            matches!(
                e,
                WireError::Length {
                    field: "depth_s",
                    ..
                }
            ),
            "{e}"
        );
        let mut j = job(true);
        if let Some(f) = j.frame_s.as_mut() {
            f.layout = PixelLayout::Rgb8;
        }
        let e = encode_job(&j, (W, H), &mut out).unwrap_err();
        assert!(
            matches!(
                e,
                WireError::Length {
                    field: "frame_s",
                    ..
                }
            ),
            "{e}"
        );
        let mut j = job(false);
        j.t_t_from_s.translation.vector.x = f64::INFINITY;
        assert!(matches!(
            encode_job(&j, (W, H), &mut out),
            Err(WireError::Pose(_))
        ));
    }

    /// The size the module docs give: a 7-Scenes job at FastDepth's 224 × 224 with 300
    /// matches, with and without the two 640 × 480 RGB frames.
    #[test]
    fn seven_scenes_job_size() {
        let n = 224 * 224;
        let frame = || FullFrame {
            width: 640,
            height: 480,
            layout: PixelLayout::Rgb8,
            pixels: vec![0; 640 * 480 * 3],
        };
        let mut j = AdaptJob {
            rgb_t: vec![0; 3 * n],
            rgb_s: vec![0; 3 * n],
            depth_t: vec![1.0; n],
            depth_s: vec![1.0; n],
            matches: vec![
                PixelMatch {
                    u_kf: 0.0,
                    v_kf: 0.0,
                    u_nb: 0.0,
                    v_nb: 0.0
                };
                300
            ],
            frame_t: Some(frame()),
            frame_s: Some(frame()),
            ..Default::default()
        };
        let mut out = Vec::new();
        encode_job(&j, (224, 224), &mut out).unwrap();
        assert_eq!(out.len(), 2_550_616);
        (j.frame_t, j.frame_s) = (None, None);
        j.classes_t = vec![0; n];
        j.instances_t = vec![0; n];
        j.instances_s = vec![0; n];
        encode_job(&j, (224, 224), &mut out).unwrap();
        assert_eq!(out.len(), 857_912);
    }
}
