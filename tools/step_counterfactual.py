#!/usr/bin/env python3
"""How much of a trajectory's ATE entered at given frames (issue 10 diagnosis, not a test).

    tools/step_counterfactual.py --est EST.tum --gt GT [--gt-times TIMES] FROM:TO ...

EST: TUM trajectory (camera-to-world; `slam_run --out` or a run's `trajectory.tum`). GT: TUM
ground truth, or KITTI poses (3x4 rows) with --gt-times (KITTI `times.txt`). Frames are
associated by nearest timestamp. Prints the ATE Sim(3) (Umeyama, RMSE) of the estimate as run,
then for each FROM:TO the ATE of a counterfactual estimate whose relative steps ending in a
frame FROM..TO (ground-truth frame numbers) are replaced by the ground truth's, scaled to the
estimate's mean step scale, and every other step kept: if the ATE falls to about the rest of
the run's level, the error entered there. Per-step rotation error, yaw of both steps and step
lengths in the range are listed with --steps. Needs numpy.
Measured (KITTI-07, FastDepth, --no-adapt, `tools/stress_bench.sh kitti`'s kitti-s2 trajectory,
ATE Sim(3) 83.2 cm, stride 1 32.7 cm): steps ending in 44..56 (the end of the first turn,
6 steps of 0.37-0.59 deg rotation error of one sign and 12-26 % too long) from ground truth ->
43.9 cm; 38..60 -> 37.1 cm; 100..120 -> 73.0 cm.
"""
import argparse
import math

import numpy as np


def quat_to_rot(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose(r, t):
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, t
    return m


def load_gt(path, times):
    if times:
        ts = np.loadtxt(times, ndmin=1)
        m = np.loadtxt(path).reshape(-1, 3, 4)
        return ts, [pose(x[:, :3], x[:, 3]) for x in m]
    g = np.loadtxt(path, ndmin=2)
    return g[:, 0], [pose(quat_to_rot(r[4:8]), r[1:4]) for r in g]


def ate_sim3(est, gt, keys):
    a = np.array([est[k][:3, 3] for k in keys])
    b = np.array([gt[k][:3, 3] for k in keys])
    ma, mb = a.mean(0), b.mean(0)
    u, s, vt = np.linalg.svd((b - mb).T @ (a - ma) / len(keys))
    d = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2, 2] = -1
    r = u @ d @ vt
    scale = np.trace(np.diag(s) @ d) / (a - ma).var(0).sum()
    fit = scale * (r @ a.T).T + (mb - scale * r @ ma)
    return math.sqrt(((b - fit) ** 2).sum(1).mean())


def angle_deg(r):
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(r) - 1) / 2))))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--est", required=True)
    ap.add_argument("--gt", required=True)
    ap.add_argument("--gt-times")
    ap.add_argument("--steps", action="store_true", help="list the steps of each range")
    ap.add_argument("ranges", nargs="*", help="FROM:TO ground-truth frame numbers")
    a = ap.parse_args()
    gts, gt = load_gt(a.gt, a.gt_times)
    e = np.loadtxt(a.est, ndmin=2)
    est = {int(np.argmin(np.abs(gts - r[0]))): pose(quat_to_rot(r[4:8]), r[1:4]) for r in e}
    keys = sorted(est)
    if len(keys) < 3:
        raise SystemExit("too few poses")
    step = lambda p, i, j: np.linalg.inv(p[i]) @ p[j]
    pairs = list(zip(keys, keys[1:]))
    len_e = sum(np.linalg.norm(step(est, i, j)[:3, 3]) for i, j in pairs)
    len_g = sum(np.linalg.norm(step(gt, i, j)[:3, 3]) for i, j in pairs)
    if len_g <= 0:
        raise SystemExit("the ground truth does not move")
    s = len_e / len_g
    print(f"poses {len(keys)}  ATE Sim(3) as run {100 * ate_sim3(est, gt, keys):.1f} cm")
    for rng in a.ranges:
        lo, hi = (int(v) for v in rng.split(":"))
        cf = {keys[0]: est[keys[0]]}
        for i, j in pairs:
            d = step(est, i, j)
            if lo <= j <= hi:
                d = step(gt, i, j).copy()
                d[:3, 3] *= s
                if a.steps:
                    de = step(est, i, j)
                    yaw = lambda m: math.degrees(math.atan2(m[0, 2], m[2, 2]))
                    print(f"  step {i}->{j}: rotation error {angle_deg(d[:3, :3].T @ de[:3, :3]):.3f} deg"
                          f"  yaw gt {yaw(d):+.2f} est {yaw(de):+.2f} deg"
                          f"  length est/gt {np.linalg.norm(de[:3, 3]) / max(np.linalg.norm(d[:3, 3]), 1e-12):.2f}")
            cf[j] = cf[i] @ d
        print(f"steps ending in {lo}..{hi} from ground truth: ATE Sim(3) {100 * ate_sim3(cf, gt, keys):.1f} cm")


if __name__ == "__main__":
    main()
