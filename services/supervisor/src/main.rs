//! `sol`: the supervisor (`sol run`), the evaluation tools (`sol eval`) and the HTML run
//! report (`sol report`).

mod eval;
mod html_report;
mod run;

use clap::{Parser, Subcommand};

/// sol: robust monocular visual odometry with online depth adaptation.
#[derive(Parser)]
#[command(name = "sol", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the pipeline on a dataset: start the services, supervise them, write the report.
    Run(run::RunArgs),
    /// Evaluate a trajectory or depth maps against ground truth.
    #[command(subcommand)]
    Eval(eval::EvalCommand),
    /// Write a self-contained HTML page of a run folder (plots of trajectory, depth error,
    /// loss, latency, CPU and faults).
    Report(html_report::ReportArgs),
}

fn main() -> anyhow::Result<std::process::ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run(args) => run::run(args),
        Command::Eval(cmd) => eval::run(cmd).map(|()| std::process::ExitCode::SUCCESS),
        Command::Report(args) => html_report::run(args).map(|()| std::process::ExitCode::SUCCESS),
    }
}
