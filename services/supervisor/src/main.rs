//! `sol`: the supervisor (`sol run`) and the evaluation tools (`sol eval`).

mod eval;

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
    /// Evaluate a trajectory or depth maps against ground truth.
    #[command(subcommand)]
    Eval(eval::EvalCommand),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Eval(cmd) => eval::run(cmd),
    }
}
