//! A raw frame pipe: `pipe:WIDTHxHEIGHT@FPS:rgb24|gray8[:PATH]` — tightly packed frames of
//! `WIDTH × HEIGHT × 3` (rgb24) or `× 1` (gray8) bytes, back to back, on stdin (`PATH` absent or
//! `-`) or a FIFO, so any camera SDK, `ffmpeg -f rawvideo` or GStreamer `filesink` can feed sol.
//!
//! A live stream has no calibration file: the intrinsics come from the config's
//! `[camera.intrinsics]` (required, and for this size). Frames are numbered in arrival order
//! and stamped with their arrival time (seconds since the first frame). Reading never blocks
//! for good:
//! - the writer closing the pipe at a frame boundary is the end of the stream; closing it in
//!   the middle of a frame (a truncated stream) too, with a warning naming the bytes lost;
//! - no byte for `stall` (the stream stalled) is a per-frame error
//!   ([`DatasetError::StreamGap`]): the caller counts a gap and reads on; a partial frame
//!   stays buffered, so the stream stays aligned when the writer resumes.
//!
//! A FIFO is opened without blocking (no writer yet is fine) and waited on with `poll(2)`.

use crate::calib::CalibrationOrigin;
use crate::error::DatasetError;
use crate::frame::{Frame, PixelFormat};
use crate::source::{DatasetKind, FrameSource, OpenOptions, SourceInfo};
use std::io::Read;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Prefix of a pipe source string.
pub const PREFIX: &str = "pipe:";

/// A parsed pipe source string.
#[derive(Debug, Clone, PartialEq)]
pub struct PipeSpec {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Nominal frame rate, Hz.
    pub fps: f64,
    /// Pixel layout of the frames.
    pub format: PixelFormat,
    /// The FIFO (or file) to read; `None` = stdin.
    pub path: Option<PathBuf>,
}

/// True when `source` names a pipe (starts with [`PREFIX`]).
pub fn is_pipe(source: &str) -> bool {
    source.starts_with(PREFIX)
}

impl PipeSpec {
    /// Parses `pipe:WIDTHxHEIGHT@FPS:rgb24|gray8[:PATH]`.
    pub fn parse(source: &str) -> Result<Self, DatasetError> {
        let bad = |reason: String| DatasetError::PipeSpec {
            spec: source.to_string(),
            reason,
        };
        let rest = source
            .strip_prefix(PREFIX)
            .ok_or_else(|| bad(format!("does not start with {PREFIX:?}")))?;
        let mut parts = rest.splitn(3, ':');
        let geometry = parts.next().unwrap_or("");
        let format = parts
            .next()
            .ok_or_else(|| bad("no pixel format (rgb24 or gray8)".into()))?;
        let path = parts.next();
        let (size, fps) = geometry
            .split_once('@')
            .ok_or_else(|| bad(format!("{geometry:?} is not WIDTHxHEIGHT@FPS")))?;
        let (w, h) = size
            .split_once('x')
            .ok_or_else(|| bad(format!("{size:?} is not WIDTHxHEIGHT")))?;
        let dim = |s: &str, what: &str| match s.parse::<u32>() {
            Ok(v) if (1..=16384).contains(&v) => Ok(v),
            _ => Err(bad(format!("{what} {s:?} is not a number in 1..=16384"))),
        };
        let width = dim(w, "width")?;
        let height = dim(h, "height")?;
        let fps = match fps.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => v,
            _ => return Err(bad(format!("rate {fps:?} is not a positive number"))),
        };
        let format = match format {
            "rgb24" => PixelFormat::Rgb8,
            "gray8" => PixelFormat::Gray8,
            other => {
                return Err(bad(format!(
                    "pixel format {other:?} (expected rgb24 or gray8)"
                )))
            }
        };
        let path = match path {
            None | Some("-") => None,
            Some("") => return Err(bad("empty path (use - for stdin)".into())),
            Some(p) => Some(PathBuf::from(p)),
        };
        Ok(Self {
            width,
            height,
            fps,
            format,
            path,
        })
    }

    /// Bytes of one frame.
    pub fn frame_bytes(&self) -> usize {
        self.width as usize * self.height as usize * self.format.bytes_per_pixel()
    }

    /// What the source string names, for messages (`stdin` or the path).
    pub fn name(&self) -> String {
        self.path
            .as_deref()
            .map_or_else(|| "stdin".to_string(), |p| p.display().to_string())
    }
}

/// A [`FrameSource`] reading raw frames from a pipe.
#[derive(Debug)]
pub struct PipeSource {
    info: SourceInfo,
    spec: PipeSpec,
    /// Our own descriptor of the FIFO, or a duplicate of stdin.
    fd: std::fs::File,
    stall: Duration,
    /// The frame being filled; `filled` bytes of it are in.
    buf: Vec<u8>,
    filled: usize,
    pos: u64,
    read_any: bool,
    eof: bool,
    t0: Option<Instant>,
    on_wait: Option<fn()>,
}

/// Longest single wait for the pipe: the wait hook runs at least this often.
const WAIT_SLICE: Duration = Duration::from_millis(100);

impl PipeSource {
    /// Opens the pipe of `spec` (`opts.config_camera` must give intrinsics of its size); a gap
    /// is reported after `stall` without a byte.
    pub fn open(spec: PipeSpec, opts: &OpenOptions, stall: Duration) -> Result<Self, DatasetError> {
        let name = PathBuf::from(spec.name());
        let camera = opts.config_camera.ok_or(DatasetError::Missing {
            what: "[camera.intrinsics] in the config (a pipe carries no calibration)",
            path: name.clone(),
        })?;
        if (camera.width, camera.height) != (spec.width, spec.height) {
            return Err(DatasetError::ConfigCalibration {
                key: if camera.width != spec.width {
                    "width"
                } else {
                    "height"
                },
                images: name,
                reason: format!(
                    "intrinsics are for {}×{} but the pipe carries {}×{}",
                    camera.width, camera.height, spec.width, spec.height
                ),
            });
        }
        let fd = match &spec.path {
            Some(p) => open_fifo(p)?,
            None => dup_stdin()?,
        };
        let info = SourceInfo {
            kind: DatasetKind::Pipe,
            root: PathBuf::from(format!("{PREFIX}{}", spec.name())),
            frames: u64::MAX,
            camera: Some(camera),
            calibration: CalibrationOrigin::Config,
            depth_factor: opts.depth_factor,
            rate_hz: spec.fps,
            depth: false,
            ground_truth: None,
            gt_times: None,
        };
        Ok(Self {
            buf: vec![0; spec.frame_bytes()],
            info,
            spec,
            fd,
            stall,
            filled: 0,
            pos: 0,
            read_any: false,
            eof: false,
            t0: None,
            on_wait: None,
        })
    }

    /// Calls `hook` at least every 100 ms while a read waits for the writer (the camera marks
    /// its main loop's progress: waiting for a live stream is not a hang).
    pub fn with_wait_hook(mut self, hook: fn()) -> Self {
        self.on_wait = Some(hook);
        self
    }

    /// Fills `self.buf` to a whole frame. `Ok(true)`: a frame is in; `Ok(false)`: the writer
    /// closed the pipe; `Err(StreamGap)`: nothing arrived for `stall`.
    fn fill(&mut self) -> Result<bool, DatasetError> {
        let mut since = Instant::now();
        while self.filled < self.buf.len() {
            let left = self.stall.saturating_sub(since.elapsed());
            if left.is_zero() {
                return Err(DatasetError::StreamGap {
                    seq: self.pos,
                    source_name: self.spec.name(),
                    waited_ms: self.stall.as_millis() as u64,
                    buffered: self.filled,
                });
            }
            if !wait_readable(&self.fd, left.min(WAIT_SLICE)).map_err(|e| self.io(e))? {
                if let Some(hook) = self.on_wait {
                    hook();
                }
                continue;
            }
            match self.fd.read(&mut self.buf[self.filled..]) {
                Ok(0) => {
                    self.eof = true;
                    if self.filled > 0 {
                        tracing::warn!(
                            source = self.spec.name(),
                            bytes = self.filled,
                            frame_bytes = self.buf.len(),
                            "the pipe closed in the middle of a frame: the partial frame is dropped"
                        );
                    }
                    return Ok(false);
                }
                Ok(n) => {
                    self.filled += n;
                    since = Instant::now();
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => return Err(self.io(e)),
            }
        }
        Ok(true)
    }

    fn io(&self, source: std::io::Error) -> DatasetError {
        DatasetError::Io {
            path: PathBuf::from(self.spec.name()),
            source,
        }
    }
}

impl FrameSource for PipeSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn position(&self) -> u64 {
        self.pos
    }

    /// A live stream cannot go back. Before the first frame was read, `seek` only numbers the
    /// next frame (a restarted camera continues its numbering); afterwards it reads and drops
    /// the frames up to `seq` (frame stride, drops).
    fn seek(&mut self, seq: u64) -> Result<(), DatasetError> {
        if !self.read_any {
            self.pos = seq;
            return Ok(());
        }
        if seq < self.pos {
            return Err(DatasetError::SeekOutOfRange { seq, len: self.pos });
        }
        while self.pos < seq {
            if !self.fill()? {
                return Ok(());
            }
            self.filled = 0;
            self.pos += 1;
        }
        Ok(())
    }

    fn read_next(&mut self, frame: &mut Frame) -> Result<bool, DatasetError> {
        if self.eof {
            return Ok(false);
        }
        self.read_any = true;
        match self.fill() {
            Ok(true) => {}
            Ok(false) => return Ok(false),
            Err(e @ DatasetError::StreamGap { .. }) => {
                // The gap takes the sequence number of the frame that did not come.
                self.pos += 1;
                return Err(e);
            }
            Err(e) => return Err(e),
        }
        let now = Instant::now();
        let t0 = *self.t0.get_or_insert(now);
        self.filled = 0;
        frame.seq = self.pos;
        frame.timestamp = now.duration_since(t0).as_secs_f64();
        frame.width = self.spec.width;
        frame.height = self.spec.height;
        frame.format = self.spec.format;
        frame.pixels.clear();
        frame.pixels.extend_from_slice(&self.buf);
        frame.depth.clear();
        frame.image_path.clear();
        self.pos += 1;
        Ok(true)
    }
}

/// Opens a FIFO for reading without waiting for a writer (`O_NONBLOCK` for the open only).
fn open_fifo(path: &Path) -> Result<std::fs::File, DatasetError> {
    use std::os::unix::fs::OpenOptionsExt;
    if !path.exists() {
        return Err(DatasetError::Missing {
            what: "pipe (FIFO)",
            path: path.to_path_buf(),
        });
    }
    let io = |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(io)?;
    // Our own open file description: back to blocking reads (every read follows a poll).
    let fd = file.as_raw_fd();
    // SAFETY: fcntl on a descriptor this function owns.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
    // SAFETY: as above.
    if flags < 0 || unsafe { libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK) } < 0 {
        return Err(io(std::io::Error::last_os_error()));
    }
    Ok(file)
}

/// A duplicate of stdin (the process's stdin is left as it is).
fn dup_stdin() -> Result<std::fs::File, DatasetError> {
    // SAFETY: dup of fd 0; the result is checked and owned below.
    let fd = unsafe { libc::dup(libc::STDIN_FILENO) };
    if fd < 0 {
        return Err(DatasetError::Io {
            path: PathBuf::from("stdin"),
            source: std::io::Error::last_os_error(),
        });
    }
    // SAFETY: `fd` is a fresh descriptor nobody else owns.
    Ok(std::fs::File::from(unsafe { OwnedFd::from_raw_fd(fd) }))
}

/// Waits until `fd` is readable or hung up (a read will not block); false after `timeout`.
fn wait_readable(fd: &std::fs::File, timeout: Duration) -> std::io::Result<bool> {
    let mut p = libc::pollfd {
        fd: fd.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = timeout.as_millis().clamp(1, i32::MAX as u128) as libc::c_int;
    // SAFETY: one valid pollfd.
    let rc = unsafe { libc::poll(&mut p, 1, ms) };
    if rc < 0 {
        let e = std::io::Error::last_os_error();
        return if e.kind() == std::io::ErrorKind::Interrupted {
            Ok(false)
        } else {
            Err(e)
        };
    }
    Ok(rc > 0 && p.revents & (libc::POLLIN | libc::POLLHUP | libc::POLLERR) != 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sol_geometry::PinholeCamera;
    use std::io::Write;

    fn opts(w: u32, h: u32) -> OpenOptions {
        OpenOptions {
            config_camera: Some(
                PinholeCamera::new(50.0, 50.0, w as f64 / 2.0, h as f64 / 2.0, w, h).unwrap(),
            ),
            ..Default::default()
        }
    }

    fn fifo(dir: &Path) -> PathBuf {
        let p = dir.join("frames.fifo");
        let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        p
    }

    #[test]
    fn parses_the_source_string() {
        let s = PipeSpec::parse("pipe:640x480@30:rgb24").unwrap();
        assert_eq!(
            (s.width, s.height, s.fps, s.format),
            (640, 480, 30.0, PixelFormat::Rgb8)
        );
        assert_eq!((s.path.as_deref(), s.frame_bytes()), (None, 640 * 480 * 3));
        let s = PipeSpec::parse("pipe:752x480@20.5:gray8:run/cam.fifo").unwrap();
        assert_eq!(s.format, PixelFormat::Gray8);
        assert_eq!(s.path.as_deref(), Some(Path::new("run/cam.fifo")));
        assert_eq!(PipeSpec::parse("pipe:4x4@1:gray8:-").unwrap().path, None);
        for bad in [
            "pipe:640x480@30",
            "pipe:640x480:rgb24",
            "pipe:640@30:rgb24",
            "pipe:0x480@30:rgb24",
            "pipe:640x480@0:rgb24",
            "pipe:640x480@30:yuyv",
            "pipe:640x480@30:gray8:",
            "v4l2:video0",
        ] {
            let e = PipeSpec::parse(bad).unwrap_err();
            assert!(e.to_string().contains(bad), "{bad}: {e}");
        }
    }

    #[test]
    fn needs_config_intrinsics_of_its_size() {
        let spec = PipeSpec::parse("pipe:4x2@10:gray8:nonexistent/cam.fifo").unwrap();
        let e = PipeSource::open(
            spec.clone(),
            &OpenOptions::default(),
            Duration::from_secs(1),
        )
        .unwrap_err();
        assert!(e.to_string().contains("camera.intrinsics"), "{e}");
        let e = PipeSource::open(spec.clone(), &opts(4, 3), Duration::from_secs(1)).unwrap_err();
        assert!(
            matches!(e, DatasetError::ConfigCalibration { key: "height", .. }),
            "{e}"
        );
        let e = PipeSource::open(spec, &opts(4, 2), Duration::from_secs(1)).unwrap_err();
        assert!(matches!(e, DatasetError::Missing { .. }), "{e}");
    }

    /// Whole frames in order, a stall as a counted gap (the partial frame kept, so the stream
    /// stays aligned), a truncated last frame and the writer's close as the end.
    #[test]
    fn frames_a_stall_and_a_truncated_end() {
        let tmp = tempfile::tempdir().unwrap();
        let path = fifo(tmp.path());
        let spec = PipeSpec::parse(&format!("pipe:4x2@10:gray8:{}", path.display())).unwrap();
        // Opening does not wait for a writer.
        let mut src = PipeSource::open(spec, &opts(4, 2), Duration::from_millis(150)).unwrap();
        let writer = std::thread::spawn(move || {
            let mut w = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
            w.write_all(&[1; 8]).unwrap();
            w.write_all(&[2; 3]).unwrap();
            w.flush().unwrap();
            std::thread::sleep(Duration::from_millis(400));
            w.write_all(&[2; 5]).unwrap();
            w.write_all(&[3; 8]).unwrap();
            w.write_all(&[4; 5]).unwrap();
        });
        let mut f = Frame::default();
        // The writer may take a moment to open: a gap or two before the first frame is fine.
        let mut gaps = 0;
        let mut frames = Vec::new();
        loop {
            match src.read_next(&mut f) {
                Ok(true) => frames.push((f.seq, f.pixels.clone())),
                Ok(false) => break,
                Err(DatasetError::StreamGap { .. }) => gaps += 1,
                Err(e) => panic!("{e}"),
            }
            assert!(gaps < 20, "no end");
        }
        writer.join().unwrap();
        let values: Vec<u8> = frames.iter().map(|(_, p)| p[0]).collect();
        assert_eq!(values, vec![1, 2, 3], "{frames:?}");
        assert!(frames
            .iter()
            .all(|(_, p)| p.len() == 8 && p.iter().all(|&b| b == p[0])));
        assert!(gaps >= 1, "the 400 ms stall is a gap");
        // Gaps take sequence numbers: frames keep increasing numbers with holes.
        assert!(frames.windows(2).all(|w| w[1].0 > w[0].0));
        assert_eq!(frames.last().unwrap().0 as usize, frames.len() - 1 + gaps);
        assert!(!src.read_next(&mut f).unwrap(), "stays at the end");
    }

    /// Before the first read, seek numbers the stream (a restarted camera); afterwards it
    /// drops frames (stride).
    #[test]
    fn seek_numbers_then_skips() {
        let tmp = tempfile::tempdir().unwrap();
        let path = fifo(tmp.path());
        let spec = PipeSpec::parse(&format!("pipe:2x1@10:gray8:{}", path.display())).unwrap();
        let mut src = PipeSource::open(spec, &opts(2, 1), Duration::from_secs(5)).unwrap();
        let writer = std::thread::spawn(move || {
            let mut w = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
            for v in 0..6u8 {
                w.write_all(&[v, v]).unwrap();
            }
        });
        src.seek(100).unwrap();
        let mut f = Frame::default();
        assert!(src.read_next(&mut f).unwrap());
        assert_eq!((f.seq, f.pixels[0]), (100, 0));
        src.seek(103).unwrap();
        assert!(src.read_next(&mut f).unwrap());
        assert_eq!((f.seq, f.pixels[0]), (103, 3));
        assert!(src.seek(50).is_err());
        writer.join().unwrap();
        assert!(src.read_next(&mut f).unwrap());
        assert!(src.read_next(&mut f).unwrap());
        assert_eq!(f.pixels[0], 5);
        assert!(!src.read_next(&mut f).unwrap());
    }
}
