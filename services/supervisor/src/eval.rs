//! `sol eval traj|depth`: thin CLI over `sol-metrics`.

use clap::Subcommand;

/// Evaluation subcommands.
#[derive(Subcommand)]
pub enum EvalCommand {}

/// Runs one evaluation subcommand.
pub fn run(cmd: EvalCommand) -> anyhow::Result<()> {
    match cmd {}
}
