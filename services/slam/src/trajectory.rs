//! Trajectory files written line by line and flushed (a crash loses nothing written), and
//! reloading them after a restart.

use nalgebra::Isometry3;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

/// TUM (always) and KITTI (for KITTI sources) trajectory writers.
pub struct TrajectoryWriter {
    tum: File,
    kitti: Option<File>,
    /// Path of the TUM file.
    pub tum_path: PathBuf,
}

impl TrajectoryWriter {
    /// Opens (appending) `<out>/trajectory.tum` and, if `kitti`, `<out>/trajectory.kitti`.
    pub fn open(out: &Path, kitti: bool) -> anyhow::Result<Self> {
        std::fs::create_dir_all(out)?;
        let tum_path = out.join("trajectory.tum");
        let open = |p: &Path| OpenOptions::new().create(true).append(true).open(p);
        let tum = open(&tum_path)?;
        let kitti = if kitti {
            Some(open(&out.join("trajectory.kitti"))?)
        } else {
            None
        };
        Ok(Self {
            tum,
            kitti,
            tum_path,
        })
    }

    /// Appends one camera-to-world pose and flushes.
    pub fn write(&mut self, t: f64, p: &Isometry3<f64>) -> anyhow::Result<()> {
        let v = p.translation.vector;
        let q = p.rotation;
        writeln!(
            self.tum,
            "{t:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
            v.x, v.y, v.z, q.i, q.j, q.k, q.w
        )?;
        self.tum.flush()?;
        if let Some(k) = self.kitti.as_mut() {
            let m = p.to_homogeneous();
            let row: Vec<String> = (0..3)
                .flat_map(|r| (0..4).map(move |c| (r, c)))
                .map(|(r, c)| format!("{:.9e}", m[(r, c)]))
                .collect();
            writeln!(k, "{}", row.join(" "))?;
            k.flush()?;
        }
        Ok(())
    }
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
