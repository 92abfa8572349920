//! `sol report RUN_DIR`: thin CLI over `sol-report` (one self-contained HTML page per run).

use anyhow::Context;
use clap::Args;
use sol_metrics::Alignment;
use std::path::PathBuf;

/// Arguments of `sol report`.
#[derive(Args)]
pub struct ReportArgs {
    /// Run folder written by `sol run --out`.
    pub run_dir: PathBuf,
    /// A second run of the same input to draw beside it (e.g. the `--no-adapt` run), for
    /// depth error and trajectory with and without adaptation.
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// Dataset folder with ground truth (default: the `dataset` in report.json, relative to
    /// the current directory as `sol run` took it).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Trajectory alignment before errors: sim3 (monocular / pseudo RGB-D scale), se3, none.
    #[arg(long, value_enum, default_value = "sim3")]
    pub align: crate::eval::AlignArg,
    /// Output file (default: RUN_DIR/report.html).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Renders and writes the page; prints its path and any section that could not be drawn.
pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    let mut opts = sol_report::ReportOptions::new(args.run_dir.clone());
    opts.baseline = args.baseline;
    opts.dataset = args.dataset;
    opts.alignment = match args.align {
        crate::eval::AlignArg::Se3 => Alignment::Se3,
        crate::eval::AlignArg::Sim3 => Alignment::Sim3,
        crate::eval::AlignArg::None => Alignment::None,
    };
    let page = sol_report::render(&opts)
        .with_context(|| format!("cannot build a report of {}", args.run_dir.display()))?;
    let out = args.out.unwrap_or_else(|| args.run_dir.join("report.html"));
    sol_datasets::trajectory::write_atomic(&out, page.html.as_bytes())
        .with_context(|| format!("writing {}", out.display()))?;
    println!(
        "{}: {} charts ({})",
        out.display(),
        page.charts.len(),
        page.charts.join(", ")
    );
    for n in &page.notes {
        println!("  not drawn: {n}");
    }
    Ok(())
}
