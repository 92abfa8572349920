//! TUM RGB-D folders: `rgb.txt`, `depth.txt`, `associations.txt`, `groundtruth.txt`, `camera.toml`.

use crate::calib::{CalibrationOrigin, CameraToml};
use crate::error::{read_text, DatasetError};
use crate::source::{DatasetKind, DepthRef, FrameEntry, IndexedSource, OpenOptions, SourceInfo};
use crate::trajectory::TrajectoryFormat;
use std::path::{Path, PathBuf};

/// One `timestamp filename` line of a TUM index file.
#[derive(Debug, Clone, PartialEq)]
pub struct IndexEntry {
    /// Timestamp in seconds.
    pub timestamp: f64,
    /// File name relative to the dataset root.
    pub file: PathBuf,
}

/// Parses a TUM index (`rgb.txt` / `depth.txt`): `timestamp filename`, `#` comments.
pub fn read_index(path: &Path, what: &'static str) -> Result<Vec<IndexEntry>, DatasetError> {
    let text = read_text(path, what)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let (Some(t), Some(f)) = (it.next(), it.next()) else {
            return Err(DatasetError::parse(
                path,
                i + 1,
                "expected `timestamp filename`",
            ));
        };
        let timestamp = t
            .parse::<f64>()
            .map_err(|_| DatasetError::parse(path, i + 1, format!("bad timestamp {t:?}")))?;
        out.push(IndexEntry {
            timestamp,
            file: PathBuf::from(f),
        });
    }
    Ok(out)
}

/// Associates two timestamp lists like TUM's `associate.py`: candidate pairs closer than
/// `max_diff` are taken greedily by increasing difference, each entry used at most once.
/// Returns, for each entry of `a`, the index into `b` it was paired with.
pub fn associate(a: &[f64], b: &[f64], max_diff: f64) -> Vec<Option<usize>> {
    let mut order_b: Vec<usize> = (0..b.len()).collect();
    order_b.sort_by(|&i, &j| b[i].total_cmp(&b[j]));
    let sorted_b: Vec<f64> = order_b.iter().map(|&i| b[i]).collect();
    let mut pairs = Vec::new();
    for (i, &ta) in a.iter().enumerate() {
        let start = sorted_b.partition_point(|&tb| tb < ta - max_diff);
        for (k, &tb) in sorted_b.iter().enumerate().skip(start) {
            if tb > ta + max_diff {
                break;
            }
            let d = (ta - tb).abs();
            if d < max_diff {
                pairs.push((d, i, order_b[k]));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut out = vec![None; a.len()];
    let mut used = vec![false; b.len()];
    for (_, i, j) in pairs {
        if out[i].is_none() && !used[j] {
            out[i] = Some(j);
            used[j] = true;
        }
    }
    out
}

/// Reads `associations.txt`: `t_rgb rgb_file t_depth depth_file` (columns may be swapped: the
/// pair whose file lies under `depth/` is taken as depth).
fn read_associations(path: &Path, root: &Path) -> Result<Vec<FrameEntry>, DatasetError> {
    let text = read_text(path, "TUM associations.txt")?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = line.split_whitespace().collect();
        if cols.len() < 4 {
            return Err(DatasetError::parse(
                path,
                i + 1,
                "expected `t_rgb rgb t_depth depth`",
            ));
        }
        let (rgb, depth) = if cols[1].starts_with("depth") {
            ((cols[2], cols[3]), (cols[0], cols[1]))
        } else {
            ((cols[0], cols[1]), (cols[2], cols[3]))
        };
        let timestamp = rgb
            .0
            .parse::<f64>()
            .map_err(|_| DatasetError::parse(path, i + 1, format!("bad timestamp {:?}", rgb.0)))?;
        depth.0.parse::<f64>().map_err(|_| {
            DatasetError::parse(path, i + 1, format!("bad timestamp {:?}", depth.0))
        })?;
        out.push(FrameEntry {
            timestamp,
            image: root.join(rgb.1),
            depth: Some(DepthRef::Png(root.join(depth.1))),
        });
    }
    Ok(out)
}

/// Opens a TUM RGB-D folder.
///
/// Frames come from `associations.txt` when present, otherwise from `rgb.txt` with depth
/// paired from `depth.txt` by timestamp (`opts.max_time_diff`). `camera.toml` in the folder
/// supplies intrinsics and the depth factor, overriding the config.
pub fn open(root: &Path, opts: &OpenOptions) -> Result<IndexedSource, DatasetError> {
    let cam_toml = CameraToml::read(&root.join("camera.toml"))?;
    let assoc = root.join("associations.txt");
    let entries = if assoc.exists() {
        read_associations(&assoc, root)?
    } else {
        let rgb = read_index(&root.join("rgb.txt"), "TUM index rgb.txt")?;
        let depth_txt = root.join("depth.txt");
        let depth = if opts.depth || depth_txt.exists() {
            read_index(&depth_txt, "TUM index depth.txt")?
        } else {
            Vec::new()
        };
        let ta: Vec<f64> = rgb.iter().map(|e| e.timestamp).collect();
        let tb: Vec<f64> = depth.iter().map(|e| e.timestamp).collect();
        let pairs = associate(&ta, &tb, opts.max_time_diff);
        rgb.iter()
            .zip(pairs)
            .map(|(e, p)| FrameEntry {
                timestamp: e.timestamp,
                image: root.join(&e.file),
                depth: p.map(|j| DepthRef::Png(root.join(&depth[j].file))),
            })
            .collect()
    };
    let gt = root.join("groundtruth.txt");
    let rate_hz = cam_toml
        .as_ref()
        .and_then(|c| c.rate_hz)
        .unwrap_or_else(|| crate::folder::rate_from_timestamps(&entries).unwrap_or(opts.rate_hz));
    let (camera, calibration) = match &cam_toml {
        Some(c) => (
            Some(
                c.camera()
                    .map_err(|e| crate::calib::camera_error(root.join("camera.toml"), e))?,
            ),
            CalibrationOrigin::DatasetFile(root.join("camera.toml")),
        ),
        None => crate::folder::config_camera(opts),
    };
    crate::folder::check_camera_size(camera.as_ref(), &calibration, &entries)?;
    let info = SourceInfo {
        kind: DatasetKind::Tum,
        root: root.to_path_buf(),
        frames: 0,
        camera,
        calibration,
        depth_factor: cam_toml
            .as_ref()
            .map_or(opts.depth_factor, |c| c.depth_factor),
        rate_hz,
        depth: opts.depth,
        ground_truth: gt.exists().then_some((gt, TrajectoryFormat::Tum)),
        gt_times: None,
    };
    if opts.depth && !entries.iter().any(|e| e.depth.is_some()) {
        return Err(DatasetError::Missing {
            what: "dataset depth (no rgb frame has an associated depth map)",
            path: root.join("depth.txt"),
        });
    }
    Ok(IndexedSource::new(info, entries, opts.format))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn association_is_greedy_and_unique() {
        let a = [0.0, 0.033, 0.066, 0.2];
        let b = [0.001, 0.030, 0.031, 0.5];
        let m = associate(&a, &b, 0.02);
        assert_eq!(m, vec![Some(0), Some(2), None, None]);
    }
}
