//! A V4L2 camera (`v4l2:DEVICE[:yuyv|mjpeg]`, e.g. `v4l2:/dev/video0`): memory-mapped
//! streaming capture of YUYV or MJPEG frames, converted to sol's RGB or grey frames.
//!
//! - Size from the config's `[camera.intrinsics]` (required: a camera carries no calibration
//!   sol can trust), rate from `camera.rate_hz`; what the driver grants is checked: another
//!   size is an error naming both, another rate a warning (the granted rate is used).
//! - Pixel format: `yuyv` (default; uncompressed, no decode cost) or `mjpeg` (for sizes and
//!   rates YUYV cannot reach over USB 2). Without a suffix YUYV is asked first and MJPEG if the
//!   driver refuses it.
//! - Frames are numbered in capture order and stamped with the driver's capture time
//!   (seconds since the first frame). A damaged frame (`V4L2_BUF_FLAG_ERROR`, or an MJPEG
//!   that does not decode) is a per-frame error: counted, skipped. No frame for
//!   `camera.pipe_stall_ms` is a [`DatasetError::StreamGap`]; the device disappearing
//!   (unplugged) ends the stream with a warning.
//!
//! What was not tested on a device (this machine has no camera): the capture itself. The
//! tests cover the spec, a missing device, a node that is not a V4L2 device, the ABI's ioctl
//! numbers and struct sizes, and both pixel conversions.

mod convert;
pub mod sys;

pub use convert::yuyv_to;

use crate::calib::CalibrationOrigin;
use crate::decode::Decoder;
use crate::error::DatasetError;
use crate::frame::{Frame, OutputFormat, PixelFormat};
use crate::source::{DatasetKind, FrameSource, OpenOptions, SourceInfo};
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Prefix of a V4L2 source string.
pub const PREFIX: &str = "v4l2:";

/// Buffers the driver fills in turn: two in flight while one is converted.
const BUFFERS: u32 = 4;

/// Longest single wait for a frame: the wait hook runs at least this often.
const WAIT_SLICE: Duration = Duration::from_millis(100);

/// True when `source` names a V4L2 device (starts with [`PREFIX`]).
pub fn is_v4l2(source: &str) -> bool {
    source.starts_with(PREFIX)
}

/// The camera's pixel format on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireFormat {
    /// Packed YUYV 4:2:2.
    Yuyv,
    /// One JPEG per frame.
    Mjpeg,
}

impl WireFormat {
    fn fourcc(self) -> u32 {
        match self {
            WireFormat::Yuyv => sys::PIX_FMT_YUYV,
            WireFormat::Mjpeg => sys::PIX_FMT_MJPEG,
        }
    }

    fn of_fourcc(code: u32) -> Option<Self> {
        match code {
            sys::PIX_FMT_YUYV => Some(WireFormat::Yuyv),
            sys::PIX_FMT_MJPEG | sys::PIX_FMT_JPEG => Some(WireFormat::Mjpeg),
            _ => None,
        }
    }
}

/// A parsed V4L2 source string.
#[derive(Debug, Clone, PartialEq)]
pub struct V4l2Spec {
    /// The device node.
    pub device: PathBuf,
    /// The wire format asked for; `None` = YUYV, else MJPEG.
    pub format: Option<WireFormat>,
}

impl V4l2Spec {
    /// Parses `v4l2:DEVICE[:yuyv|mjpeg]`.
    pub fn parse(source: &str) -> Result<Self, DatasetError> {
        let bad = |reason: String| DatasetError::PipeSpec {
            spec: source.to_string(),
            reason,
        };
        let rest = source
            .strip_prefix(PREFIX)
            .ok_or_else(|| bad(format!("does not start with {PREFIX:?}")))?;
        let (device, format) = match rest.rsplit_once(':') {
            Some((d, "yuyv")) => (d, Some(WireFormat::Yuyv)),
            Some((d, "mjpeg")) => (d, Some(WireFormat::Mjpeg)),
            Some((_, f)) if !f.contains('/') => {
                return Err(bad(format!("pixel format {f:?} (expected yuyv or mjpeg)")))
            }
            _ => (rest, None),
        };
        if device.is_empty() {
            return Err(bad("no device (e.g. v4l2:/dev/video0)".into()));
        }
        Ok(Self {
            device: PathBuf::from(device),
            format,
        })
    }
}

/// One memory-mapped driver buffer.
struct Mapping {
    ptr: *mut libc::c_void,
    len: usize,
}

// SAFETY: the mapping is owned by one `V4l2Source` and only read through `&mut self`.
unsafe impl Send for Mapping {}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: `ptr`/`len` are a mapping made by `mmap` in `V4l2Source::open`, unmapped once.
        unsafe { libc::munmap(self.ptr, self.len) };
    }
}

/// A [`FrameSource`] capturing from a V4L2 device.
pub struct V4l2Source {
    info: SourceInfo,
    device: PathBuf,
    wire: WireFormat,
    out_format: PixelFormat,
    stride: usize,
    /// Dropped before `fd` (field order): unmapped while the device is open.
    maps: Vec<Mapping>,
    fd: OwnedFd,
    streaming: bool,
    stall: Duration,
    decoder: Decoder,
    pos: u64,
    read_any: bool,
    eof: bool,
    t0: Option<f64>,
    opened: Instant,
    on_wait: Option<fn()>,
}

impl std::fmt::Debug for V4l2Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Source")
            .field("device", &self.device)
            .field("wire", &self.wire)
            .field("pos", &self.pos)
            .finish_non_exhaustive()
    }
}

fn io(path: &Path, what: &str, source: std::io::Error) -> DatasetError {
    DatasetError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(source.kind(), format!("{what}: {source}")),
    }
}

impl V4l2Source {
    /// Opens the device of `spec`, sets size (from `opts.config_camera`), format and rate
    /// (`opts.rate_hz`), maps its buffers and starts streaming. A gap is reported after
    /// `stall` without a frame.
    pub fn open(spec: V4l2Spec, opts: &OpenOptions, stall: Duration) -> Result<Self, DatasetError> {
        let dev = spec.device.clone();
        let camera = opts.config_camera.ok_or(DatasetError::Missing {
            what: "[camera.intrinsics] in the config (a V4L2 camera carries no calibration)",
            path: dev.clone(),
        })?;
        if !dev.exists() {
            return Err(DatasetError::Missing {
                what: "V4L2 device",
                path: dev,
            });
        }
        let fd = open_device(&dev)?;
        let raw = fd.as_raw_fd();
        query_capture_device(raw, &dev)?;
        let (wire, pix) = set_format(raw, &dev, spec.format, camera.width, camera.height)?;
        let rate_hz = set_rate(raw, opts.rate_hz);
        let maps = map_buffers(raw, &dev)?;
        let out_format = match opts.format {
            OutputFormat::Gray8 => PixelFormat::Gray8,
            OutputFormat::Native | OutputFormat::Rgb8 => PixelFormat::Rgb8,
        };
        let info = SourceInfo {
            kind: DatasetKind::V4l2,
            root: PathBuf::from(format!("{PREFIX}{}", dev.display())),
            frames: u64::MAX,
            camera: Some(camera),
            calibration: CalibrationOrigin::Config,
            depth_factor: opts.depth_factor,
            rate_hz,
            depth: false,
            ground_truth: None,
            gt_times: None,
        };
        let mut src = Self {
            info,
            device: dev,
            wire,
            out_format,
            stride: pix.bytesperline as usize,
            maps,
            fd,
            streaming: false,
            stall,
            decoder: Decoder::default(),
            pos: 0,
            read_any: false,
            eof: false,
            t0: None,
            opened: Instant::now(),
            on_wait: None,
        };
        src.start()?;
        tracing::info!(device = %src.device.display(), format = ?wire, width = pix.width,
            height = pix.height, rate_hz, "V4L2 capture started");
        Ok(src)
    }

    /// Calls `hook` at least every 100 ms while waiting for a frame (the camera marks its main
    /// loop's progress: waiting for a live camera is not a hang).
    pub fn with_wait_hook(mut self, hook: fn()) -> Self {
        self.on_wait = Some(hook);
        self
    }

    fn start(&mut self) -> Result<(), DatasetError> {
        let raw = self.fd.as_raw_fd();
        for i in 0..self.maps.len() as u32 {
            let mut b = sys::Buffer::capture(i);
            // SAFETY: `b` is a `v4l2_buffer`, as VIDIOC_QBUF expects.
            unsafe { sys::ioctl(raw, sys::VIDIOC_QBUF, &mut b) }
                .map_err(|e| io(&self.device, "VIDIOC_QBUF", e))?;
        }
        let mut t = sys::BUF_TYPE_VIDEO_CAPTURE as i32;
        // SAFETY: VIDIOC_STREAMON takes a pointer to the buffer type (int).
        unsafe { sys::ioctl(raw, sys::VIDIOC_STREAMON, &mut t) }
            .map_err(|e| io(&self.device, "VIDIOC_STREAMON", e))?;
        self.streaming = true;
        Ok(())
    }

    /// Waits for and dequeues one filled buffer: `Ok(Some)`, `Ok(None)` when the device is
    /// gone, `Err(StreamGap)` after `stall`.
    fn dequeue(&mut self) -> Result<Option<sys::Buffer>, DatasetError> {
        let raw = self.fd.as_raw_fd();
        let since = Instant::now();
        loop {
            let left = self.stall.saturating_sub(since.elapsed());
            if left.is_zero() {
                return Err(DatasetError::StreamGap {
                    seq: self.pos,
                    source_name: self.device.display().to_string(),
                    waited_ms: self.stall.as_millis() as u64,
                    buffered: 0,
                });
            }
            let mut p = libc::pollfd {
                fd: raw,
                events: libc::POLLIN,
                revents: 0,
            };
            let ms = left.min(WAIT_SLICE).as_millis().clamp(1, 1000) as libc::c_int;
            // SAFETY: one valid pollfd.
            let rc = unsafe { libc::poll(&mut p, 1, ms) };
            if rc < 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(io(&self.device, "poll", e));
            }
            if rc == 0 {
                if let Some(hook) = self.on_wait {
                    hook();
                }
                continue;
            }
            if p.revents & (libc::POLLERR | libc::POLLHUP) != 0 && p.revents & libc::POLLIN == 0 {
                tracing::warn!(device = %self.device.display(), "the V4L2 device went away: end of stream");
                return Ok(None);
            }
            let mut b = sys::Buffer::capture(0);
            // SAFETY: `b` is a `v4l2_buffer`, as VIDIOC_DQBUF expects.
            match unsafe { sys::ioctl(raw, sys::VIDIOC_DQBUF, &mut b) } {
                Ok(()) => return Ok(Some(b)),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
                Err(e) if e.raw_os_error() == Some(libc::ENODEV) => {
                    tracing::warn!(device = %self.device.display(), "the V4L2 device went away: end of stream");
                    return Ok(None);
                }
                Err(e) => return Err(io(&self.device, "VIDIOC_DQBUF", e)),
            }
        }
    }

    fn requeue(&mut self, mut b: sys::Buffer) -> Result<(), DatasetError> {
        // SAFETY: `b` is the `v4l2_buffer` the driver handed out.
        unsafe { sys::ioctl(self.fd.as_raw_fd(), sys::VIDIOC_QBUF, &mut b) }
            .map_err(|e| io(&self.device, "VIDIOC_QBUF", e))
    }

    /// Converts the filled buffer `b` into `frame`.
    fn convert(&mut self, b: &sys::Buffer, frame: &mut Frame) -> Result<(), String> {
        if b.flags & sys::BUF_FLAG_ERROR != 0 {
            return Err("the driver marked the frame damaged".into());
        }
        let map = self
            .maps
            .get(b.index as usize)
            .ok_or_else(|| format!("buffer index {} of {}", b.index, self.maps.len()))?;
        let used = (b.bytesused as usize).min(map.len);
        // SAFETY: the driver filled `used` ≤ `map.len` bytes of this mapping and does not
        // write it again until the buffer is queued back (after this borrow ends).
        let data = unsafe { std::slice::from_raw_parts(map.ptr as *const u8, used) };
        let (w, h) = (self.info_width(), self.info_height());
        match self.wire {
            WireFormat::Yuyv => {
                yuyv_to(data, w, h, self.stride, self.out_format, &mut frame.pixels)?;
            }
            WireFormat::Mjpeg => {
                let want = match self.out_format {
                    PixelFormat::Gray8 => OutputFormat::Gray8,
                    PixelFormat::Rgb8 => OutputFormat::Rgb8,
                };
                let d = self
                    .decoder
                    .decode_image_bytes(data, want, &mut frame.pixels)?;
                if (d.width, d.height) != (w, h) {
                    return Err(format!(
                        "MJPEG frame of {}×{}, expected {w}×{h}",
                        d.width, d.height
                    ));
                }
            }
        }
        frame.width = w;
        frame.height = h;
        frame.format = self.out_format;
        Ok(())
    }

    fn info_width(&self) -> u32 {
        self.info.camera.as_ref().map_or(0, |c| c.width)
    }

    fn info_height(&self) -> u32 {
        self.info.camera.as_ref().map_or(0, |c| c.height)
    }
}

impl Drop for V4l2Source {
    fn drop(&mut self) {
        if self.streaming {
            let mut t = sys::BUF_TYPE_VIDEO_CAPTURE as i32;
            // SAFETY: VIDIOC_STREAMOFF takes a pointer to the buffer type (int).
            let _ = unsafe { sys::ioctl(self.fd.as_raw_fd(), sys::VIDIOC_STREAMOFF, &mut t) };
        }
    }
}

impl FrameSource for V4l2Source {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn position(&self) -> u64 {
        self.pos
    }

    /// A camera cannot go back. Before the first frame, `seek` only numbers the next frame (a
    /// restarted camera continues its numbering); afterwards it captures and drops frames up
    /// to `seq`.
    fn seek(&mut self, seq: u64) -> Result<(), DatasetError> {
        if !self.read_any {
            self.pos = seq;
            return Ok(());
        }
        if seq < self.pos {
            return Err(DatasetError::SeekOutOfRange { seq, len: self.pos });
        }
        while self.pos < seq {
            match self.dequeue()? {
                Some(b) => self.requeue(b)?,
                None => {
                    self.eof = true;
                    return Ok(());
                }
            }
            self.pos += 1;
        }
        Ok(())
    }

    fn read_next(&mut self, frame: &mut Frame) -> Result<bool, DatasetError> {
        if self.eof {
            return Ok(false);
        }
        self.read_any = true;
        let b = match self.dequeue() {
            Ok(Some(b)) => b,
            Ok(None) => {
                self.eof = true;
                return Ok(false);
            }
            Err(e @ DatasetError::StreamGap { .. }) => {
                self.pos += 1;
                return Err(e);
            }
            Err(e) => return Err(e),
        };
        let converted = self.convert(&b, frame);
        self.requeue(b)?;
        let seq = self.pos;
        self.pos += 1;
        if let Err(reason) = converted {
            return Err(DatasetError::CorruptFrame {
                seq,
                path: self.device.clone(),
                reason,
            });
        }
        // The driver's capture time; a driver that leaves it zero gets the arrival time.
        let t = match b.timestamp.tv_sec as f64 + b.timestamp.tv_usec as f64 * 1e-6 {
            0.0 => self.opened.elapsed().as_secs_f64(),
            t => t,
        };
        let t0 = *self.t0.get_or_insert(t);
        frame.seq = seq;
        frame.timestamp = t - t0;
        frame.depth.clear();
        frame.image_path.clear();
        Ok(true)
    }
}

fn open_device(dev: &Path) -> Result<OwnedFd, DatasetError> {
    use std::os::unix::fs::OpenOptionsExt;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(dev)
        .map_err(|e| io(dev, "open", e))?;
    Ok(OwnedFd::from(file))
}

/// Checks that `fd` is a V4L2 video capture device that can stream.
fn query_capture_device(fd: i32, dev: &Path) -> Result<(), DatasetError> {
    // SAFETY: all-zero bytes are a valid `v4l2_capability`.
    let mut cap: sys::Capability = unsafe { std::mem::zeroed() };
    // SAFETY: `cap` is a `v4l2_capability`, as VIDIOC_QUERYCAP expects.
    if let Err(e) = unsafe { sys::ioctl(fd, sys::VIDIOC_QUERYCAP, &mut cap) } {
        return Err(DatasetError::PipeSpec {
            spec: format!("{PREFIX}{}", dev.display()),
            reason: format!("not a V4L2 device (VIDIOC_QUERYCAP: {e})"),
        });
    }
    let caps = if cap.capabilities & sys::CAP_DEVICE_CAPS != 0 {
        cap.device_caps
    } else {
        cap.capabilities
    };
    let need = sys::CAP_VIDEO_CAPTURE | sys::CAP_STREAMING;
    if caps & need != need {
        let name = String::from_utf8_lossy(&cap.card);
        return Err(DatasetError::PipeSpec {
            spec: format!("{PREFIX}{}", dev.display()),
            reason: format!(
                "{} is not a streaming video capture device (capabilities {caps:#x})",
                name.trim_end_matches('\0')
            ),
        });
    }
    Ok(())
}

/// Sets `width × height` in the asked format (YUYV then MJPEG when `None`); the size the
/// driver grants must be the one asked for.
fn set_format(
    fd: i32,
    dev: &Path,
    want: Option<WireFormat>,
    width: u32,
    height: u32,
) -> Result<(WireFormat, sys::PixFormat), DatasetError> {
    let spec = format!("{PREFIX}{}", dev.display());
    let tries: &[WireFormat] = match want {
        Some(WireFormat::Yuyv) => &[WireFormat::Yuyv],
        Some(WireFormat::Mjpeg) => &[WireFormat::Mjpeg],
        None => &[WireFormat::Yuyv, WireFormat::Mjpeg],
    };
    let mut granted = Vec::new();
    for &w in tries {
        let mut f = sys::Format {
            type_: sys::BUF_TYPE_VIDEO_CAPTURE,
            fmt: sys::FormatUnion { raw: [0; 200] },
        };
        f.fmt.pix = sys::PixFormat {
            width,
            height,
            pixelformat: w.fourcc(),
            field: sys::FIELD_NONE,
            ..Default::default()
        };
        // SAFETY: `f` is a `v4l2_format`, as VIDIOC_S_FMT expects.
        unsafe { sys::ioctl(fd, sys::VIDIOC_S_FMT, &mut f) }
            .map_err(|e| io(dev, "VIDIOC_S_FMT", e))?;
        // SAFETY: for a capture type the driver wrote the `pix` member.
        let pix = unsafe { f.fmt.pix };
        let got = WireFormat::of_fourcc(pix.pixelformat);
        if got == Some(w) {
            if (pix.width, pix.height) != (width, height) {
                return Err(DatasetError::PipeSpec {
                    spec,
                    reason: format!(
                        "the camera gives {}×{} in {w:?}, the intrinsics ([camera.intrinsics]) are for {width}×{height}",
                        pix.width, pix.height
                    ),
                });
            }
            return Ok((w, pix));
        }
        granted.push(fourcc_name(pix.pixelformat));
    }
    Err(DatasetError::PipeSpec {
        spec,
        reason: format!(
            "the camera refused {tries:?} (it offered {}); sol reads YUYV and MJPEG",
            granted.join(", ")
        ),
    })
}

/// Asks for `rate_hz`; returns the rate granted (the asked one when the driver cannot say).
fn set_rate(fd: i32, rate_hz: f64) -> f64 {
    let mut p = sys::StreamParm {
        type_: sys::BUF_TYPE_VIDEO_CAPTURE,
        parm: sys::ParmUnion { raw: [0; 200] },
    };
    let (num, den) = rate_fraction(rate_hz);
    p.parm.capture = sys::CaptureParm {
        timeperframe: sys::Fract {
            numerator: num,
            denominator: den,
        },
        ..Default::default()
    };
    // SAFETY: `p` is a `v4l2_streamparm`, as VIDIOC_S_PARM expects.
    if let Err(e) = unsafe { sys::ioctl(fd, sys::VIDIOC_S_PARM, &mut p) } {
        tracing::warn!(error = %e, rate_hz, "the camera's frame rate cannot be set; assuming the asked rate");
        return rate_hz;
    }
    // SAFETY: for a capture type the driver wrote the `capture` member.
    let c = unsafe { p.parm.capture };
    if c.timeperframe.numerator == 0 || c.timeperframe.denominator == 0 {
        return rate_hz;
    }
    let got = f64::from(c.timeperframe.denominator) / f64::from(c.timeperframe.numerator);
    if (got - rate_hz).abs() > 0.01 * rate_hz {
        tracing::warn!(
            asked_hz = rate_hz,
            granted_hz = got,
            "the camera runs at another frame rate"
        );
    }
    got
}

/// `1 / rate_hz` as a fraction `numerator / denominator` (e.g. 30 → 1/30, 29.97 → 1000/29970).
fn rate_fraction(rate_hz: f64) -> (u32, u32) {
    if rate_hz.fract().abs() < 1e-9 && rate_hz >= 1.0 && rate_hz <= f64::from(u32::MAX) {
        (1, rate_hz as u32)
    } else {
        (
            1000,
            (rate_hz * 1000.0).round().clamp(1.0, f64::from(u32::MAX)) as u32,
        )
    }
}

fn fourcc_name(code: u32) -> String {
    code.to_le_bytes().iter().map(|&b| b as char).collect()
}

/// Requests [`BUFFERS`] memory-mapped buffers and maps them.
fn map_buffers(fd: i32, dev: &Path) -> Result<Vec<Mapping>, DatasetError> {
    let mut req = sys::RequestBuffers {
        count: BUFFERS,
        type_: sys::BUF_TYPE_VIDEO_CAPTURE,
        memory: sys::MEMORY_MMAP,
        ..Default::default()
    };
    // SAFETY: `req` is a `v4l2_requestbuffers`, as VIDIOC_REQBUFS expects.
    unsafe { sys::ioctl(fd, sys::VIDIOC_REQBUFS, &mut req) }
        .map_err(|e| io(dev, "VIDIOC_REQBUFS", e))?;
    if req.count < 2 {
        return Err(io(
            dev,
            "VIDIOC_REQBUFS",
            std::io::Error::other(format!("only {} buffer(s) granted", req.count)),
        ));
    }
    let mut maps = Vec::with_capacity(req.count as usize);
    for i in 0..req.count {
        let mut b = sys::Buffer::capture(i);
        // SAFETY: `b` is a `v4l2_buffer`, as VIDIOC_QUERYBUF expects.
        unsafe { sys::ioctl(fd, sys::VIDIOC_QUERYBUF, &mut b) }
            .map_err(|e| io(dev, "VIDIOC_QUERYBUF", e))?;
        let len = b.length as usize;
        // SAFETY: for MMAP buffers the driver wrote `m.offset`.
        let offset = unsafe { b.m.offset };
        // SAFETY: maps `len` bytes of the device at the offset the driver gave; checked below.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                offset as libc::off_t,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(io(dev, "mmap", std::io::Error::last_os_error()));
        }
        maps.push(Mapping { ptr, len });
    }
    Ok(maps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sol_geometry::PinholeCamera;

    fn opts() -> OpenOptions {
        OpenOptions {
            config_camera: Some(PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap()),
            ..Default::default()
        }
    }

    #[test]
    fn spec_parses_device_and_format() {
        let s = V4l2Spec::parse("v4l2:/dev/video0").unwrap();
        assert_eq!((s.device, s.format), (PathBuf::from("/dev/video0"), None));
        let s = V4l2Spec::parse("v4l2:/dev/video2:mjpeg").unwrap();
        assert_eq!(s.format, Some(WireFormat::Mjpeg));
        assert_eq!(s.device, PathBuf::from("/dev/video2"));
        assert_eq!(
            V4l2Spec::parse("v4l2:/dev/v:yuyv").unwrap().format,
            Some(WireFormat::Yuyv)
        );
        for bad in ["v4l2:", "v4l2:/dev/video0:h264", "pipe:/dev/video0"] {
            let e = V4l2Spec::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        assert!(is_v4l2("v4l2:/dev/video0") && !is_v4l2("pipe:1x1@1:gray8"));
    }

    #[test]
    fn a_missing_device_and_a_node_that_is_no_camera_are_clear_errors() {
        let stall = Duration::from_millis(100);
        let e = V4l2Source::open(
            V4l2Spec::parse("v4l2:/dev/video-none").unwrap(),
            &opts(),
            stall,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("V4L2 device") && e.contains("/dev/video-none"),
            "{e}"
        );
        let e = V4l2Source::open(V4l2Spec::parse("v4l2:/dev/null").unwrap(), &opts(), stall)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("not a V4L2 device") && e.contains("/dev/null"),
            "{e}"
        );
        let e = V4l2Source::open(
            V4l2Spec::parse("v4l2:/dev/null").unwrap(),
            &OpenOptions::default(),
            stall,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("[camera.intrinsics]"), "{e}");
    }

    #[test]
    fn frame_rates_become_v4l2_fractions() {
        assert_eq!(rate_fraction(30.0), (1, 30));
        assert_eq!(rate_fraction(29.97), (1000, 29970));
        assert_eq!(rate_fraction(0.5), (1000, 500));
        assert_eq!(fourcc_name(sys::PIX_FMT_YUYV), "YUYV");
    }

    #[test]
    fn an_mjpeg_frame_decodes_into_the_frame_format() {
        let (w, h) = (16u32, 8u32);
        let rgb: Vec<u8> = (0..w * h).flat_map(|i| [(i * 2) as u8, 100, 200]).collect();
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode(&rgb, w, h, image::ExtendedColorType::Rgb8)
            .unwrap();
        let mut dec = Decoder::default();
        let mut out = Vec::new();
        let d = dec
            .decode_image_bytes(&jpeg, OutputFormat::Rgb8, &mut out)
            .unwrap();
        assert_eq!((d.width, d.height, out.len()), (w, h, rgb.len()));
        let err: f64 = out
            .iter()
            .zip(&rgb)
            .map(|(a, b)| (f64::from(*a) - f64::from(*b)).abs())
            .sum::<f64>()
            / rgb.len() as f64;
        assert!(err < 6.0, "mean abs error {err}");
        assert!(dec
            .decode_image_bytes(&jpeg[..jpeg.len() / 2], OutputFormat::Rgb8, &mut out)
            .is_err());
    }
}
