//! sol-recorder-service: records a run into an MCAP file (`sol run --record PATH.mcap`) that
//! Foxglove opens: frames as JPEG (`foxglove.CompressedImage`), sensor and predicted depth
//! (`foxglove.RawImage`, `16UC1` millimetres), masks (`mono8`), poses (`foxglove.PoseInFrame`), the
//! camera's calibration (`foxglove.CameraCalibration`) and JSON
//! channels for keyframes, loss rows and latency ([`channels`]).
//!
//! It subscribes like any other consumer but is off the critical path: it acknowledges no
//! frame, runs below inference (`budget::RECORDER_NICE`), copies each sample out of shared
//! memory and leaves the encoding to its writer thread at nice 19 ([`sink`]); what that
//! cannot take is dropped and counted per channel in `report.json` `recording`.

mod channels;
mod json;
mod receive;
mod recorder;
mod sink;

use anyhow::Result;
use clap::Parser;
use sol_messages::ServiceKind;
use sol_runtime::service::{ServiceArgs, ServiceContext};

fn main() -> Result<()> {
    let mut ctx = ServiceContext::start(ServiceKind::Recorder, ServiceArgs::parse())?;
    let Some(mut rec) = recorder::Recorder::start(&mut ctx)? else {
        tracing::warn!("no run.record file configured: nothing to record");
        ctx.finish()?;
        return Ok(());
    };
    while ctx.running() {
        rec.step(&mut ctx)?;
    }
    rec.finish(&mut ctx)?;
    ctx.finish()?;
    Ok(())
}
