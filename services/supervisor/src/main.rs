//! `sol`: the supervisor (`sol run`) and the evaluation tools (`sol eval`).

mod eval;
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
}

fn main() -> anyhow::Result<std::process::ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run(args) => run::run(args),
        Command::Eval(cmd) => eval::run(cmd).map(|()| std::process::ExitCode::SUCCESS),
    }
}
