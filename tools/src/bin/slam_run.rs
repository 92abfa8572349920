//! Offline SLAM runner: one process, no IPC. Reads a TUM or KITTI dataset, tracks every frame
//! with the chosen depth source, writes the trajectory (TUM; KITTI too for KITTI sources) and
//! prints ATE against the ground truth plus per-frame tracking time statistics (wall clock, and
//! the tracking thread's CPU time, which other processes on the machine do not inflate).
//!
//! Depth sources: `dataset` (RGB-D mode), `corrupt` (dataset depth × scale, multiplicative
//! Gaussian noise, random holes; seeded per frame), `constant` (a crude prior: every pixel the
//! same depth), `none`.
//!
//! ```text
//! slam_run --dataset ../shared/data/7scenes-redkitchen --depth dataset --out /tmp/rgbd.tum
//! ```

use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use sol_datasets::{open_dataset, Frame, FrameSource, OpenOptions, OutputFormat, Trajectory};
use sol_metrics::{Alignment, Association, TrajEvalOptions};
use sol_slam::features::{rgb_to_gray, GrayImageView};
use sol_slam::{DepthView, FrameReference, Tracker, TrackerParams, TrackingState};
use std::io::Write;
use std::path::PathBuf;

#[derive(Debug, Clone, Copy, PartialEq, ValueEnum)]
enum DepthMode {
    Dataset,
    Corrupt,
    Constant,
    /// Depth PNGs (metres × 5000, named by timestamp) from `--depth-dir`, e.g. FastDepth output
    /// of `net_predict_dataset` (pseudo RGB-D mode).
    Predicted,
    None,
}

#[derive(Debug, Parser)]
#[command(about = "Run the sol SLAM tracker offline on a dataset")]
struct Args {
    /// Dataset folder (TUM RGB-D or KITTI odometry layout).
    #[arg(long)]
    dataset: PathBuf,
    /// Depth source.
    #[arg(long, value_enum, default_value = "dataset")]
    depth: DepthMode,
    /// Process at most this many frames.
    #[arg(long)]
    frames: Option<u64>,
    /// Use every Nth frame of the dataset (frames whose sequence number is a multiple of N):
    /// N times the motion between tracked frames.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    stride: u64,
    /// First frame of the strided subsequence (frames whose sequence number is `offset` modulo
    /// the stride): offsets 0..N-1 give N different subsequences of the same motion, so an
    /// accuracy claim at a stride can be checked on more than one of them.
    #[arg(long, default_value_t = 0)]
    stride_offset: u64,
    /// Output trajectory (TUM format); a `.kitti` sibling is written for KITTI sources.
    #[arg(long, default_value = "out/slam_run.tum")]
    out: PathBuf,
    /// Also write the final keyframe-relative trajectory here (TUM; `.kitti` sibling for KITTI
    /// sources): each frame's pose relative to its reference keyframe composed with that
    /// keyframe's pose at the end of the run, as ORB-SLAM3 saves its trajectory. `--out` keeps
    /// the poses as published online.
    #[arg(long)]
    out_final: Option<PathBuf>,
    /// Scale applied by `--depth corrupt`.
    #[arg(long, default_value_t = 1.3)]
    corrupt_scale: f32,
    /// Relative Gaussian noise of `--depth corrupt`.
    #[arg(long, default_value_t = 0.05)]
    corrupt_noise: f32,
    /// Fraction of pixels dropped by `--depth corrupt`.
    #[arg(long, default_value_t = 0.10)]
    corrupt_holes: f32,
    /// Depth of `--depth constant`, metres.
    #[arg(long, default_value_t = 2.0)]
    constant_depth: f32,
    /// Folder of predicted depth PNGs for `--depth predicted`.
    #[arg(long)]
    depth_dir: Option<PathBuf>,
    /// Seed of the corruption.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Do not wait for local mapping after each frame (not reproducible bit for bit).
    #[arg(long)]
    no_lockstep: bool,
    /// Keyframe when tracked points fall below this fraction of the reference keyframe's.
    #[arg(long)]
    kf_ratio: Option<f32>,
    /// Insert a keyframe at least every this many frames.
    #[arg(long)]
    max_kf_gap: Option<u64>,
    /// Covisible keyframes optimised with a new keyframe by local BA.
    #[arg(long)]
    ba_window: Option<usize>,
    /// Take grey from sol-datasets' decoder (its own luma weights) instead of decoding colour
    /// and converting like the SLAM service; a second, slightly different input for checking
    /// how sensitive a result is.
    #[arg(long)]
    dataset_gray: bool,
    /// ORB extraction threads (`[slam.orb] threads`; default: the built-in default).
    #[arg(long)]
    orb_threads: Option<usize>,
    /// Per-frame log: `seq inliers keyframe tracking_ms pose_source rmse_px` per line.
    #[arg(long)]
    frame_log: Option<PathBuf>,
    /// Keyframes taken into the local map tracked each frame.
    #[arg(long)]
    local_map_kfs: Option<usize>,
    /// Largest number of new depth points per keyframe.
    #[arg(long)]
    max_new_points: Option<usize>,
    /// Reference-keyframe points count as tracked when seen by at least this many keyframes.
    #[arg(long)]
    kf_min_obs: Option<usize>,
    /// `TrackerParams::keyframe_max_flow` (fraction of width + height; 0 = off).
    #[arg(long)]
    kf_flow: Option<f32>,
    /// Fuse duplicate map points (`TrackerParams::fuse_duplicates`).
    #[arg(long)]
    fuse: bool,
    /// Cull new depth points no later keyframe measures (`cull_new_depth_points`).
    #[arg(long)]
    cull_depth_points: bool,
    /// How far new keyframe depth is rescaled to the map (0..=1).
    #[arg(long)]
    scale_align: Option<f32>,
    /// `TrackerParams::verify_inlier_drop` (0 = off).
    #[arg(long)]
    verify_drop: Option<f32>,
    /// Any `[slam.tracker]` key, or `[slam.orb]` key prefixed `orb.`, as `KEY=VALUE` (VALUE
    /// in JSON: `motion_radius=10`, `orb.n_features=2000`); repeatable, applied after the
    /// other flags.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Run twice and compare the trajectories bit for bit.
    #[arg(long)]
    determinism: bool,
    /// Frames `FROM:TO` (inclusive, repeatable) never given to the tracker, as while a
    /// stalled SLAM process misses them: the next frame comes after a gap in time.
    #[arg(long, value_parser = parse_skip)]
    skip: Vec<(u64, u64)>,
}

/// `FROM:TO` with FROM <= TO.
fn parse_skip(s: &str) -> Result<(u64, u64), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("expected FROM:TO, got {s:?}"))?;
    let (a, b) = (
        a.trim().parse::<u64>().map_err(|e| format!("{a:?}: {e}"))?,
        b.trim().parse::<u64>().map_err(|e| format!("{b:?}: {e}"))?,
    );
    if a > b {
        return Err(format!("{s:?}: FROM must not be after TO"));
    }
    Ok((a, b))
}

/// CPU time (s) this thread has used so far (`CLOCK_THREAD_CPUTIME_ID`): unlike wall-clock time
/// it does not grow when other processes take the cores, so old and new code compare on a
/// loaded machine.
fn thread_cpu_s() -> f64 {
    sol_trace::clock::thread_cpu_ns() as f64 * 1e-9
}

/// One run's output.
struct RunOutput {
    traj: Trajectory,
    /// The final keyframe-relative trajectory (empty without `--out-final`).
    final_traj: Trajectory,
    times_ms: Vec<f64>,
    /// Tracking thread CPU time per frame (ms), `Tracker::track` only.
    cpu_ms: Vec<f64>,
    stages: Vec<sol_slam::TrackTimings>,
    lost: usize,
    breaks: usize,
    keyframes: usize,
    counters: sol_slam::TrackCounters,
}

fn corrupt(src: &[f32], dst: &mut Vec<f32>, args: &Args, noise: &Normal<f32>, seq: u64) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(args.seed.wrapping_mul(1_000_003) ^ seq);
    dst.clear();
    dst.extend(src.iter().map(|&z| {
        let hole = rng.random::<f32>() < args.corrupt_holes;
        let n = noise.sample(&mut rng);
        if z <= 0.0 || hole {
            0.0
        } else {
            z * args.corrupt_scale * (1.0 + n)
        }
    }));
}

fn run_once(args: &Args) -> Result<RunOutput> {
    let opts = OpenOptions {
        // Decode colour and convert with the SLAM service's `rgb_to_gray` (the camera service
        // publishes RGB8), so this runner reproduces the service's trajectory exactly.
        format: if args.dataset_gray {
            OutputFormat::Gray8
        } else {
            OutputFormat::Rgb8
        },
        depth: matches!(args.depth, DepthMode::Dataset | DepthMode::Corrupt),
        ..Default::default()
    };
    let mut src = open_dataset(&args.dataset, &opts)
        .with_context(|| format!("opening {}", args.dataset.display()))?;
    let cam = src.info().camera.context("dataset has no calibration")?;
    let mut params = TrackerParams {
        lockstep: !args.no_lockstep,
        predicted_depth: matches!(args.depth, DepthMode::Predicted),
        ..Default::default()
    };
    if let Some(t) = args.orb_threads {
        params.orb.threads = t;
    }
    if let Some(g) = args.max_kf_gap {
        params.tracker.max_frames_between_keyframes = g;
    }
    if let Some(w) = args.ba_window {
        params.tracker.local_ba_keyframes = w;
    }
    if let Some(d) = args.verify_drop {
        params.tracker.verify_inlier_drop = d;
    }
    if let Some(a) = args.scale_align {
        params.tracker.depth_scale_align = a;
    }
    if let Some(n) = args.local_map_kfs {
        params.tracker.local_map_keyframes = n;
    }
    if let Some(n) = args.max_new_points {
        params.tracker.max_new_points = n;
    }
    params.tracker.fuse_duplicates |= args.fuse;
    if let Some(x) = args.kf_flow {
        params.tracker.keyframe_max_flow = x;
    }
    params.tracker.cull_new_depth_points |= args.cull_depth_points;
    if let Some(n) = args.kf_min_obs {
        params.tracker.keyframe_min_observations = n;
    }
    if let Some(r) = args.kf_ratio {
        params.tracker.keyframe_ratio = r;
    }
    params.tracker = override_section(&params.tracker, &args.set, "")?;
    params.orb = override_section(&params.orb, &args.set, "orb.")?;
    let mut tracker = Tracker::new(cam, params)?;
    let mut frame = Frame::default();
    let mut depth_buf = Vec::new();
    let mut gray = Vec::new();
    let mut decoder = sol_datasets::Decoder::default();
    let noise = Normal::new(0.0f32, args.corrupt_noise.max(1e-9))?;
    let mut out = RunOutput {
        traj: Trajectory::default(),
        final_traj: Trajectory::default(),
        times_ms: Vec::new(),
        cpu_ms: Vec::new(),
        stages: Vec::new(),
        lost: 0,
        breaks: 0,
        keyframes: 0,
        counters: Default::default(),
    };
    let limit = args.frames.unwrap_or(u64::MAX);
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let mut file = std::io::BufWriter::new(std::fs::File::create(&args.out)?);
    let mut frame_poses: Vec<Option<sol_geometry::Isometry3<f64>>> = Vec::new();
    // Per posed frame: dataset index, timestamp, published pose, reference keyframe.
    let mut references: Vec<(
        usize,
        f64,
        sol_geometry::Isometry3<f64>,
        Option<FrameReference>,
    )> = Vec::new();
    let mut frame_log = match &args.frame_log {
        Some(p) => Some(std::io::BufWriter::new(std::fs::File::create(p)?)),
        None => None,
    };
    while out.times_ms.len() < limit as usize {
        match src.read_next(&mut frame) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) if e.is_frame_error() => {
                eprintln!("skipping frame: {e}");
                continue;
            }
            Err(e) => return Err(e.into()),
        }
        if frame.seq % args.stride != args.stride_offset % args.stride
            || args.skip.iter().any(|&(a, b)| (a..=b).contains(&frame.seq))
        {
            continue;
        }
        let (w, h) = (frame.width as usize, frame.height as usize);
        let image = match frame.format {
            sol_datasets::PixelFormat::Gray8 => GrayImageView::new(&frame.pixels, w, h)?,
            sol_datasets::PixelFormat::Rgb8 => {
                gray.resize(w * h, 0);
                rgb_to_gray(&frame.pixels, w, h, &mut gray)?;
                GrayImageView::new(&gray, w, h)?
            }
        };
        let depth = match args.depth {
            DepthMode::Dataset if frame.has_depth() => Some(DepthView::new(&frame.depth, w, h)?),
            DepthMode::Corrupt if frame.has_depth() => {
                corrupt(&frame.depth, &mut depth_buf, args, &noise, frame.seq);
                Some(DepthView::new(&depth_buf, w, h)?)
            }
            DepthMode::Predicted => {
                let dir = args
                    .depth_dir
                    .as_ref()
                    .context("--depth predicted needs --depth-dir")?;
                let path = sol_datasets::depth_png_path(dir, frame.timestamp);
                let (dw, dh) = sol_datasets::read_depth_png(
                    &mut decoder,
                    &path,
                    sol_datasets::PRED_DEPTH_SCALE,
                    &mut depth_buf,
                )?;
                Some(DepthView::new(&depth_buf, dw as usize, dh as usize)?)
            }
            DepthMode::Constant => {
                depth_buf.clear();
                depth_buf.resize(w * h, args.constant_depth);
                Some(DepthView::new(&depth_buf, w, h)?)
            }
            _ => None,
        };
        let cpu0 = thread_cpu_s();
        let r = tracker.track(frame.seq, frame.timestamp, &image, depth.as_ref(), None)?;
        out.cpu_ms.push((thread_cpu_s() - cpu0) * 1e3);
        out.times_ms.push(r.tracking_s * 1e3);
        out.stages.push(r.timings);
        if let Some(log) = frame_log.as_mut() {
            writeln!(
                log,
                "{} {} {} {:.3} {:?} {:.2}",
                frame.seq,
                r.inliers,
                u8::from(r.keyframe_event.is_some()),
                r.tracking_s * 1e3,
                r.quality.source,
                r.quality.rmse_px
            )?;
        }
        if r.keyframe_event.is_some() {
            out.keyframes += 1;
        }
        if r.state != TrackingState::Ok {
            out.lost += 1;
        }
        let frame_index = frame.seq as usize;
        if frame_poses.len() <= frame_index {
            frame_poses.resize(frame_index + 1, None);
        }
        frame_poses[frame_index] = r.pose;
        if let (Some(p), true) = (r.pose, args.out_final.is_some()) {
            references.push((frame_index, frame.timestamp, p, r.reference));
        }
        if let Some(p) = r.pose {
            let t = p.translation.vector;
            let q = p.rotation;
            writeln!(
                file,
                "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
                frame.timestamp, t.x, t.y, t.z, q.i, q.j, q.k, q.w
            )?;
            out.traj.push(frame.timestamp, p);
        }
    }
    file.flush()?;
    tracker.wait_for_mapping()?;
    if let Some(path) = &args.out_final {
        let mut text = String::new();
        let mut final_poses = vec![None; frame_poses.len()];
        for (index, timestamp, online, reference) in &references {
            // A frame of a map dropped after a loss keeps its published pose.
            let mut p = *online;
            if let Some(r) = reference {
                p = tracker.final_pose(r)?.unwrap_or(p);
            }
            let (t, q) = (p.translation.vector, p.rotation);
            text.push_str(&format!(
                "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}\n",
                timestamp, t.x, t.y, t.z, q.i, q.j, q.k, q.w
            ));
            out.final_traj.push(*timestamp, p);
            final_poses[*index] = Some(p);
        }
        sol_datasets::trajectory::write_atomic(path, text.as_bytes())?;
        if src.info().kind == sol_datasets::DatasetKind::KittiOdometry {
            let mut rows = String::new();
            for p in &final_poses {
                sol_datasets::trajectory::push_kitti_row(&mut rows, p.as_ref());
            }
            sol_datasets::trajectory::write_atomic(&path.with_extension("kitti"), rows.as_bytes())?;
        }
    }
    out.breaks = tracker.breaks().len();
    out.counters = tracker.counters();
    if src.info().kind == sol_datasets::DatasetKind::KittiOdometry {
        // One row per frame (KITTI rows have no timestamp): a frame without a pose keeps its row.
        let mut text = String::new();
        for p in &frame_poses {
            sol_datasets::trajectory::push_kitti_row(&mut text, p.as_ref());
        }
        sol_datasets::trajectory::write_atomic(&args.out.with_extension("kitti"), text.as_bytes())?;
    }
    Ok(out)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn main() -> Result<()> {
    sol_runtime::service::init_tracing();
    let args = Args::parse();
    let out = run_once(&args)?;
    let mut t = out.times_ms.clone();
    t.sort_by(|a, b| a.total_cmp(b));
    println!(
        "frames {} posed {} not-ok {} breaks {} keyframe-events {}",
        out.times_ms.len(),
        out.traj.len(),
        out.lost,
        out.breaks,
        out.keyframes
    );
    let c = out.counters;
    println!(
        "stride {} losses {} relocalisations {} new-maps {} bridged {} frames-without-pose {} \
         motion-checks {}",
        args.stride,
        c.losses,
        c.relocalisations,
        c.new_maps,
        c.bridged_maps,
        c.frames_without_pose,
        c.motion_checks
    );
    println!(
        "tracking ms: median {:.2} p90 {:.2} p99 {:.2} max {:.2} mean {:.2}",
        percentile(&t, 0.5),
        percentile(&t, 0.9),
        percentile(&t, 0.99),
        t.last().copied().unwrap_or(f64::NAN),
        t.iter().sum::<f64>() / t.len().max(1) as f64
    );
    let mut cpu = out.cpu_ms.clone();
    cpu.sort_by(|a, b| a.total_cmp(b));
    println!(
        "tracking thread cpu ms: median {:.2} p90 {:.2} p99 {:.2} total {:.0}",
        percentile(&cpu, 0.5),
        percentile(&cpu, 0.9),
        percentile(&cpu, 0.99),
        cpu.iter().sum::<f64>()
    );
    let stage = |f: fn(&sol_slam::TrackTimings) -> f64| {
        let mut v: Vec<f64> = out.stages.iter().map(|s| f(s) * 1e3).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        (percentile(&v, 0.5), percentile(&v, 0.99))
    };
    let stages = [
        ("extract", stage(|s| s.extract_s)),
        ("prepare", stage(|s| s.prepare_s)),
        ("pose", stage(|s| s.pose_s)),
        ("keyframe", stage(|s| s.keyframe_s)),
    ];
    let text: Vec<String> = stages
        .iter()
        .map(|(n, (m, p))| format!("{n} {m:.2}/{p:.2}"))
        .collect();
    println!("stage ms (median/p99): {}", text.join("  "));
    let src = open_dataset(&args.dataset, &OpenOptions::default())?;
    if let Some(gt) = src.info().load_ground_truth()? {
        let finals = [("", &out.traj), ("final ", &out.final_traj)];
        for ((label, traj), alignment) in finals
            .iter()
            .filter(|(_, t)| !t.timestamps.is_empty())
            .flat_map(|f| [(f, Alignment::Se3), (f, Alignment::Sim3)])
        {
            let opts = TrajEvalOptions {
                association: Association::Time { max_diff: 0.01 },
                alignment,
                ..Default::default()
            };
            match sol_metrics::evaluate_trajectory(
                &gt.timestamps,
                &gt.poses,
                &traj.timestamps,
                &traj.poses,
                &opts,
            ) {
                Ok(r) => println!(
                    "{label}ATE {:?}: rmse {:.4} m (matched {}, scale {:.4}) RPE rot {:.3} deg trans {:.4} m",
                    alignment,
                    r.ate_rmse_m,
                    r.matched,
                    r.scale,
                    r.rpe_rot_rmse_deg,
                    r.rpe_trans_rmse_m
                ),
                Err(e) => println!("{label}ATE {alignment:?}: {e}"),
            }
        }
    }
    println!("trajectory written to {}", args.out.display());
    if args.determinism {
        let again = run_once(&args)?;
        let same = again.traj == out.traj;
        println!(
            "determinism: second run {} bit for bit",
            if same { "identical" } else { "DIFFERS" }
        );
        if !same {
            bail!("lockstep runs differ");
        }
    }
    Ok(())
}

/// `cfg` with each `KEY=VALUE` of `sets` whose key starts with `prefix` applied (the prefix
/// stripped; VALUE parsed as JSON, else taken as a string).
fn override_section<T>(cfg: &T, sets: &[String], prefix: &str) -> anyhow::Result<T>
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    let mut v = serde_json::to_value(cfg)?;
    for kv in sets {
        let (k, val) = kv
            .split_once('=')
            .with_context(|| format!("--set {kv}: expected KEY=VALUE"))?;
        let is_orb = k.starts_with("orb.");
        let Some(k) = k
            .strip_prefix(prefix)
            .filter(|_| is_orb != prefix.is_empty())
        else {
            continue;
        };
        let obj = v
            .as_object_mut()
            .context("config section is not an object")?;
        anyhow::ensure!(obj.contains_key(k), "--set {kv}: no such key");
        let parsed = serde_json::from_str(val).unwrap_or(serde_json::Value::String(val.into()));
        obj.insert(k.to_string(), parsed);
    }
    serde_json::from_value(v).context("--set: a value of the wrong type")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_overrides_tracker_and_orb_keys_and_rejects_unknown_ones() {
        let p = TrackerParams::default();
        let sets = vec![
            "motion_radius=15".to_string(),
            "orb.n_features=2000".to_string(),
        ];
        let t = override_section(&p.tracker, &sets, "").unwrap();
        assert_eq!(t.motion_radius, 15.0);
        assert_eq!(t.keyframe_ratio, p.tracker.keyframe_ratio);
        let o = override_section(&p.orb, &sets, "orb.").unwrap();
        assert_eq!(o.n_features, 2000);
        for bad in ["no_such_key=1", "motion_radius", "motion_radius=\"x\""] {
            assert!(
                override_section(&p.tracker, &[bad.to_string()], "").is_err(),
                "{bad}"
            );
        }
    }
}
