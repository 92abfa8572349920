//! KITTI layouts: odometry sequences and (tiny) raw drives with projected LiDAR depth.

use crate::calib::{camera_from_projection, kitti_projection, read_k_matrix, CalibrationOrigin};
use crate::error::{read_text, require_dir, DatasetError};
use crate::folder::{first_image_size, list_images, rate_from_timestamps};
use crate::source::{DatasetKind, DepthRef, FrameEntry, IndexedSource, OpenOptions, SourceInfo};
use crate::trajectory::{load_times, TrajectoryFormat};
use std::path::{Path, PathBuf};

/// Finds the sequence folder: `root` itself if it has `times.txt`, else the single (or first)
/// folder under `root/sequences/`.
fn sequence_dir(root: &Path) -> Result<(PathBuf, String), DatasetError> {
    let name_of = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    if root.join("times.txt").exists() {
        return Ok((root.to_path_buf(), name_of(root)));
    }
    let seqs = root.join("sequences");
    require_dir(&seqs, "KITTI sequences folder")?;
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&seqs)
        .map_err(|source| DatasetError::Io {
            path: seqs.clone(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    let dir = dirs.into_iter().next().ok_or(DatasetError::Missing {
        what: "KITTI sequence folder sequences/NN",
        path: seqs,
    })?;
    let name = name_of(&dir);
    Ok((dir, name))
}

/// Opens a KITTI odometry sequence (`root` = the folder holding `sequences/` and `poses/`, or
/// `sequences/NN` itself). Greyscale `image_0` with `P0` by default; `image_2`/`P2` with
/// `opts.kitti_color` or when `image_0` is absent.
pub fn open_odometry(root: &Path, opts: &OpenOptions) -> Result<IndexedSource, DatasetError> {
    let (seq_dir, seq_name) = sequence_dir(root)?;
    let (img_dir, key) = if opts.kitti_color || !seq_dir.join("image_0").is_dir() {
        (seq_dir.join("image_2"), "P2")
    } else {
        (seq_dir.join("image_0"), "P0")
    };
    require_dir(&img_dir, "KITTI image folder")?;
    let calib = seq_dir.join("calib.txt");
    let p = kitti_projection(&calib, key)?;
    let times = load_times(&seq_dir.join("times.txt"))?;
    let images = list_images(&img_dir)?;
    if images.len() != times.len() {
        return Err(DatasetError::parse(
            &seq_dir.join("times.txt"),
            0,
            format!(
                "{} timestamps but {} images in {}",
                times.len(),
                images.len(),
                img_dir.display()
            ),
        ));
    }
    let entries: Vec<FrameEntry> = images
        .into_iter()
        .zip(&times)
        .map(|(image, &timestamp)| FrameEntry {
            timestamp,
            image,
            depth: None,
        })
        .collect();
    let (w, h, _) = first_image_size(&entries).ok_or_else(|| DatasetError::CorruptFrame {
        seq: 0,
        path: entries
            .first()
            .map(|e| e.image.clone())
            .unwrap_or(img_dir.clone()),
        reason: "cannot read the image size of the first frames".into(),
    })?;
    let camera = camera_from_projection(&p, w, h, &calib)?;
    if opts.depth {
        return Err(DatasetError::Missing {
            what: "dataset depth (KITTI odometry has none)",
            path: seq_dir,
        });
    }
    let poses_root = if root.join("poses").is_dir() {
        root.to_path_buf()
    } else {
        seq_dir
            .parent()
            .and_then(Path::parent)
            .unwrap_or(root)
            .to_path_buf()
    };
    let gt = poses_root.join("poses").join(format!("{seq_name}.txt"));
    let info = SourceInfo {
        kind: DatasetKind::KittiOdometry,
        root: root.to_path_buf(),
        frames: 0,
        camera: Some(camera),
        calibration: CalibrationOrigin::DatasetFile(calib),
        depth_factor: opts.depth_factor,
        rate_hz: rate_from_timestamps(&entries).unwrap_or(10.0),
        depth: false,
        ground_truth: gt.exists().then_some((gt, TrajectoryFormat::Kitti)),
        gt_times: Some(times),
    };
    Ok(IndexedSource::new(info, entries, opts.format))
}

/// Finds a raw drive folder (one holding `image_02/data`) at or up to two levels below `root`.
pub fn find_raw_drive(root: &Path) -> Option<PathBuf> {
    if root.join("image_02").join("data").is_dir() {
        return Some(root.to_path_buf());
    }
    let mut level = vec![root.to_path_buf()];
    for _ in 0..2 {
        let mut next = Vec::new();
        for d in &level {
            let Ok(rd) = std::fs::read_dir(d) else {
                continue;
            };
            let mut subs: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_dir())
                .collect();
            subs.sort();
            for s in subs {
                if s.join("image_02").join("data").is_dir() {
                    return Some(s);
                }
                next.push(s);
            }
        }
        level = next;
    }
    None
}

/// Parses `YYYY-MM-DD HH:MM:SS.fffffffff` (KITTI raw timestamps) into Unix seconds.
pub fn parse_raw_timestamp(s: &str) -> Option<f64> {
    let (date, time) = s.trim().split_once(' ')?;
    let mut d = date.split('-').map(|x| x.parse::<i64>().ok());
    let (y, m, day) = (d.next()??, d.next()??, d.next()??);
    let mut t = time.split(':');
    let (hh, mm) = (
        t.next()?.parse::<i64>().ok()?,
        t.next()?.parse::<i64>().ok()?,
    );
    let ss = t.next()?.parse::<f64>().ok()?;
    // Days from civil (Howard Hinnant's algorithm).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some((days * 86_400 + hh * 3600 + mm * 60) as f64 + ss)
}

/// Opens a KITTI raw drive (colour camera 02): images, `cam.txt` K, `timestamps.txt`,
/// `poses.txt`, and projected LiDAR depth `proj_depth/velodyne/image_02/*.npz` (key
/// `velodyne_depth`, metres).
pub fn open_raw(root: &Path, opts: &OpenOptions) -> Result<IndexedSource, DatasetError> {
    let drive = find_raw_drive(root).ok_or(DatasetError::Missing {
        what: "KITTI raw image_02/data folder",
        path: root.to_path_buf(),
    })?;
    let cam_dir = drive.join("image_02");
    let images = list_images(&cam_dir.join("data"))?;
    let ts_path = cam_dir.join("timestamps.txt");
    let ts_text = read_text(&ts_path, "KITTI raw timestamps.txt")?;
    let times: Vec<f64> = ts_text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            parse_raw_timestamp(l)
                .ok_or_else(|| DatasetError::parse(&ts_path, i + 1, "bad timestamp"))
        })
        .collect::<Result<_, _>>()?;
    let depth_dir = drive.join("proj_depth").join("velodyne").join("image_02");
    // Images are named by their frame index in the drive; the timestamp list covers the drive.
    let mut entries = Vec::with_capacity(images.len());
    for (i, image) in images.into_iter().enumerate() {
        let stem = image
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let idx = stem.parse::<usize>().unwrap_or(i);
        let timestamp = *times.get(idx).ok_or_else(|| {
            DatasetError::parse(
                &ts_path,
                0,
                format!("no timestamp for frame {idx} ({} lines)", times.len()),
            )
        })?;
        let npz = depth_dir.join(&stem).with_extension("npz");
        let depth = npz.exists().then(|| DepthRef::Npz {
            path: npz,
            key: "velodyne_depth".into(),
        });
        entries.push(FrameEntry {
            timestamp,
            image,
            depth,
        });
    }
    if opts.depth && !entries.iter().any(|e| e.depth.is_some()) {
        return Err(DatasetError::Missing {
            what: "KITTI raw projected depth (.npz)",
            path: depth_dir,
        });
    }
    let k_path = cam_dir.join("cam.txt");
    let k = read_k_matrix(&k_path)?;
    let (w, h, _) = first_image_size(&entries).ok_or_else(|| DatasetError::Missing {
        what: "readable images in KITTI raw image_02/data",
        path: cam_dir.join("data"),
    })?;
    let p = [
        k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
    ];
    let camera = camera_from_projection(&p, w, h, &k_path)?;
    let poses = cam_dir.join("poses.txt");
    let info = SourceInfo {
        kind: DatasetKind::KittiRaw,
        root: root.to_path_buf(),
        frames: 0,
        camera: Some(camera),
        calibration: CalibrationOrigin::DatasetFile(k_path),
        depth_factor: 1.0,
        rate_hz: rate_from_timestamps(&entries).unwrap_or(10.0),
        depth: opts.depth,
        ground_truth: poses.exists().then_some((poses, TrajectoryFormat::Kitti)),
        gt_times: Some(times),
    };
    Ok(IndexedSource::new(info, entries, opts.format))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_timestamps_parse_to_unix_seconds() {
        let t = parse_raw_timestamp("2011-09-26 13:17:59.287203584").unwrap();
        // 2011-09-26T13:17:59Z = 1317043079.
        assert!((t - 1_317_043_079.287_203_6).abs() < 1e-5, "{t}");
        assert!(parse_raw_timestamp("garbage").is_none());
    }
}
