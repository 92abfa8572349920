//! Reading a `sol run` output folder: `report.json`, `loss.csv`, `frames.csv`,
//! `trajectory.tum` and the optional `depth/` folder of `--save-depth`.
//!
//! Only `report.json` is required. Every other file may be absent (a run without learning has
//! no loss rows, one without `--save-depth` no depth); the page then says so in its section.

use crate::ReportError;
use serde_json::Value;
use sol_datasets::{Trajectory, TrajectoryFormat};
use std::path::{Path, PathBuf};

/// One row of `loss.csv` (the columns the report plots).
#[derive(Debug, Clone, PartialEq)]
pub struct LossRow {
    /// The learner's step counter (restarts from its checkpoint after a depth-service restart).
    pub step: u64,
    /// Total loss of the step.
    pub total: f64,
    /// EMA(0.6) of the total loss, the stop rule's input.
    pub ema: f64,
    /// Guard decision at this step (`accepted`, `rolled_back`, `waiting`…; empty if none).
    pub guard: String,
    /// Validation loss of the candidate refiners (NaN when not checked).
    pub val_candidate: f64,
    /// Validation loss of the last accepted refiners.
    pub val_accepted: f64,
    /// Validation loss of the frozen network.
    pub val_frozen: f64,
}

/// One row of `frames.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    /// Frame sequence number.
    pub seq: u64,
    /// Dataset time, seconds.
    pub time_s: f64,
    /// Tracking state (`ok`, `recovering`, `lost`, …).
    pub state: String,
}

/// Everything the report reads from one run folder.
#[derive(Debug, Clone)]
pub struct RunDir {
    /// The folder.
    pub path: PathBuf,
    /// `report.json`.
    pub report: Value,
    /// `loss.csv` rows in file order.
    pub loss: Vec<LossRow>,
    /// `frames.csv` rows in file order.
    pub frames: Vec<FrameRow>,
    /// `trajectory.tum`, if present and readable.
    pub trajectory: Option<Trajectory>,
    /// `depth/` with at least one file, if present.
    pub depth_dir: Option<PathBuf>,
}

/// The value at a dotted path (`"tracking.time_ms.p99"`), if every key exists.
pub fn at<'a>(v: &'a Value, path: &str) -> Option<&'a Value> {
    path.split('.').try_fold(v, |v, k| v.get(k))
}

/// The number at a dotted path.
pub fn num(v: &Value, path: &str) -> Option<f64> {
    at(v, path).and_then(Value::as_f64)
}

fn parse_f64(s: Option<&str>) -> f64 {
    s.and_then(|s| s.trim().parse().ok()).unwrap_or(f64::NAN)
}

/// Splits a CSV with a header into rows of named fields. Lines with the wrong number of
/// fields are an error naming the file and line (a half-written file is not plotted silently).
/// One CSV row as (column name, field) pairs.
type CsvRow = Vec<(String, String)>;

fn read_csv(path: &Path) -> Result<Option<Vec<CsvRow>>, ReportError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(ReportError::Io {
                path: path.to_path_buf(),
                source: e,
            })
        }
    };
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let Some(header) = lines.next() else {
        return Ok(Some(Vec::new()));
    };
    let names: Vec<&str> = header.split(',').collect();
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != names.len() {
            return Err(ReportError::Parse {
                path: path.to_path_buf(),
                line: i + 2,
                reason: format!("{} fields, header has {}", fields.len(), names.len()),
            });
        }
        rows.push(
            names
                .iter()
                .zip(fields)
                .map(|(n, f)| (n.to_string(), f.to_string()))
                .collect(),
        );
    }
    Ok(Some(rows))
}

fn field<'a>(row: &'a [(String, String)], name: &str) -> Option<&'a str> {
    row.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
}

impl RunDir {
    /// Loads a run folder. Fails if the folder or its `report.json` is missing or unreadable,
    /// or a CSV is malformed.
    pub fn load(path: &Path) -> Result<Self, ReportError> {
        let report_path = path.join("report.json");
        let text = std::fs::read_to_string(&report_path).map_err(|e| ReportError::Io {
            path: report_path.clone(),
            source: e,
        })?;
        let report: Value = serde_json::from_str(&text).map_err(|e| ReportError::Parse {
            path: report_path.clone(),
            line: e.line(),
            reason: e.to_string(),
        })?;
        if !report.is_object() {
            return Err(ReportError::Parse {
                path: report_path,
                line: 1,
                reason: "not a JSON object".into(),
            });
        }
        let loss = read_csv(&path.join("loss.csv"))?
            .unwrap_or_default()
            .iter()
            .map(|r| LossRow {
                step: field(r, "step").and_then(|s| s.parse().ok()).unwrap_or(0),
                total: parse_f64(field(r, "total")),
                ema: parse_f64(field(r, "ema")),
                guard: field(r, "guard").unwrap_or("").to_string(),
                val_candidate: parse_f64(field(r, "val_candidate")),
                val_accepted: parse_f64(field(r, "val_accepted")),
                val_frozen: parse_f64(field(r, "val_frozen")),
            })
            .collect();
        let frames = read_csv(&path.join("frames.csv"))?
            .unwrap_or_default()
            .iter()
            .filter_map(|r| {
                Some(FrameRow {
                    seq: field(r, "seq")?.parse().ok()?,
                    time_s: parse_f64(field(r, "time_s")),
                    state: field(r, "state").unwrap_or("").to_string(),
                })
            })
            .collect();
        let tum = path.join("trajectory.tum");
        let trajectory = if tum.is_file() {
            Some(Trajectory::load(&tum, TrajectoryFormat::Tum).map_err(|e| {
                ReportError::Dataset {
                    what: "trajectory.tum",
                    source: e,
                }
            })?)
        } else {
            None
        };
        let depth = path.join("depth");
        let depth_dir = std::fs::read_dir(&depth)
            .ok()
            .and_then(|mut d| d.next())
            .map(|_| depth.clone());
        Ok(Self {
            path: path.to_path_buf(),
            report,
            loss,
            frames,
            trajectory,
            depth_dir,
        })
    }

    /// The dataset folder the run read, as written in `report.json` (relative paths are taken
    /// from the current directory, as `sol run` took them).
    pub fn dataset(&self) -> Option<PathBuf> {
        at(&self.report, "dataset")
            .and_then(Value::as_str)
            .filter(|s| !s.is_empty())
            .map(PathBuf::from)
    }

    /// Dataset seconds per frame-sequence step, from `frames.csv` (median; `None` with fewer
    /// than two rows).
    pub fn seconds_per_seq(&self) -> Option<f64> {
        let mut d: Vec<f64> = self
            .frames
            .windows(2)
            .filter(|w| w[1].seq > w[0].seq && w[1].time_s.is_finite() && w[0].time_s.is_finite())
            .map(|w| (w[1].time_s - w[0].time_s) / (w[1].seq - w[0].seq) as f64)
            .filter(|v| *v > 0.0)
            .collect();
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        Some(d[d.len() / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_folder_without_optional_files_loads() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(
            dir.path().join("report.json"),
            r#"{"tracking":{"time_ms":{"p99":3.5}}}"#,
        )
        .expect("write");
        let r = RunDir::load(dir.path()).expect("load");
        assert!(r.loss.is_empty() && r.frames.is_empty() && r.trajectory.is_none());
        assert_eq!(num(&r.report, "tracking.time_ms.p99"), Some(3.5));
        assert_eq!(num(&r.report, "tracking.nope"), None);
    }

    #[test]
    fn missing_report_and_ragged_csv_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let e = RunDir::load(dir.path()).expect_err("no report.json");
        assert!(e.to_string().contains("report.json"), "{e}");
        std::fs::write(dir.path().join("report.json"), "{}").expect("write");
        std::fs::write(dir.path().join("loss.csv"), "step,total\n1,0.5\n2\n").expect("write");
        let e = RunDir::load(dir.path()).expect_err("ragged");
        let msg = e.to_string();
        assert!(msg.contains("loss.csv") && msg.contains("line 3"), "{msg}");
    }

    #[test]
    fn frame_period_comes_from_frames_csv() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("report.json"), "{}").expect("write");
        std::fs::write(
            dir.path().join("frames.csv"),
            "seq,time_s,state\n0,10.0,ok\n3,10.1,ok\n6,10.2,lost\n",
        )
        .expect("write");
        let r = RunDir::load(dir.path()).expect("load");
        let p = r.seconds_per_seq().expect("period");
        assert!((p - 0.1 / 3.0).abs() < 1e-9, "{p}");
        assert_eq!(r.frames[2].state, "lost");
    }
}
