//! The report's sections, one module each. Every section writes into a [`Page`] and, when its
//! input is missing, a note saying which file or field was missing.

mod cpu;
mod depth;
mod faults;
mod latency;
mod learning;
mod summary;
mod trajectory;

pub use cpu::cpu;
pub use depth::depth;
pub use faults::faults;
pub use latency::latency;
pub use learning::learning;
pub use summary::summary;
pub use trajectory::trajectory;

use crate::run_dir::RunDir;
use crate::ReportOptions;
use sol_metrics::Alignment;
use std::path::PathBuf;

/// What every section reads.
#[derive(Debug)]
pub struct Inputs<'a> {
    /// The run.
    pub run: &'a RunDir,
    /// The run it is compared with, if any.
    pub baseline: Option<&'a RunDir>,
    /// Dataset folder for ground truth, if known.
    pub dataset: Option<PathBuf>,
    /// Trajectory alignment.
    pub alignment: Alignment,
}

impl<'a> Inputs<'a> {
    /// Resolves the dataset folder: the option, else `report.json`'s.
    pub fn new(run: &'a RunDir, baseline: Option<&'a RunDir>, opts: &ReportOptions) -> Self {
        Self {
            run,
            baseline,
            dataset: opts.dataset.clone().or_else(|| run.dataset()),
            alignment: opts.alignment,
        }
    }

    /// The runs to draw, with their legend names (this run first).
    pub fn runs(&self) -> Vec<(&'a RunDir, String)> {
        let mut v = vec![(self.run, run_name(self.run, "run"))];
        if let Some(b) = self.baseline {
            v.push((b, run_name(b, "baseline")));
        }
        v
    }
}

/// A legend name for a run: its folder's name, else `fallback`.
fn run_name(r: &RunDir, fallback: &str) -> String {
    r.path
        .file_name()
        .and_then(|n| n.to_str())
        .map(str::to_string)
        .unwrap_or_else(|| fallback.to_string())
}

/// A number for a table cell with `digits` decimals, "–" when absent.
fn cell(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        _ => "–".to_string(),
    }
}
