#!/usr/bin/env python3
"""Writes a copy of a TUM-layout dataset (e.g. 7scenes-redkitchen) with images resized by SCALE.

    tools/scale_dataset.py SRC DST SCALE

Colour images are resized with area interpolation (JPEG quality 95, same file names), depth PNGs
with nearest neighbour (16-bit values kept, so no depth is invented across edges); `camera.toml`
gets the scaled intrinsics (pixel-centre convention of sol_geometry::PinholeCamera::resized:
f' = f·s, c' = (c + 0.5)·s − 0.5) and size, and the index / ground-truth files are copied.
`tools/stress_bench.sh` uses it for its 0.6× cases: the services take their intrinsics from the
dataset's calibration file, so a downscaled dataset runs through every service (and the OpenCV
peer) unchanged. An existing DST with a complete `camera.toml` is left as is. Needs
`pip install opencv-python-headless`.
"""
import os
import shutil
import sys

import cv2


def main() -> int:
    if len(sys.argv) != 4:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    src, dst, s = sys.argv[1], sys.argv[2], float(sys.argv[3])
    if not 0 < s <= 1:
        print(f"SCALE must be in (0, 1], got {s}", file=sys.stderr)
        return 2
    if os.path.exists(os.path.join(dst, "camera.toml")):
        return 0
    cam = {}
    lines = open(os.path.join(src, "camera.toml")).read().splitlines()
    for line in lines:
        key, _, val = line.split("#")[0].partition("=")
        if val:
            cam[key.strip()] = float(val)
    w, h = round(cam["width"] * s), round(cam["height"] * s)
    sx, sy = w / cam["width"], h / cam["height"]
    new = {"fx": cam["fx"] * sx, "fy": cam["fy"] * sy, "cx": (cam["cx"] + 0.5) * sx - 0.5,
           "cy": (cam["cy"] + 0.5) * sy - 0.5, "width": w, "height": h}
    tmp = dst + ".partial"
    shutil.rmtree(tmp, ignore_errors=True)
    for sub in ("rgb", "depth"):
        os.makedirs(os.path.join(tmp, sub))
    for name in os.listdir(src):
        if name.endswith(".txt"):
            shutil.copy(os.path.join(src, name), os.path.join(tmp, name))
    for name in sorted(os.listdir(os.path.join(src, "rgb"))):
        img = cv2.imread(os.path.join(src, "rgb", name), cv2.IMREAD_COLOR)
        out = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        cv2.imwrite(os.path.join(tmp, "rgb", name), out, [cv2.IMWRITE_JPEG_QUALITY, 95])
    for name in sorted(os.listdir(os.path.join(src, "depth"))):
        d = cv2.imread(os.path.join(src, "depth", name), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(os.path.join(tmp, "depth", name), cv2.resize(d, (w, h), interpolation=cv2.INTER_NEAREST))
    with open(os.path.join(tmp, "camera.toml"), "w") as f:
        f.write(f"# {os.path.basename(src)} resized {s}x by tools/scale_dataset.py\n")
        for line in lines:
            key = line.split("#")[0].partition("=")[0].strip()
            if key in new:
                v = new[key]
                line = f"{key} = {v}" if key in ("width", "height") else f"{key} = {v:.6f}"
            f.write(line + "\n")
    os.rename(tmp, dst)
    return 0


if __name__ == "__main__":
    sys.exit(main())
