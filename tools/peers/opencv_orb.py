#!/usr/bin/env python3
"""OpenCV ORB peer for tools/orb_bench.sh.

Reads the grey frames written by `orb_bench --dump-gray FILE` (u32 n, w, h little-endian, then
n*w*h bytes), runs `cv2.ORB_create(1000, 1.2, 8).detectAndCompute` on one thread
(`cv2.setNumThreads(1)`): one warm-up pass, then PASSES timed passes. Prints one JSON line
(median_ms, p90_ms, median_features). Needs `pip install opencv-python-headless`.
"""
import json
import struct
import sys
import time

import cv2
import numpy as np


def main() -> int:
    if len(sys.argv) < 2:
        print("usage: opencv_orb.py FRAMES.u8 [PASSES]", file=sys.stderr)
        return 2
    passes = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    with open(sys.argv[1], "rb") as f:
        n, w, h = struct.unpack("<III", f.read(12))
        data = np.frombuffer(f.read(n * w * h), dtype=np.uint8)
    if data.size != n * w * h:
        print(f"{sys.argv[1]}: truncated", file=sys.stderr)
        return 1
    frames = [np.ascontiguousarray(data[i * w * h:(i + 1) * w * h].reshape(h, w)) for i in range(n)]
    cv2.setNumThreads(1)
    orb = cv2.ORB_create(1000, 1.2, 8)
    for g in frames:
        orb.detectAndCompute(g, None)
    times, counts = [], []
    for _ in range(passes):
        for g in frames:
            t = time.perf_counter()
            kps, _ = orb.detectAndCompute(g, None)
            times.append((time.perf_counter() - t) * 1e3)
            counts.append(len(kps))
    times.sort()
    counts.sort()
    q = lambda p: times[round((len(times) - 1) * p)]
    print(json.dumps({
        "impl": "opencv " + cv2.__version__,
        "frames": n,
        "passes": passes,
        "width": w,
        "height": h,
        "median_ms": q(0.5),
        "p90_ms": q(0.9),
        "median_features": counts[len(counts) // 2],
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
