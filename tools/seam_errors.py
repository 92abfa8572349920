#!/usr/bin/env python3
"""Trajectory seams against ground truth (not a test): where a run's SLAM was not tracking.

    tools/seam_errors.py GROUNDTRUTH.txt RUN_DIR

Reads RUN_DIR/trajectory.tum and RUN_DIR/frames.csv (TUM timestamps, 7-Scenes / TUM layout
ground truth), fits one Sim(3) (Umeyama) of the whole trajectory to the ground truth and prints
the ATE, then for each seam — a stretch of frames not `ok` (recently lost, lost, recovering) or
of frames the SLAM never tracked (a gap in `frames.csv`: stalled, restarting) — the *step
error* across it: the estimated displacement from
the last pose before to the first `ok` pose after, minus the ground truth's (and the largest
such step error of the three frames after it: a wrong pose right after a seam shows there). A jump of the
trajectory at a seam shows here as a step error far above the per-frame ones (the largest of
those are listed too); `report.json`'s `trajectory_jump` (constant-velocity extrapolation over
the seam, no ground truth) grows with the seam's length even without a jump.
"""
import sys

import numpy as np


def load_tum(path):
    out = {}
    for line in open(path):
        if line.startswith("#") or not line.strip():
            continue
        v = [float(x) for x in line.split()]
        out[round(v[0], 4)] = np.array(v[1:4])
    return out


def main():
    gt_path, run = sys.argv[1], sys.argv[2]
    gt, est = load_tum(gt_path), load_tum(run + "/trajectory.tum")
    ts = sorted(t for t in est if t in gt)
    a = np.array([est[t] for t in ts])
    b = np.array([gt[t] for t in ts])
    ma, mb = a.mean(0), b.mean(0)
    x, y = a - ma, b - mb
    u, s, vt = np.linalg.svd(y.T @ x / len(ts))
    d = np.eye(3)
    if np.linalg.det(u @ vt) < 0:
        d[2, 2] = -1
    r = u @ d @ vt
    scale = np.trace(np.diag(s) @ d) / (x**2).sum() * len(ts)
    e = (scale * (r @ a.T)).T + (mb - scale * r @ ma)
    err = np.linalg.norm(e - b, axis=1)
    print(f"ATE Sim(3) rmse {np.sqrt((err**2).mean()) * 100:.2f} cm, {len(ts)} poses, scale {scale:.3f}")
    index = {t: i for i, t in enumerate(ts)}
    steps = np.linalg.norm((e[1:] - e[:-1]) - (b[1:] - b[:-1]), axis=1)
    states = []
    for line in open(run + "/frames.csv").readlines()[1:]:
        seq, t, state = line.strip().split(",")
        states.append((int(seq), round(float(t), 4), state))
    states.sort()
    start, prev = None, None
    for seq, t, state in states:
        if prev is not None and seq > prev + 1 and start is None:
            start = prev + 1
        prev = seq
        if state != "ok":
            start = seq if start is None else start
            continue
        if start is None:
            continue
        i = index.get(t)
        if i:
            after = steps[i - 1 : i + 3].max()
            print(
                f"  seam {start}..{seq - 1}, ok at {seq}: step error {steps[i - 1] * 100:.1f} cm,"
                f" max over the next 3 frames {after * 100:.1f} cm"
            )
        start = None
    worst = ", ".join(f"{steps[i] * 100:.1f}" for i in np.argsort(-steps)[:5])
    print(f"  largest step errors anywhere (cm): {worst}")


if __name__ == "__main__":
    main()
