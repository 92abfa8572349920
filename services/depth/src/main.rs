//! sol-depth-service: R-DepthNet inference (and, through [`adapt`], online adaptation).
//!
//! Subscribes to camera frames, publishes a depth map (metres, image resolution) per processed
//! frame, segmentation labels for the frames the adaptation needs, and — with `--save-depth` —
//! writes `<out>/depth/<timestamp>.png` (metres × 5000) for `sol eval depth`. In realtime mode
//! it always takes the newest frame (skipping older ones under load); in lockstep mode it
//! processes every frame and acknowledges it.

mod adapt;
mod infer;
mod resume;

use anyhow::Result;
use clap::Parser;
use sol_ipc::service::{ServiceArgs, ServiceContext};
use sol_messages::ServiceKind;

fn main() -> Result<()> {
    let mut ctx = ServiceContext::start(ServiceKind::Depth, ServiceArgs::parse())?;
    let mut svc = infer::DepthService::new(&ctx)?;
    while ctx.running() {
        svc.step(&mut ctx)?;
    }
    svc.finish(&mut ctx)?;
    ctx.finish()?;
    Ok(())
}
