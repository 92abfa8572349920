#!/usr/bin/env python3
"""Per-frame RPE rotation error of slam_run output by frame class (issue 10 diagnosis).

    tools/rpe_by_class.py GT RUN[,RUN...] [--peer-dir DIR]

RUN is a slam_run output prefix P with P.tum (--out) and P.flog (--frame-log); several runs
(e.g. the stride offsets of one case) are pooled. The error of frame i is the rotation angle of
(T_gt(i-1)^-1 T_gt(i))^-1 (T_est(i-1)^-1 T_est(i)) over consecutive posed frames, the term of
`sol eval traj`'s RPE rotation RMSE. Classes: `kf` (frame i became a keyframe), `postkf`
(frame i-1 did), `other`; also by pose source and by local-map inliers. With --peer-dir, the
peer's trajectory of the same frames (DIR/<basename of P>.tum, tools/peers/opencv_pnp.py --out)
is scored on the same pairs. Prints RMS per class and the worst frames.
"""
import argparse, bisect, collections, math, os
import numpy as np


def rot(qx, qy, qz, qw):
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def load_tum(path):
    out = {}
    for line in open(path):
        if line.startswith("#") or not line.strip():
            continue
        v = [float(x) for x in line.split()]
        out[round(v[0], 3)] = rot(*v[4:8])
    return out


def angle(r):
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(r) - 1) / 2))))


def rms(v):
    return math.sqrt(sum(x * x for x in v) / len(v)) if v else float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("gt")
    ap.add_argument("runs")
    ap.add_argument("--peer-dir")
    ap.add_argument("--worst", type=int, default=8)
    a = ap.parse_args()
    gt = load_tum(a.gt)
    keys = sorted(gt)

    def gt_at(t):
        i = bisect.bisect_left(keys, t)
        return gt[min((keys[j] for j in (i - 1, i) if 0 <= j < len(keys)), key=lambda k: abs(k - t))]

    rows = []
    for run in a.runs.split(","):
        est = load_tum(run + ".tum")
        posed = [l.split() for l in open(run + ".flog") if l.split()[4] != "None"]
        ts = sorted(est)
        if len(posed) != len(ts):
            raise SystemExit(f"{run}: {len(posed)} posed frames in the log, {len(ts)} poses")
        peer = None
        if a.peer_dir:
            p = os.path.join(a.peer_dir, os.path.basename(run) + ".tum")
            peer = load_tum(p) if os.path.exists(p) else None
        for i in range(1, len(ts)):
            t0, t1 = ts[i - 1], ts[i]
            g = gt_at(t0).T @ gt_at(t1)
            e = angle(g.T @ (est[t0].T @ est[t1]))
            pe = angle(g.T @ (peer[t0].T @ peer[t1])) if peer and t0 in peer and t1 in peer else None
            prev, cur = posed[i - 1], posed[i]
            cls = "kf" if cur[2] == "1" else ("postkf" if prev[2] == "1" else "other")
            rows.append((os.path.basename(run), int(cur[0]), cls, e, pe, cur[4], int(cur[1]), float(cur[5])))

    groups = collections.defaultdict(list)
    for r in rows:
        inl = r[6]
        band = "<100" if inl < 100 else "100-149" if inl < 150 else "150-299" if inl < 300 else ">=300"
        for k in ("all", "class " + r[2], "source " + r[5], f"inliers {band} {r[2]}"):
            groups[k].append(r)
    print(f"{'group':<28} {'n':>4} {'sol':>6} {'peer':>6} {'ratio':>6}")
    for k in sorted(groups):
        g = groups[k]
        s = rms([r[3] for r in g])
        p = rms([r[4] for r in g if r[4] is not None])
        print(f"{k:<28} {len(g):>4} {s:6.3f} {p:6.3f} {s / p if p == p and p else float('nan'):6.2f}")
    print("worst frames:")
    for r in sorted(rows, key=lambda r: -r[3])[: a.worst]:
        pe = f"{r[4]:.2f}" if r[4] is not None else "-"
        print(f"  {r[0]} seq {r[1]} {r[2]} err {r[3]:.2f} peer {pe} {r[5]} inliers {r[6]} rmse {r[7]:.2f} px")


if __name__ == "__main__":
    main()
