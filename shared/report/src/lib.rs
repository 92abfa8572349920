//! sol-report: `sol report RUN_DIR`, one self-contained HTML page from a run folder.
//!
//! The page holds a summary table and inline SVG charts (no script, no external resource):
//! trajectory against ground truth (top view) and ATE over time, depth error over time with
//! and without adaptation (when a baseline run is given), the loss curve with the stop step
//! and the guard's roll-backs, latency histograms and percentiles per stage, CPU per service,
//! and the fault timeline. A section whose input is missing says what is missing instead of
//! disappearing, so a reader can tell "not measured" from "nothing happened".
//!
//! ```no_run
//! use sol_report::{render, ReportOptions};
//! let page = render(&ReportOptions::new("out/run1".into())).unwrap();
//! std::fs::write("out/run1/report.html", page.html).unwrap();
//! ```
#![warn(missing_docs)]

pub mod page;
pub mod run_dir;
pub mod sections;
pub mod svg;

use sol_metrics::Alignment;
use std::path::PathBuf;

/// Errors of loading a run folder (everything else becomes a note on the page).
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file is malformed.
    #[error("{path}: line {line}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A trajectory or dataset file could not be read.
    #[error("cannot read {what}")]
    Dataset {
        /// Which input.
        what: &'static str,
        /// The reader's error.
        source: sol_datasets::DatasetError,
    },
}

/// What to render.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// The run folder (`sol run --out`).
    pub run_dir: PathBuf,
    /// A second run of the same input to compare against (e.g. `--no-adapt`).
    pub baseline: Option<PathBuf>,
    /// Dataset folder for ground truth (default: the one in `report.json`).
    pub dataset: Option<PathBuf>,
    /// Alignment of trajectories before errors (Sim(3) for monocular / pseudo RGB-D scale).
    pub alignment: Alignment,
}

impl ReportOptions {
    /// Defaults: no baseline, dataset from `report.json`, Sim(3) alignment.
    pub fn new(run_dir: PathBuf) -> Self {
        Self {
            run_dir,
            baseline: None,
            dataset: None,
            alignment: Alignment::Sim3,
        }
    }
}

/// A rendered page.
#[derive(Debug, Clone)]
pub struct Rendered {
    /// The HTML document.
    pub html: String,
    /// `id`s of the charts on the page, in order.
    pub charts: Vec<String>,
    /// Sections that could not be drawn and why (also on the page).
    pub notes: Vec<String>,
}

/// Loads the run folder(s) and renders the page.
pub fn render(opts: &ReportOptions) -> Result<Rendered, ReportError> {
    let run = run_dir::RunDir::load(&opts.run_dir)?;
    let baseline = opts
        .baseline
        .as_deref()
        .map(run_dir::RunDir::load)
        .transpose()?;
    let inputs = sections::Inputs::new(&run, baseline.as_ref(), opts);
    let mut page = page::Page::new(&format!(
        "sol run {}",
        run_dir::at(&run.report, "run_id")
            .and_then(|v| v.as_str())
            .unwrap_or("")
    ));
    sections::summary(&inputs, &mut page);
    sections::trajectory(&inputs, &mut page);
    sections::depth(&inputs, &mut page);
    sections::learning(&inputs, &mut page);
    sections::latency(&inputs, &mut page);
    sections::cpu(&inputs, &mut page);
    sections::faults(&inputs, &mut page);
    Ok(page.finish())
}
