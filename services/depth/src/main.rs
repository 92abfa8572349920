//! sol-depth-service: R-DepthNet inference (and, through [`adapt`], online adaptation).
//!
//! Subscribes to camera frames, publishes a depth map (metres, image resolution) per processed
//! frame, segmentation labels for the frames the adaptation needs, and — with `--save-depth` —
//! writes `<out>/depth/<timestamp>.png` (metres × 5000) for `sol eval depth`. In realtime mode
//! it serves the frames the SLAM requests first and infers the newest other frame only with
//! spare time ([`schedule`]); in lockstep mode it processes every frame and acknowledges it.

mod adapt;
mod infer;
mod refined;
mod resume;
mod schedule;

use anyhow::Result;
use clap::Parser;
use sol_messages::ServiceKind;
use sol_runtime::service::{ServiceArgs, ServiceContext};

/// candle's own CPU thread pool spin-waits between element-wise ops; sol's kernels bring their
/// own (rayon) threads, so on a 2-core robot the spinning only steals time from inference and
/// the learner (bench: training step 276 -> 218 ms). `sol run` sets it from
/// `budget.candle_threads`; respected if the user sets it.
const CANDLE_THREADS: &str = "CANDLE_NUM_THREADS";

fn main() -> Result<()> {
    if std::env::var_os(CANDLE_THREADS).is_none() {
        // Before any thread exists, so no other thread reads the environment concurrently.
        std::env::set_var(CANDLE_THREADS, "1");
    }
    // The learner rebuilds its tensors every step: keep freed memory for reuse rather than
    // page-faulting it back in (see `sol_runtime::alloc`).
    let alloc = sol_runtime::alloc::retain_freed_memory();
    let mut ctx = ServiceContext::start(ServiceKind::Depth, ServiceArgs::parse())?;
    if !alloc.applied() {
        tracing::warn!(
            ?alloc,
            "allocator settings refused: freed memory is returned to the kernel"
        );
    }
    let Some(mut svc) = infer::DepthService::new(&mut ctx)? else {
        ctx.finish()?;
        return Ok(());
    };
    while ctx.running() {
        svc.step(&mut ctx)?;
    }
    svc.finish(&mut ctx)?;
    ctx.finish()?;
    Ok(())
}
