#!/usr/bin/env python3
"""Predicted depth against depth triangulated from ground-truth poses (issue 10 diagnosis).

    tools/depth_warp.py --dataset KITTI_SEQ_DIR --depth-dir DIR [--gap 2] [--every 4] [--seq 07]

KITTI odometry layout (`poses/SEQ.txt`, `sequences/SEQ/{image_0,times.txt,calib.txt}`);
DIR holds predicted depth PNGs named by timestamp (metres x 5000, `sol run --save-depth`'s
`depth/` or `net_predict_dataset`'s). For frame i and i+gap (every `--every`-th i): ORB 2000,
brute-force Hamming with cross-check, triangulation with the ground-truth relative pose, kept
where parallax > 1 deg, reprojection < 1.5 px and 0.5 < z < 80 m. Per pair it prints the
median of predicted/true depth (the network's scale that frame), that median over the nearer
and the farther half of the points and over the left and right half of the image, and the
logs of far/near and right/left: a network whose depth is one scale away from the truth has
logs near 0; a warped depth (out of domain) does not, and no per-frame scale alignment
removes that. Far points triangulate worse (parallax), so log(far/near) is the noisier of
the two. Needs numpy and opencv-python-headless.
Measured (KITTI-07, FastDepth depth of `sol run config/kitti07.toml --no-adapt --save-depth`,
gap 2, every 4th frame, 36 pairs): pred/true median 0.237, p10-p90 0.155-0.362 (the network's
scale varies x2.3 between frames); median |log(far/near)| 0.27, |log(right/left)| 0.48; at
frame 44, where stride 2's error enters, right/left -0.70 (the right half of the view 2x too
near relative to the left).
"""
import argparse

import cv2
import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--depth-dir", required=True)
    ap.add_argument("--seq", default="07")
    ap.add_argument("--gap", type=int, default=2)
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--pred-scale", type=float, default=5000.0, help="PNG value per metre")
    a = ap.parse_args()
    sd = f"{a.dataset}/sequences/{a.seq}"
    gt = np.loadtxt(f"{a.dataset}/poses/{a.seq}.txt").reshape(-1, 3, 4)
    times = np.loadtxt(f"{sd}/times.txt", ndmin=1)
    p0 = next(l for l in open(f"{sd}/calib.txt") if l.startswith("P0:")).split()[1:]
    k = np.array([float(v) for v in p0]).reshape(3, 4)[:, :3]
    cx = k[0, 2]
    orb = cv2.ORB_create(2000)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    homog = lambda i: np.vstack([gt[i], [0, 0, 0, 1]])
    print("frame  points  pred/true  near  far  log(far/near)  left  right  log(right/left)")
    rows = []
    for i in range(0, len(times) - a.gap, a.every):
        j = i + a.gap
        im_i = cv2.imread(f"{sd}/image_0/{i:06d}.png", cv2.IMREAD_GRAYSCALE)
        im_j = cv2.imread(f"{sd}/image_0/{j:06d}.png", cv2.IMREAD_GRAYSCALE)
        dep = cv2.imread(f"{a.depth_dir}/{times[i]:.6f}.png", cv2.IMREAD_UNCHANGED)
        if im_i is None or im_j is None or dep is None:
            print(f"{i:5d}  missing image or depth")
            continue
        dep = dep.astype(float) / a.pred_scale
        ki, di = orb.detectAndCompute(im_i, None)
        kj, dj = orb.detectAndCompute(im_j, None)
        if di is None or dj is None:
            continue
        m = bf.match(di, dj)
        if len(m) < 8:
            continue
        t = np.linalg.inv(homog(j)) @ homog(i)  # camera i -> camera j
        pi = np.float32([ki[x.queryIdx].pt for x in m])
        pj = np.float32([kj[x.trainIdx].pt for x in m])
        x = cv2.triangulatePoints(k @ np.eye(3, 4), k @ t[:3], pi.T, pj.T)
        x = x[:3] / x[3]
        xj = t[:3, :3] @ x + t[:3, 3:4]
        uv = k @ xj
        err = np.linalg.norm((uv[:2] / uv[2]).T - pj, axis=1)
        ci = -t[:3, :3].T @ t[:3, 3]
        ra = x / np.linalg.norm(x, axis=0)
        rb = (x - ci[:, None]) / np.linalg.norm(x - ci[:, None], axis=0)
        par = np.degrees(np.arccos(np.clip((ra * rb).sum(0), -1, 1)))
        u = pi[:, 0].astype(int).clip(0, dep.shape[1] - 1)
        v = pi[:, 1].astype(int).clip(0, dep.shape[0] - 1)
        pred = dep[v, u]
        z = x[2]
        ok = (z > 0.5) & (z < 80) & (err < 1.5) & (par > 1.0) & (pred > 0)
        if ok.sum() < 20:
            print(f"{i:5d}  {ok.sum():6d}  too few triangulated points")
            continue
        r, zt, uu = pred[ok] / z[ok], z[ok], pi[ok, 0]
        med = lambda s: float(np.median(r[s])) if s.sum() > 5 else float("nan")
        near, far = med(zt < np.median(zt)), med(zt >= np.median(zt))
        left, right = med(uu < cx), med(uu >= cx)
        rows.append((np.median(r), np.log(far / near), np.log(right / left)))
        print(f"{i:5d}  {ok.sum():6d}  {np.median(r):9.3f}  {near:.3f}  {far:.3f}  {np.log(far / near):+13.2f}"
              f"  {left:.3f}  {right:.3f}  {np.log(right / left):+15.2f}")
    if rows:
        s = np.array(rows)
        print(f"pairs {len(s)}: pred/true median {np.median(s[:, 0]):.3f}, p10-p90 "
              f"{np.percentile(s[:, 0], 10):.3f}-{np.percentile(s[:, 0], 90):.3f}; "
              f"median |log(far/near)| {np.nanmedian(np.abs(s[:, 1])):.2f}, "
              f"median |log(right/left)| {np.nanmedian(np.abs(s[:, 2])):.2f}")


if __name__ == "__main__":
    main()
