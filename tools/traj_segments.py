#!/usr/bin/env python3
"""Where a trajectory's error comes from: scale drift per window and orientation error over time.

    tools/traj_segments.py --est EST.tum --gt GT [--gt-times TIMES] [--window N]

EST: TUM trajectory (`t tx ty tz qx qy qz qw`, camera-to-world; slam_run's or sol's output).
GT: TUM ground truth (same layout), or KITTI poses (3x4 rows) with --gt-times (KITTI
`times.txt`). Frames are associated by nearest timestamp.

Prints, per window of N estimated frames, the ratio of ground-truth to estimated path length
normalised by the whole run's ratio (1 = the run's mean scale; 0.5 = the estimate moved twice
as far as it should there), and the orientation error |log(R_gt^T R_est)| in degrees every
N frames (both trajectories start at their first pose, no alignment). A Sim(3) ATE that grows
with stride while the rotation stays small is scale drift when the ratios wander from 1.
Needs numpy.
"""
import argparse
import math

import numpy as np


def quat_to_rot(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rot_angle_deg(r):
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(r) - 1) / 2))))


def load_gt(path, times):
    if times:
        ts = np.loadtxt(times, ndmin=1)
        m = np.loadtxt(path).reshape(-1, 3, 4)
        return ts, m[:, :, 3], m[:, :, :3]
    g = np.loadtxt(path, ndmin=2)
    return g[:, 0], g[:, 1:4], np.array([quat_to_rot(q) for q in g[:, 4:8]])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--est", required=True)
    ap.add_argument("--gt", required=True)
    ap.add_argument("--gt-times")
    ap.add_argument("--window", type=int, default=10)
    a = ap.parse_args()
    gts, gtp, gtr = load_gt(a.gt, a.gt_times)
    e = np.loadtxt(a.est, ndmin=2)
    idx = np.array([int(np.argmin(np.abs(gts - t))) for t in e[:, 0]])
    pe, pg = e[:, 1:4], gtp[idx]
    de = np.linalg.norm(np.diff(pe, axis=0), axis=1)
    dg = np.linalg.norm(np.diff(pg, axis=0), axis=1)
    if de.sum() <= 0:
        raise SystemExit("the estimate does not move")
    s = dg.sum() / de.sum()
    print(f"frames {len(idx)}  path gt {dg.sum():.2f} m  est {de.sum():.3f}  gt/est {s:.3f}")
    w = max(1, a.window)
    cells = []
    for i in range(0, len(de), w):
        est = de[i:i + w].sum() * s
        cells.append(f"{idx[i]}:{dg[i:i + w].sum() / est:.2f}" if est > 0 else f"{idx[i]}:-")
    print("step-length ratio gt/est per window (first gt frame:ratio):", " ".join(cells))
    r0e, r0g = quat_to_rot(e[0, 4:8]), gtr[idx[0]]
    errs = []
    for k in range(0, len(idx), w):
        re = r0e.T @ quat_to_rot(e[k, 4:8])
        rg = r0g.T @ gtr[idx[k]]
        errs.append(f"{idx[k]}:{rot_angle_deg(rg.T @ re):.2f}")
    print("orientation error deg (gt frame:error):", " ".join(errs))


if __name__ == "__main__":
    main()
