#!/usr/bin/env python3
"""OpenCV frame-to-frame PnP peer for tools/stress_bench.sh (the baseline of issue 10).

ORB 1000 features, brute-force Hamming matching with cross-check to the previous frame, 3-D
points from the previous frame's depth, cv2.solvePnPRansac + cv2.solvePnPRefineLM; no map.
Frames are chosen as sol's camera does (every --stride-th from --stride-offset, minus the seeded --drop-fraction drops
of sol_config::run::frame_dropped, at most --max-frames). Depth: the dataset's (TUM layout,
RGB-D) or --depth-dir PNGs named <timestamp>.png, value/--depth-scale metres (the predictions a
`sol run --save-depth` wrote: the same pseudo depth sol used). Writes a TUM trajectory (--out)
and, with --out-kitti, one KITTI row per dataset frame (nan rows for frames without a pose).
RANSAC with OpenCV's defaults (the issue's baseline). A failed PnP (< 15 inliers) leaves the frame without a pose and assumes no motion. Prints one
JSON line. Needs `pip install opencv-python-headless`.
"""
import argparse, json, math, os, time
import cv2
import numpy as np

M64 = (1 << 64) - 1


def dropped(seed, fraction, i):  # SplitMix64, as sol_config::run::frame_dropped
    z = (seed + (i + 1) * 0x9E3779B97F4A7C15) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return fraction > 0 and ((z ^ (z >> 31)) >> 11) / float(1 << 53) < fraction


def load(root):
    """[(timestamp, image, dataset depth or None)], K, depth factor."""
    seq = os.path.join(root, "sequences")
    if os.path.isdir(seq):  # KITTI odometry
        s = os.path.join(seq, sorted(os.listdir(seq))[0])
        p = [float(v) for v in open(os.path.join(s, "calib.txt")).readline().split()[1:]]
        ts = [float(l) for l in open(os.path.join(s, "times.txt")) if l.strip()]
        ims = sorted(os.listdir(os.path.join(s, "image_0")))
        K = np.array([[p[0], 0, p[2]], [0, p[5], p[6]], [0, 0, 1]])
        return [(t, os.path.join(s, "image_0", f), None) for t, f in zip(ts, ims)], K, 1.0
    cam = dict(l.split("#")[0].replace(" ", "").split("=") for l in open(os.path.join(root, "camera.toml")) if "=" in l.split("#")[0])
    K = np.array([[float(cam["fx"]), 0, float(cam["cx"])], [0, float(cam["fy"]), float(cam["cy"])], [0, 0, 1]])
    rows = [l.split() for l in open(os.path.join(root, "associations.txt")) if l.strip() and l[0] != "#"]
    return [(float(r[0]), os.path.join(root, r[1]), os.path.join(root, r[3])) for r in rows], K, float(cam.get("depth_factor", 5000))


def main():
    a = argparse.ArgumentParser()
    for k, d in [("--dataset", None), ("--depth-dir", None), ("--out", None), ("--out-kitti", None)]:
        a.add_argument(k, default=d)
    a.add_argument("--depth-scale", type=float, default=5000.0)
    a.add_argument("--stride", type=int, default=1)
    a.add_argument("--stride-offset", type=int, default=0, help="first frame of the strided subsequence (slam_run --stride-offset)")
    a.add_argument("--drop-fraction", type=float, default=0.0)
    a.add_argument("--drop-seed", type=int, default=0)
    a.add_argument("--max-frames", type=int, default=0)
    a.add_argument("--self-test", action="store_true", help="print the drop reference values")
    o = a.parse_args()
    if o.self_test:
        return print(json.dumps([i for i in range(1000) if dropped(0, 0.05, i)]))
    cv2.setNumThreads(1)
    frames, K, factor = load(o.dataset)
    sel = [i for i in range(o.stride_offset % o.stride, len(frames), o.stride) if not dropped(o.drop_seed, o.drop_fraction, i)]
    sel = sel[: o.max_frames] if o.max_frames > 0 else sel
    orb, bf = cv2.ORB_create(1000, 1.2, 8), cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    Kinv, pose, prev, poses, ms, lost = np.linalg.inv(K), np.eye(4), None, {}, [], 0
    for i in sel:
        t, img_path, dpath = frames[i]
        gray = cv2.imread(img_path, cv2.IMREAD_GRAYSCALE)
        dpath = os.path.join(o.depth_dir, f"{t:.6f}.png") if o.depth_dir else dpath
        raw = cv2.imread(dpath, cv2.IMREAD_UNCHANGED)
        # 0 = no depth; 65535 = saturated (predictions beyond 13.1 m at scale 5000): no depth.
        dm = np.where(raw == 65535, 0, raw).astype(np.float64) / (o.depth_scale if o.depth_dir else factor)
        t0 = time.perf_counter()
        kp, des = orb.detectAndCompute(gray, None)
        ok = prev is None
        if prev is not None and des is not None and prev[1] is not None:
            m = bf.match(prev[1], des)
            uv = np.array([prev[0][x.queryIdx].pt for x in m]).reshape(-1, 2)
            P2 = np.array([kp[x.trainIdx].pt for x in m]).reshape(-1, 2)
            px = np.minimum(np.rint(uv).astype(int), [prev[2].shape[1] - 1, prev[2].shape[0] - 1])
            z = prev[2][px[:, 1], px[:, 0]]
            P3 = (np.c_[uv, np.ones(len(uv))] @ Kinv.T) * z[:, None]
            P3, P2 = P3[z > 0], P2[z > 0]
            if len(P3) >= 15:
                r, rv, tv, inl = cv2.solvePnPRansac(P3, P2, K, None)  # OpenCV defaults: 100 it, 8 px, 0.99
                if r and inl is not None and len(inl) >= 15:
                    rv, tv = cv2.solvePnPRefineLM(P3[inl[:, 0]], P2[inl[:, 0]], K, None, rv, tv)
                    T = np.eye(4)
                    T[:3, :3], T[:3, 3] = cv2.Rodrigues(rv)[0], tv[:, 0]
                    pose, ok = pose @ np.linalg.inv(T), True  # world<-prev<-current
        ms.append((time.perf_counter() - t0) * 1e3)
        lost += not ok
        if ok:
            poses[i] = (t, pose.copy())
        prev = (kp, des, dm)
    with open(o.out, "w") as f:
        for i, (t, T) in sorted(poses.items()):
            rv = cv2.Rodrigues(T[:3, :3])[0][:, 0]
            ang = np.linalg.norm(rv)
            q = np.concatenate([rv / ang * math.sin(ang / 2) if ang > 0 else np.zeros(3), [math.cos(ang / 2)]])
            f.write(f"{t:.6f} " + " ".join(f"{x:.9f}" for x in [*T[:3, 3], *q]) + "\n")
    if o.out_kitti:
        with open(o.out_kitti, "w") as f:
            for i in range(max(sel) + 1 if sel else 0):
                f.write(" ".join(f"{x:.9e}" for x in poses[i][1][:3].ravel()) + "\n" if i in poses else " ".join(["nan"] * 12) + "\n")
    print(json.dumps({"frames": len(sel), "frames_without_pose": lost, "track_ms_median": float(np.median(ms)), "track_ms_p99": float(np.percentile(ms, 99))}))


if __name__ == "__main__":
    main()
