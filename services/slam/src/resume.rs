//! Resume after a restart: the trajectory written so far is kept and the map the previous
//! instance saved ([`crate::map_file`]) is restored, so the next frames relocalise against it
//! and the trajectory continues in the same world frame. Without a usable map the new map
//! starts at the trajectory's last pose.

use crate::{map_file, trajectory};
use sol_runtime::service::ServiceContext;
use sol_slam::Tracker;

/// Prepares `tracker` to continue what a previous instance of the service wrote to the run's
/// output folder (nothing to do on a first start).
pub fn resume(ctx: &mut ServiceContext, tracker: &mut Tracker) -> anyhow::Result<()> {
    let out = ctx.out_dir.clone();
    let last = trajectory::last_pose(&out.join("trajectory.tum"));
    if let Some((_, pose)) = last {
        tracker.set_initial_pose(0, pose);
        ctx.stats.info.insert("resumed".into(), "true".into());
    }
    let restored = match map_file::load(&out, &mut ctx.stats) {
        Some(map) => tracker.restore_map(map, last.map(|(_, p)| p))?,
        None => None,
    };
    match (restored, last) {
        (Some(m), _) => {
            tracing::warn!(
                keyframes = m.keyframes,
                points = m.points,
                "resuming: saved map restored, relocalising against it"
            );
            ctx.stats.add("map_restored_keyframes", m.keyframes as u64);
        }
        (None, Some((t, _))) => tracing::warn!(
            last_time = t,
            "resuming: no saved map, trajectory continues from its last pose"
        ),
        (None, None) => {}
    }
    Ok(())
}
