//! KITTI odometry devkit errors over path-length segments (t_rel %, r_rel deg/100 m), and the
//! same computation over short segments (e.g. 10/20/50 m) as drift for short sequences.

use crate::MetricsError;
use serde::{Deserialize, Serialize};
use sol_geometry::Isometry3;

/// Devkit default segment lengths, metres.
pub const KITTI_LENGTHS: [f64; 8] = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0];
/// Segment lengths for sequences shorter than 100 m.
pub const SHORT_LENGTHS: [f64; 3] = [10.0, 20.0, 50.0];
/// The devkit evaluates every 10th frame as a segment start.
pub const STEP_FRAMES: usize = 10;

/// Errors for one segment length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SegmentError {
    /// Segment length, metres.
    pub length_m: f64,
    /// Mean translation error as a percentage of the length.
    pub t_rel_pct: f64,
    /// Mean rotation error, degrees per 100 m.
    pub r_rel_deg_per_100m: f64,
    /// Number of segments of this length.
    pub segments: usize,
}

/// Devkit result: per length and averaged over all segments of all lengths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentErrors {
    /// Per segment length (lengths without any segment are omitted).
    pub per_length: Vec<SegmentError>,
    /// Mean t_rel over all segments, percent (`None` if no segment fits).
    pub t_rel_pct: Option<f64>,
    /// Mean r_rel over all segments, degrees per 100 m.
    pub r_rel_deg_per_100m: Option<f64>,
    /// Lengths that fit no segment (sequence too short).
    pub undefined_lengths: Vec<f64>,
}

/// Cumulative path length along the ground truth.
fn distances(poses: &[Isometry3<f64>]) -> Vec<f64> {
    let mut d = Vec::with_capacity(poses.len());
    let mut acc = 0.0;
    for (i, p) in poses.iter().enumerate() {
        if i > 0 {
            acc += (p.translation.vector - poses[i - 1].translation.vector).norm();
        }
        d.push(acc);
    }
    d
}

/// KITTI devkit `calcSequenceErrors`: for every 10th start frame and each length, the first
/// frame whose GT path exceeds the length closes the segment; the error
/// `(P_rel)⁻¹ Q_rel` is divided by the length.
pub fn segment_errors(
    gt: &[Isometry3<f64>],
    est: &[Isometry3<f64>],
    lengths: &[f64],
) -> Result<SegmentErrors, MetricsError> {
    if gt.len() != est.len() {
        return Err(MetricsError::LengthMismatch {
            gt: gt.len(),
            est: est.len(),
        });
    }
    let dist = distances(gt);
    let mut sums = vec![(0.0f64, 0.0f64, 0usize); lengths.len()];
    for first in (0..gt.len()).step_by(STEP_FRAMES) {
        for (k, &len) in lengths.iter().enumerate() {
            let Some(last) = (first..gt.len()).find(|&i| dist[i] > dist[first] + len) else {
                continue;
            };
            let q = gt[first].inverse() * gt[last];
            let p = est[first].inverse() * est[last];
            let e = p.inverse() * q;
            let m = e.rotation.to_rotation_matrix();
            let d = (0.5 * (m[(0, 0)] + m[(1, 1)] + m[(2, 2)] - 1.0)).clamp(-1.0, 1.0);
            sums[k].0 += e.translation.vector.norm() / len;
            sums[k].1 += d.acos() / len;
            sums[k].2 += 1;
        }
    }
    let mut out = SegmentErrors {
        per_length: Vec::new(),
        t_rel_pct: None,
        r_rel_deg_per_100m: None,
        undefined_lengths: Vec::new(),
    };
    let (mut t_all, mut r_all, mut n_all) = (0.0, 0.0, 0usize);
    for (&len, &(t, r, n)) in lengths.iter().zip(&sums) {
        if n == 0 {
            out.undefined_lengths.push(len);
            continue;
        }
        out.per_length.push(SegmentError {
            length_m: len,
            t_rel_pct: 100.0 * t / n as f64,
            r_rel_deg_per_100m: 100.0 * (r / n as f64).to_degrees(),
            segments: n,
        });
        t_all += t;
        r_all += r;
        n_all += n;
    }
    if n_all > 0 {
        out.t_rel_pct = Some(100.0 * t_all / n_all as f64);
        out.r_rel_deg_per_100m = Some(100.0 * (r_all / n_all as f64).to_degrees());
    }
    Ok(out)
}
