//! Trajectories on disk: TUM (`t tx ty tz qx qy qz qw`), KITTI (3×4 row-major per line) and
//! EuRoC / ASL ground-truth CSV (`timestamp [ns], p x y z, q w x y z, …`).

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
    /// EuRoC / ASL (`state_groundtruth_estimate0/data.csv`): `timestamp [ns]`, position
    /// `p_RS_R x y z`, quaternion `q_RS w x y z`, then any further columns (velocity, biases),
    /// comma separated, `#` header. The pose is the body (IMU) frame's, as EuRoC gives it;
    /// evo compares it with camera trajectories the same way.
    Euroc,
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
            TrajectoryFormat::Euroc => load_euroc(path),
        }
    }

    /// Writes the trajectory in the given format.
    pub fn write(&self, path: &Path, format: TrajectoryFormat) -> Result<(), DatasetError> {
        let text = match format {
            TrajectoryFormat::Tum => self.to_tum_string(),
            TrajectoryFormat::Kitti => self.to_kitti_string(),
            TrajectoryFormat::Euroc => self.to_euroc_string(),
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

    /// The EuRoC CSV text: the ground-truth header, then `timestamp [ns]` (seconds × 10⁹,
    /// rounded), position and quaternion (w first) with 9 decimals.
    pub fn to_euroc_string(&self) -> String {
        let mut s = String::with_capacity(64 + self.len() * 128);
        s.push_str(EUROC_HEADER);
        s.push('\n');
        for (t, p) in self.timestamps.iter().zip(&self.poses) {
            push_euroc_row(&mut s, *t, p);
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

/// Appends the EuRoC CSV row of one pose (no header): `timestamp [ns]` (seconds × 10⁹,
/// rounded), position and quaternion (w first) with 9 decimals, and a newline.
pub fn push_euroc_row(s: &mut String, t: f64, pose: &Isometry3<f64>) {
    let q = pose.rotation.quaternion();
    let v = pose.translation.vector;
    let _ = writeln!(
        s,
        "{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
        (t * 1e9).round() as i64,
        v.x,
        v.y,
        v.z,
        q.w,
        q.i,
        q.j,
        q.k
    );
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

/// Header line of an EuRoC ground-truth CSV, as [`Trajectory::to_euroc_string`] writes it.
pub const EUROC_HEADER: &str =
    "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []";

/// Loads an EuRoC / ASL ground-truth CSV ([`TrajectoryFormat::Euroc`]): timestamps in
/// seconds (from nanoseconds), poses body-to-world. At least 8 columns per line; a short or
/// non-finite line is an error naming the line, a zero quaternion too.
pub fn load_euroc(path: &Path) -> Result<Trajectory, DatasetError> {
    let text = read_text(path, "EuRoC ground-truth CSV")?;
    let mut traj = Trajectory::default();
    for (i, line) in text.lines().enumerate() {
        let Some(v) = fields(path, i + 1, line)? else {
            continue;
        };
        if v.len() < 8 {
            return Err(DatasetError::parse(
                path,
                i + 1,
                format!(
                    "{} values, expected at least 8 (timestamp, p x y z, q w x y z)",
                    v.len()
                ),
            ));
        }
        if v[..8].iter().any(|x| !x.is_finite()) {
            return Err(DatasetError::parse(path, i + 1, "non-finite value"));
        }
        let q = nalgebra::Quaternion::new(v[4], v[5], v[6], v[7]);
        if q.norm() < 1e-9 {
            return Err(DatasetError::parse(path, i + 1, "zero quaternion"));
        }
        traj.push(
            v[0] * 1e-9,
            Isometry3::from_parts(
                Vector3::new(v[1], v[2], v[3]).into(),
                UnitQuaternion::from_quaternion(q),
            ),
        );
    }
    Ok(traj)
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
        let pose = sol_geometry::isometry_from_3x4(&m)
            .map_err(|e| DatasetError::parse(path, i + 1, e.to_string()))?;
        traj.push(row as f64, pose);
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

    /// A real EuRoC header and line layout (V1_01_easy's first line, velocity and biases
    /// after the quaternion), written back in the format and read again.
    #[test]
    fn euroc_ground_truth_reads_and_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("data.csv");
        std::fs::write(
            &p,
            "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n\
             1403715273262142976,0.878612,2.142470,0.947262,0.060514,-0.828459,-0.058956,-0.553641,0.009474,-0.014009,-0.002842,-0.002229,0.020715,0.076680,-0.012492,0.547666,0.069073\n",
        )
        .unwrap();
        let t = Trajectory::load(&p, TrajectoryFormat::Euroc).unwrap();
        assert_eq!(t.len(), 1);
        assert!((t.timestamps[0] - 1_403_715_273.262_143).abs() < 1e-5);
        assert!(
            (t.poses[0].translation.vector - Vector3::new(0.878612, 2.142470, 0.947262)).norm()
                < 1e-12
        );
        let q = t.poses[0].rotation.quaternion();
        assert!((q.w - 0.060514).abs() < 1e-5 && (q.i + 0.828459).abs() < 1e-5);
        let out = dir.path().join("out.csv");
        t.write(&out, TrajectoryFormat::Euroc).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(text.starts_with(EUROC_HEADER));
        let back = Trajectory::load(&out, TrajectoryFormat::Euroc).unwrap();
        assert!((back.timestamps[0] - t.timestamps[0]).abs() < 1e-6);
        assert!(back.poses[0].rotation.angle_to(&t.poses[0].rotation) < 1e-8);
        for (bad, needle) in [
            ("1,2,3\n", "at least 8"),
            ("1,0,0,0,0,0,0,0\n", "zero quaternion"),
            ("1,0,0,nan,1,0,0,0\n", "non-finite"),
        ] {
            std::fs::write(&p, bad).unwrap();
            let e = Trajectory::load(&p, TrajectoryFormat::Euroc)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(needle) && e.contains("data.csv:1:"),
                "{bad:?}: {e}"
            );
        }
    }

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
