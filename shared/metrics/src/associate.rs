//! Pairing estimated and ground-truth poses: by timestamp (TUM) or by index (KITTI).

/// Pairs of `(gt_index, est_index)`.
pub type Matches = Vec<(usize, usize)>;

/// Nearest-timestamp matching with `|Δt| ≤ max_diff`, the same rule as `evo`
/// (`sync.associate_trajectories`, nearest_time): the shorter list is walked in order and each
/// of its stamps takes the closest stamp of the longer list (ties go to the earlier one).
/// Both lists must be sorted ascending (trajectory files are).
pub fn associate_by_time(gt: &[f64], est: &[f64], max_diff: f64) -> Matches {
    // evo: the second (est) list is the "short" one unless gt has strictly fewer poses.
    let gt_shorter = gt.len() < est.len();
    let (short, long) = if gt_shorter { (gt, est) } else { (est, gt) };
    let mut out = Vec::with_capacity(short.len());
    if long.is_empty() {
        return out;
    }
    for (i, &t) in short.iter().enumerate() {
        if t < long[0] - max_diff || t > long[long.len() - 1] + max_diff {
            continue;
        }
        let mut j = long.partition_point(|&x| x <= t);
        if j >= long.len() {
            j = long.len() - 1;
        }
        let diff_ub = long[j] - t;
        let diff_lb = if j > 0 {
            t - long[j - 1]
        } else {
            f64::INFINITY
        };
        let best = if diff_ub <= max_diff && diff_ub < diff_lb {
            j
        } else if diff_lb <= max_diff && diff_lb <= diff_ub {
            j - 1
        } else {
            continue;
        };
        out.push(if gt_shorter { (i, best) } else { (best, i) });
    }
    out
}

/// Frame pairing for KITTI files, which hold one row per frame: poses whose frame stamps (row
/// index, or the same `times.txt` entry) are equal. Files without gaps pair `(i, i)`; a frame
/// the estimate has no pose for is left out instead of shifting every later pair.
/// Both lists must be sorted ascending (trajectory files are).
pub fn associate_by_index(gt: &[f64], est: &[f64]) -> Matches {
    let mut out = Vec::with_capacity(gt.len().min(est.len()));
    let (mut i, mut j) = (0, 0);
    while i < gt.len() && j < est.len() {
        if gt[i] == est[j] {
            out.push((i, j));
            i += 1;
            j += 1;
        } else if gt[i] < est[j] {
            i += 1;
        } else {
            j += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_within_tolerance() {
        let gt = [0.0, 0.1, 0.2, 0.3, 0.4];
        let est = [0.004, 0.199, 0.35, 0.41];
        let m = associate_by_time(&gt, &est, 0.01);
        assert_eq!(m, vec![(0, 0), (2, 1), (4, 3)]);
        let frames = [0.0, 1.0, 2.0, 3.0, 4.0];
        assert_eq!(
            associate_by_index(&frames[..3], &frames),
            vec![(0, 0), (1, 1), (2, 2)]
        );
        // The estimate has no pose for frame 1: frame 2 still pairs with frame 2.
        assert_eq!(
            associate_by_index(&frames, &[0.0, 2.0, 3.0]),
            vec![(0, 0), (2, 1), (3, 2)]
        );
    }
}
