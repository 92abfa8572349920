//! Trajectory files written line by line and flushed (a crash loses nothing written), and
//! reloading them after a restart.

use nalgebra::Isometry3;
use sol_datasets::trajectory::{push_euroc_row, push_kitti_row, EUROC_HEADER};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

/// TUM (always), KITTI (for KITTI sources) and EuRoC CSV (for EuRoC/ASL sources) trajectory
/// writers: each source's trajectory also comes in its own field's format, so its ground truth
/// and tools (`evo_ape kitti`, `evo_ape euroc`) take it as it is.
///
/// TUM lines carry their timestamp, so a frame without a pose simply has no line. KITTI rows
/// carry none: there the writer keeps exactly one row per frame index, and a frame without a
/// pose (not tracked, or never seen because it was dropped) gets
/// [`sol_datasets::trajectory::KITTI_NO_POSE_ROW`], so no later pose shifts onto the wrong frame.
/// After a restart, frames already written are not written again.
pub struct TrajectoryWriter {
    tum: File,
    kitti: Option<File>,
    /// `trajectory.euroc.csv` and the timestamp of its last row (from the file on open).
    euroc: Option<(File, Option<f64>)>,
    /// Path of the TUM file.
    pub tum_path: PathBuf,
    /// Timestamp of the last TUM line (from the file on open).
    last_tum_time: Option<f64>,
    /// Frame index of the next KITTI row (= rows already in the file).
    next_kitti_row: u64,
    /// Reused text of the KITTI rows being written.
    row: String,
}

impl TrajectoryWriter {
    /// Opens (appending) `<out>/trajectory.tum` and the file of the source's own format:
    /// `<out>/trajectory.kitti` for [`TrajectoryFormats::kitti`], `<out>/trajectory.euroc.csv`
    /// (with the EuRoC header when new) for [`TrajectoryFormats::euroc`].
    pub fn open(out: &Path, formats: TrajectoryFormats) -> anyhow::Result<Self> {
        let TrajectoryFormats { kitti, euroc } = formats;
        std::fs::create_dir_all(out)?;
        let tum_path = out.join("trajectory.tum");
        let last_tum_time = last_pose(&tum_path).map(|(t, _)| t);
        let open = |p: &Path| OpenOptions::new().create(true).append(true).open(p);
        let tum = open(&tum_path)?;
        let (kitti, next_kitti_row) = if kitti {
            let path = out.join("trajectory.kitti");
            let rows = count_rows(&path)?;
            (Some(open(&path)?), rows)
        } else {
            (None, 0)
        };
        let euroc = if euroc {
            let path = out.join("trajectory.euroc.csv");
            let last = last_euroc_time(&path)?;
            let mut f = open(&path)?;
            if f.metadata()?.len() == 0 {
                writeln!(f, "{EUROC_HEADER}")?;
                f.flush()?;
            }
            Some((f, last))
        } else {
            None
        };
        Ok(Self {
            tum,
            kitti,
            euroc,
            tum_path,
            last_tum_time,
            next_kitti_row,
            row: String::with_capacity(256),
        })
    }

    /// Records frame `frame` (0-based dataset index) at time `t`: its camera-to-world pose, or
    /// `None` when the frame has no pose. Flushes, so a crash loses nothing written.
    pub fn write(
        &mut self,
        frame: u64,
        t: f64,
        pose: Option<&Isometry3<f64>>,
    ) -> anyhow::Result<()> {
        if let Some(p) = pose {
            if self.last_tum_time.is_none_or(|last| t > last) {
                let v = p.translation.vector;
                let q = p.rotation;
                writeln!(
                    self.tum,
                    "{t:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
                    v.x, v.y, v.z, q.i, q.j, q.k, q.w
                )?;
                self.tum.flush()?;
                self.last_tum_time = Some(t);
            }
            if let Some((f, last)) = self.euroc.as_mut() {
                if last.is_none_or(|l| t > l) {
                    self.row.clear();
                    push_euroc_row(&mut self.row, t, p);
                    f.write_all(self.row.as_bytes())?;
                    f.flush()?;
                    *last = Some(t);
                }
            }
        }
        if let Some(k) = self.kitti.as_mut() {
            if frame < self.next_kitti_row {
                return Ok(());
            }
            self.row.clear();
            while self.next_kitti_row < frame {
                push_kitti_row(&mut self.row, None);
                self.next_kitti_row += 1;
            }
            push_kitti_row(&mut self.row, pose);
            self.next_kitti_row += 1;
            k.write_all(self.row.as_bytes())?;
            k.flush()?;
        }
        Ok(())
    }
}

/// Which trajectory files a run writes besides `trajectory.tum`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrajectoryFormats {
    /// `trajectory.kitti`: one row per frame index (KITTI sources).
    pub kitti: bool,
    /// `trajectory.euroc.csv`: nanosecond timestamps, quaternion w first (EuRoC/ASL sources).
    pub euroc: bool,
}

impl TrajectoryFormats {
    /// The formats of a source: its own beside TUM.
    pub fn for_source(kind: sol_messages::SourceKind) -> Self {
        Self {
            kitti: kind == sol_messages::SourceKind::KittiOdometry,
            euroc: kind == sol_messages::SourceKind::Euroc,
        }
    }
}

/// Timestamp (seconds) of the last complete row of an existing EuRoC CSV file; `None` if the
/// file is missing or has no rows. A last row cut short by a crash mid-write is removed.
fn last_euroc_time(path: &Path) -> anyhow::Result<Option<f64>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    let complete = truncate_partial_line(path, &text)?;
    Ok(complete
        .lines()
        .rev()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.split(',').next()?.trim().parse::<i64>().ok())
        .map(|ns| ns as f64 * 1e-9))
}

/// The complete lines of `text` (the content of `path`); a trailing partial line is cut from
/// the file too, so the next row starts on a line of its own.
fn truncate_partial_line<'a>(path: &Path, text: &'a str) -> anyhow::Result<&'a str> {
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    if complete.len() != text.len() {
        OpenOptions::new()
            .write(true)
            .open(path)?
            .set_len(complete.len() as u64)?;
    }
    Ok(complete)
}

/// Rows (non-empty lines) of an existing KITTI file; 0 if it does not exist. A last row cut
/// short by a crash mid-write is removed, so its frame is written again (or marked no-pose).
fn count_rows(path: &Path) -> anyhow::Result<u64> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e.into()),
    };
    let complete = truncate_partial_line(path, &text)?;
    Ok(complete.lines().filter(|l| !l.trim().is_empty()).count() as u64)
}

/// The last pose of an existing TUM trajectory file (`None` if missing or empty).
pub fn last_pose(path: &Path) -> Option<(f64, Isometry3<f64>)> {
    let f = File::open(path).ok()?;
    let mut last = None;
    for line in BufReader::new(f).lines().map_while(Result::ok) {
        let v: Vec<f64> = line
            .split_whitespace()
            .filter_map(|s| s.parse().ok())
            .collect();
        if v.len() == 8 {
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                v[7], v[4], v[5], v[6],
            ));
            let t = nalgebra::Translation3::new(v[1], v[2], v[3]);
            last = Some((v[0], Isometry3::from_parts(t, q)));
        }
    }
    last
}

#[cfg(test)]
mod tests {
    use super::*;
    use sol_datasets::trajectory::load_kitti;

    const KITTI: TrajectoryFormats = TrajectoryFormats {
        kitti: true,
        euroc: false,
    };

    #[test]
    fn euroc_rows_in_nanoseconds_survive_a_restart_and_a_torn_row() {
        let dir = std::env::temp_dir().join(format!("sol-traj-euroc-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let formats = TrajectoryFormats::for_source(sol_messages::SourceKind::Euroc);
        assert_eq!(
            formats,
            TrajectoryFormats {
                kitti: false,
                euroc: true
            }
        );
        let t0 = 1_403_715_273.262_143; // V1_01_easy's first frame, seconds
        let mut w = TrajectoryWriter::open(&dir, formats).unwrap();
        w.write(0, t0, Some(&pose(0.0))).unwrap();
        w.write(1, t0 + 0.05, None).unwrap();
        w.write(2, t0 + 0.10, Some(&pose(2.0))).unwrap();
        drop(w);
        let csv = dir.join("trajectory.euroc.csv");
        let mut f = OpenOptions::new().append(true).open(&csv).unwrap();
        write!(f, "1403715273412142976,0.0").unwrap(); // torn by a crash
        drop(f);
        let mut w = TrajectoryWriter::open(&dir, formats).unwrap();
        w.write(2, t0 + 0.10, Some(&pose(99.0))).unwrap(); // re-sent: kept once
        w.write(3, t0 + 0.15, Some(&pose(3.0))).unwrap();
        drop(w);
        assert!(!dir.join("trajectory.kitti").exists());
        let t = sol_datasets::trajectory::load_euroc(&csv).unwrap();
        let xs: Vec<f64> = t.poses.iter().map(|p| p.translation.x).collect();
        assert_eq!(xs, vec![0.0, 2.0, 3.0]);
        // Nanosecond timestamps: within a microsecond of the frame times (f64 seconds).
        for (got, want) in t.timestamps.iter().zip([t0, t0 + 0.10, t0 + 0.15]) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
        let text = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(text.matches(EUROC_HEADER).count(), 1, "{text}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn pose(x: f64) -> Isometry3<f64> {
        Isometry3::translation(x, 0.0, 0.0)
    }

    #[test]
    fn kitti_rows_stay_on_their_frames_across_gaps_and_restarts() {
        let dir = std::env::temp_dir().join(format!("sol-traj-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut w = TrajectoryWriter::open(&dir, KITTI).unwrap();
        w.write(0, 0.0, Some(&pose(0.0))).unwrap();
        w.write(1, 0.1, None).unwrap(); // tracked, but no pose
        w.write(3, 0.3, Some(&pose(3.0))).unwrap(); // frame 2 never reached the SLAM
        drop(w);
        // A crash mid-row leaves half a line; the restarted writer drops it.
        let kitti = dir.join("trajectory.kitti");
        let mut f = OpenOptions::new().append(true).open(&kitti).unwrap();
        write!(f, "1.0 0.0 0.").unwrap();
        drop(f);
        let mut w = TrajectoryWriter::open(&dir, KITTI).unwrap();
        w.write(3, 0.3, Some(&pose(99.0))).unwrap(); // re-sent after the restart: kept once
        w.write(4, 0.4, Some(&pose(4.0))).unwrap();
        drop(w);

        let t = load_kitti(&kitti, None).unwrap();
        assert_eq!(t.timestamps, vec![0.0, 3.0, 4.0]);
        let xs: Vec<f64> = t.poses.iter().map(|p| p.translation.x).collect();
        assert_eq!(xs, vec![0.0, 3.0, 4.0]);
        let tum = sol_datasets::trajectory::load_tum(&dir.join("trajectory.tum")).unwrap();
        assert_eq!(tum.timestamps, vec![0.0, 0.3, 0.4]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
