#!/usr/bin/env bash
# Adaptation against the frozen network over every stride offset (issue 11): one strided run is
# one sample of a motion, and tracking chaos makes a single offset's ATE swing 2-3x either way
# (7-Scenes stride 3, learner-paced, session 13: no-adapt 5.17 / 16.73 / 5.78 cm at offsets
# 0 / 1 / 2). So the "never worse than no adaptation" floors are judged here on the median over
# offsets 0..STRIDE-1, each offset run with the config and with `--no-adapt` by the same binary.
# Learner-paced configs are deterministic, so the table does not depend on machine load.
#
#   tools/offsets_bench.sh CONFIG STRIDE [extra sol-run args...]
#   e.g. tools/offsets_bench.sh config/ablation/7scenes-full.toml 3
#
# Output: per offset ATE Sim(3) and AbsRel (with --save-depth) of both rows and their ratio, then
# the medians. Needs the workspace build; runs in $OUT (default out/offsets_bench).
set -euo pipefail
CONFIG=${1:?config}
STRIDE=${2:?stride}
shift 2
OUT=${OUT:-out/offsets_bench}
S=${CARGO_TARGET_DIR:-target}/release/sol
mkdir -p "$OUT"
for ((k = 0; k < STRIDE; k++)); do
  for row in adapt frozen; do
    d="$OUT/o$k-$row"
    extra=()
    [ "$row" = frozen ] && extra=(--no-adapt)
    rm -rf "$d"
    "$S" run "$CONFIG" --stride "$STRIDE" --stride-offset "$k" --save-depth "${extra[@]}" "$@" \
      --out "$d" > "$d.log" 2>&1 || { echo "offset $k $row: sol run failed, see $d.log"; exit 1; }
  done
done
python3 - "$OUT" "$STRIDE" "$S" <<'PY'
import json, os, statistics, subprocess, sys
out, stride, sol = sys.argv[1], int(sys.argv[2]), sys.argv[3]
def metrics(d):
    r = json.load(open(os.path.join(d, "report.json")))
    ds = r["dataset"]
    gt = [os.path.join(ds, f) for f in ("groundtruth.txt", "poses/07.txt") if os.path.exists(os.path.join(ds, f))]
    kitti = os.path.exists(os.path.join(d, "trajectory.kitti")) and "kitti" in ds
    est = os.path.join(d, "trajectory.kitti" if kitti else "trajectory.tum")
    args = [sol, "eval", "traj", "--gt", gt[0], "--est", est, "--align", "sim3", "--json"]
    if kitti:
        args += ["--format", "kitti"]
    ate = json.loads(subprocess.run(args, capture_output=True, text=True, check=True).stdout)["ate_rmse_m"]
    absrel = None
    if os.path.exists(os.path.join(ds, "groundtruth.txt")):
        e = subprocess.run([sol, "eval", "depth", "--dataset", ds, "--pred", os.path.join(d, "depth"), "--json"],
                           capture_output=True, text=True)
        if e.returncode == 0:
            absrel = json.loads(e.stdout)["mean"]["abs_rel"]
    return ate, absrel
rows = []
print(f"{'offset':>6} {'ATE adapt':>10} {'frozen':>8} {'ratio':>6} {'AbsRel adapt':>13} {'frozen':>8} {'ratio':>6}")
for k in range(stride):
    (a_ate, a_rel), (f_ate, f_rel) = metrics(f"{out}/o{k}-adapt"), metrics(f"{out}/o{k}-frozen")
    rows.append((a_ate, f_ate, a_rel, f_rel))
    rel = lambda x: "-" if x is None else f"{x:.4f}"
    ratio = lambda a, b: "-" if a is None or b is None else f"{a / b:.3f}"
    print(f"{k:>6} {100*a_ate:>8.2f}cm {100*f_ate:>6.2f}cm {ratio(a_ate, f_ate):>6} {rel(a_rel):>13} {rel(f_rel):>8} {ratio(a_rel, f_rel):>6}")
med = lambda xs: statistics.median(xs) if xs and None not in xs else None
ma, mf = med([r[0] for r in rows]), med([r[1] for r in rows])
ra, rf = med([r[2] for r in rows]), med([r[3] for r in rows])
print(f"median ATE adapt {100*ma:.2f} cm, frozen {100*mf:.2f} cm, ratio {ma/mf:.3f}"
      + ("" if ra is None else f"; median AbsRel adapt {ra:.4f}, frozen {rf:.4f}, ratio {ra/rf:.3f}"))
PY
