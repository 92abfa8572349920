//! Trajectories on disk: TUM (`t tx ty tz qx qy qz qw`) and KITTI (3×4 row-major per line).

use crate::error::{read_text, DatasetError};
use sol_geometry::{Isometry3, UnitQuaternion, Vector3};
use std::fmt::Write as _;
use std::path::Path;

/// A timestamped sequence of camera-to-world poses.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// Timestamps in seconds (KITTI without `times.txt`: the pose index).
    pub timestamps: Vec<f64>,
    /// Camera-to-world poses, one per timestamp.
    pub poses: Vec<Isometry3<f64>>,
}

/// On-disk trajectory format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrajectoryFormat {
    /// TUM RGB-D: `timestamp tx ty tz qx qy qz qw`.
    Tum,
    /// KITTI odometry: 12 numbers per line, the top 3×4 of the 4×4 pose.
    Kitti,
}

impl Trajectory {
    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// True when there are no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Appends one pose.
    pub fn push(&mut self, t: f64, pose: Isometry3<f64>) {
        self.timestamps.push(t);
        self.poses.push(pose);
    }

    /// Loads a trajectory file in the given format (KITTI: timestamps = index).
    pub fn load(path: &Path, format: TrajectoryFormat) -> Result<Self, DatasetError> {
        match format {
            TrajectoryFormat::Tum => load_tum(path),
            TrajectoryFormat::Kitti => load_kitti(path, None),
        }
    }

    /// Writes the trajectory in the given format.
    pub fn write(&self, path: &Path, format: TrajectoryFormat) -> Result<(), DatasetError> {
        let text = match format {
            TrajectoryFormat::Tum => self.to_tum_string(),
            TrajectoryFormat::Kitti => self.to_kitti_string(),
        };
        write_atomic(path, text.as_bytes())
    }

    /// The TUM text (nanosecond-resolution timestamps, 9 significant decimals for poses).
    pub fn to_tum_string(&self) -> String {
        let mut s = String::with_capacity(self.len() * 96);
        for (t, p) in self.timestamps.iter().zip(&self.poses) {
            let q = p.rotation.quaternion();
            let v = p.translation.vector;
            let _ = writeln!(
                s,
                "{t:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
                v.x, v.y, v.z, q.i, q.j, q.k, q.w
            );
        }
        s
    }

    /// The KITTI text (12 numbers per line in `%e` style with 9 decimals).
    pub fn to_kitti_string(&self) -> String {
        let mut s = String::with_capacity(self.len() * 200);
        for p in &self.poses {
            push_kitti_row(&mut s, Some(p));
        }
        s
    }
}

/// Appends the KITTI row of one frame (the top 3×4 of its pose, `%e` style with 9 decimals, and
/// a newline); `None` gives [`KITTI_NO_POSE_ROW`], for a frame without a pose.
pub fn push_kitti_row(s: &mut String, pose: Option<&Isometry3<f64>>) {
    let Some(p) = pose else {
        s.push_str(KITTI_NO_POSE_ROW);
        s.push('\n');
        return;
    };
    let r = p.rotation.to_rotation_matrix();
    let t = p.translation.vector;
    for i in 0..3 {
        for j in 0..3 {
            let _ = write!(s, "{:.9e} ", r[(i, j)]);
        }
        let _ = write!(s, "{:.9e}", t[i]);
        s.push(if i == 2 { '\n' } else { ' ' });
    }
}

/// Writes `bytes` to `path` via a temporary file and rename, so readers never see half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let err = |e: std::io::Error| DatasetError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)
}

/// Splits a data line into numbers (whitespace or comma separated); `None` for comments/blank.
fn fields(path: &Path, line_no: usize, line: &str) -> Result<Option<Vec<f64>>, DatasetError> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') || line.starts_with('%') {
        return Ok(None);
    }
    line.split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| DatasetError::parse(path, line_no, format!("not a number: {t:?}")))
        })
        .collect::<Result<Vec<_>, _>>()
        .map(Some)
}

/// Loads a TUM trajectory (`timestamp tx ty tz qx qy qz qw`, `#` comments).
pub fn load_tum(path: &Path) -> Result<Trajectory, DatasetError> {
    let text = read_text(path, "TUM trajectory")?;
    let mut traj = Trajectory::default();
    for (i, line) in text.lines().enumerate() {
        let Some(v) = fields(path, i + 1, line)? else {
            continue;
        };
        if v.len() != 8 {
            return Err(DatasetError::parse(
                path,
                i + 1,
                format!("{} columns, expected 8", v.len()),
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(DatasetError::parse(path, i + 1, "non-finite value"));
        }
        let q = nalgebra::Quaternion::new(v[7], v[4], v[5], v[6]);
        if q.norm() < 1e-9 {
            return Err(DatasetError::parse(path, i + 1, "zero quaternion"));
        }
        let pose = Isometry3::from_parts(
            Vector3::new(v[1], v[2], v[3]).into(),
            UnitQuaternion::from_quaternion(q),
        );
        traj.push(v[0], pose);
    }
    Ok(traj)
}

/// Loads a KITTI pose file; timestamps from `times` when given (one per row), else the row index.
///
/// KITTI rows carry no timestamp, so a frame without a pose keeps its row as twelve `nan`
/// ([`KITTI_NO_POSE_ROW`]); such a row is skipped but still counts, so every later pose keeps
/// its frame index.
pub fn load_kitti(path: &Path, times: Option<&[f64]>) -> Result<Trajectory, DatasetError> {
    let text = read_text(path, "KITTI pose file")?;
    let mut traj = Trajectory::default();
    let mut rows = 0usize;
    for (i, line) in text.lines().enumerate() {
        let Some(v) = fields(path, i + 1, line)? else {
            continue;
        };
        if v.len() != 12 {
            return Err(DatasetError::parse(
                path,
                i + 1,
                format!("{} values, expected 12", v.len()),
            ));
        }
        let row = rows;
        rows += 1;
        if v.iter().all(|x| x.is_nan()) {
            continue;
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(DatasetError::parse(path, i + 1, "non-finite value"));
        }
        let mut m = [0.0; 12];
        m.copy_from_slice(&v);
        traj.push(row as f64, sol_geometry::isometry_from_3x4(&m));
    }
    if let Some(times) = times {
        if times.len() != rows {
            return Err(DatasetError::parse(
                path,
                0,
                format!("{rows} rows but {} timestamps", times.len()),
            ));
        }
        for t in &mut traj.timestamps {
            *t = times[*t as usize];
        }
    }
    Ok(traj)
}

/// The KITTI row of a frame that has no pose: twelve `nan`, so later rows keep their frame index.
pub const KITTI_NO_POSE_ROW: &str = "nan nan nan nan nan nan nan nan nan nan nan nan";

/// Reads one number per line (KITTI `times.txt`).
pub fn load_times(path: &Path) -> Result<Vec<f64>, DatasetError> {
    let text = read_text(path, "KITTI times.txt")?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        match fields(path, i + 1, line)? {
            Some(v) if v.len() == 1 => out.push(v[0]),
            Some(v) => {
                return Err(DatasetError::parse(
                    path,
                    i + 1,
                    format!("{} values, expected 1", v.len()),
                ))
            }
            None => {}
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tum_and_kitti_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = Trajectory::default();
        for i in 0..5 {
            let f = i as f64;
            let pose = Isometry3::new(
                Vector3::new(f, -2.0 * f, 0.5),
                Vector3::new(0.1 * f, 0.2, -0.3),
            );
            t.push(100.0 + f / 30.0, pose);
        }
        for fmt in [TrajectoryFormat::Tum, TrajectoryFormat::Kitti] {
            let p = dir.path().join("t.txt");
            t.write(&p, fmt).unwrap();
            let back = Trajectory::load(&p, fmt).unwrap();
            assert_eq!(back.len(), 5);
            for (a, b) in t.poses.iter().zip(&back.poses) {
                assert!(
                    (a.to_homogeneous() - b.to_homogeneous()).norm() < 1e-8,
                    "{fmt:?}"
                );
            }
            if fmt == TrajectoryFormat::Tum {
                for (a, b) in t.timestamps.iter().zip(&back.timestamps) {
                    assert!((a - b).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn bad_lines_name_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("gt.txt");
        std::fs::write(&p, "# c\n1 0 0 0 0 0 0 1\n2 0 0 x 0 0 0 1\n").unwrap();
        let e = load_tum(&p).unwrap_err().to_string();
        assert!(e.contains("gt.txt:3"), "{e}");
        assert!(matches!(
            load_tum(&dir.path().join("none.txt")),
            Err(DatasetError::Missing { .. })
        ));
    }
}
