//! Checks a trace written by `sol run --trace FILE.json` the way the viewers need it
//! (`sol_trace::check::check`) and prints what it holds: spans per service and stage, flows,
//! and the frames without a flow.
//!
//! `trace_check FILE.json [--frames N]`: with `--frames`, every frame id below N (the camera's
//! sequence numbers) must have a flow; exit code 1 otherwise or when the trace is invalid.

use anyhow::{bail, Context, Result};
use clap::Parser;
use std::path::PathBuf;

#[derive(Parser)]
struct Args {
    /// The merged trace.
    file: PathBuf,
    /// Frames published (ids 0..N); each must have a flow.
    #[arg(long)]
    frames: Option<u64>,
    /// Frame id step (`--stride` of the run).
    #[arg(long, default_value_t = 1)]
    stride: u64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let text = std::fs::read_to_string(&args.file)
        .with_context(|| format!("reading {}", args.file.display()))?;
    let trace: serde_json::Value = serde_json::from_str(&text).context("not JSON")?;
    let c = sol_trace::check::check(&trace)?;
    let events = trace["traceEvents"].as_array().map_or(0, Vec::len);
    println!(
        "{}: valid, {events} events, {} flows",
        args.file.display(),
        c.flow_ids.len()
    );
    for (svc, n) in &c.spans_per_process {
        let names: Vec<&str> = c.names_per_process[svc]
            .iter()
            .map(String::as_str)
            .collect();
        println!("  {svc}: {n} spans ({})", names.join(", "));
    }
    if let Some(n) = args.frames {
        let missing: Vec<u64> = (0..n)
            .map(|i| i * args.stride.max(1))
            .filter(|id| !c.flow_ids.contains(id))
            .collect();
        println!("  frames without a flow: {} of {n}", missing.len());
        if !missing.is_empty() {
            bail!(
                "frames without a flow: {:?}",
                &missing[..missing.len().min(20)]
            );
        }
    }
    Ok(())
}
