//! Deterministic perturbed copies of ground-truth trajectories for the evo agreement fixtures.
//!
//! `est_i = S · D_i · gt_i · N_i`: `N_i` white pose noise (position σ, rotation σ), `D_i` a drift
//! that accumulates per frame (translation and yaw), `S` a global similarity (so SE(3) and
//! Sim(3) alignment differ). TUM output drops every `drop_every`-th pose and jitters
//! timestamps by up to ±`jitter` seconds, so association is exercised too.
//!
//! ```text
//! cargo run --release -p sol-tools --bin eval_perturb -- \
//!   --input ../shared/data/7scenes-redkitchen/groundtruth.txt --format tum \
//!   --output tools/fixtures/7scenes_perturbed.tum --seed 1
//! ```

use anyhow::Context;
use clap::{Parser, ValueEnum};
use sol_datasets::{Trajectory, TrajectoryFormat};
use sol_geometry::{Isometry3, Sim3, UnitQuaternion, Vector3};
use std::path::PathBuf;

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Tum,
    Kitti,
}

/// Perturb a trajectory with known noise, drift and a global similarity.
#[derive(Parser)]
struct Args {
    /// Ground-truth trajectory.
    #[arg(long)]
    input: PathBuf,
    /// Format of input and output.
    #[arg(long, value_enum)]
    format: Format,
    /// Output file.
    #[arg(long)]
    output: PathBuf,
    /// PRNG seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Position noise σ, metres.
    #[arg(long, default_value_t = 0.01)]
    pos_sigma: f64,
    /// Rotation noise σ, degrees.
    #[arg(long, default_value_t = 0.5)]
    rot_sigma_deg: f64,
    /// Translation drift per frame, metres (along x of the world).
    #[arg(long, default_value_t = 0.0005)]
    drift_m: f64,
    /// Yaw drift per frame, degrees.
    #[arg(long, default_value_t = 0.01)]
    drift_deg: f64,
    /// Global scale of the estimate.
    #[arg(long, default_value_t = 0.8)]
    scale: f64,
    /// TUM: drop every n-th pose (0 = none).
    #[arg(long, default_value_t = 17)]
    drop_every: usize,
    /// TUM: maximal timestamp jitter, seconds.
    #[arg(long, default_value_t = 0.003)]
    jitter: f64,
}

/// SplitMix64: a tiny deterministic generator, independent of crate versions.
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in (0, 1).
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
    fn normal3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(self.normal(), self.normal(), self.normal()) * sigma
    }
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let fmt = match a.format {
        Format::Tum => TrajectoryFormat::Tum,
        Format::Kitti => TrajectoryFormat::Kitti,
    };
    let gt = Trajectory::load(&a.input, fmt)
        .with_context(|| format!("reading {}", a.input.display()))?;
    let mut rng = SplitMix(a.seed);
    let global = Sim3::new(
        UnitQuaternion::from_scaled_axis(Vector3::new(0.1, -0.3, 0.7)),
        Vector3::new(1.5, -0.4, 2.0),
        a.scale,
    );
    let mut out = Trajectory::default();
    for (i, (t, pose)) in gt.timestamps.iter().zip(&gt.poses).enumerate() {
        let noise = Isometry3::new(
            a.pos_sigma * rng.normal3(1.0),
            rng.normal3(a.rot_sigma_deg.to_radians()),
        );
        let k = i as f64;
        let drift = Isometry3::new(
            Vector3::new(a.drift_m * k, 0.5 * a.drift_m * k, 0.0),
            Vector3::new(0.0, 0.0, (a.drift_deg * k).to_radians()),
        );
        let jitter = (2.0 * rng.uniform() - 1.0) * a.jitter;
        let est = global.transform_pose(&(drift * pose * noise));
        if matches!(a.format, Format::Tum) {
            if a.drop_every > 0 && i % a.drop_every == a.drop_every - 1 {
                continue;
            }
            out.push(t + jitter, est);
        } else {
            out.push(*t, est);
        }
    }
    out.write(&a.output, fmt)?;
    eprintln!("wrote {} poses to {}", out.len(), a.output.display());
    Ok(())
}
