#!/usr/bin/env bash
# How much of a KITTI-07 pseudo RGB-D accuracy figure is luck (issue 10; not a test): runs the
# offline tracker (`slam_run`, lockstep, deterministic) on strides 1, 2 (offsets 0, 1) and 3
# (offsets 0, 1, 2) under small perturbations of the tracker's settings that no one would call
# a change of method (a search window 0.5 px wider, 10 ORB features more, ...), and prints
# ATE Sim(3) per run and, per stride, how many runs meet issue 10's floor (ATE <= 2x the same
# setting's stride 1) and how many exceed 1 m. A mechanism that makes strided tracking robust
# moves these counts; one run at one offset cannot tell it from a lucky perturbation.
#
#   tools/perturb_sweep.sh [SETTING ...]      SETTING = a `slam_run --set` KEY=VALUE, or `base`
#
# Default settings: base motion_radius=6.5 motion_radius=7.5 local_map_radius=2.9
# local_map_radius=3.1 orb.n_features=990 orb.n_features=1010 close_depth=3.4.
# Environment: XARGS (slam_run arguments added to every run, e.g. the candidate's `--set`),
# DEPTH_KITTI (default out/depthcache/kitti: `<timestamp>.png` metres x 5000, e.g. the
# `depth/` of `sol run config/kitti07.toml --mode lockstep --no-adapt --save-depth`), OUT
# (default out/perturb_sweep), SLAM_RUN, SOL_SHARED, JOBS (parallel settings, default 2).
# Measured (this script, defaults, on b29a50a's tracker): stride 1 32.5-36.1 cm; stride 2 10 of
# 16 runs meet the floor, 5 above 1 m, median 37.4 cm; stride 3 12 of 24, 12 above 1 m, median
# 115.0 cm. With 8 more settings (16 in all) stride 1 stays 28.9-37.3 cm, stride 2 23 of 32
# meet the floor (19.6-643 cm), stride 3 20 of 48 (21.4-851 cm).
# Candidate measured with it and not kept (XARGS="--set keyframe_max_flow=0.02", DSO's flow
# keyframe rule): stride 1 35.0-37.2 cm, stride 2 15 of 16 within the floor, 0 above 1 m,
# stride 3 14 of 24, 10 above 1 m (0.03: 16/16, stride 3 10/24, 14 above 1 m). But the stress
# bench (`tools/stress_bench.sh`, lockstep, same session, 0 -> 0.02 in the configs' [slam.tracker])
# got worse where it must not: 7-Scenes pseudo RGB-D stride 10 5.98 -> 14.43 cm, stride 3 5.17
# -> 5.58, KITTI-07 stride 1 32.66 -> 37.42, stride 3 40.93 -> 550.14 (lost); better: pseudo
# stride 1 5.48 -> 4.85, RGB-D strides 1/10 4.19/5.12 -> 3.94/4.31, KITTI stride 2 83.17 -> 49.32.
set -euo pipefail
cd "$(dirname "$0")/.."
SLAM_RUN=${SLAM_RUN:-target/release/slam_run}
SHARED=${SOL_SHARED:-../shared}
DK=${DEPTH_KITTI:-out/depthcache/kitti}
OUT=${OUT:-out/perturb_sweep}
JOBS=${JOBS:-2}
KITTI=$SHARED/data/kitti-odometry-07
[ -x "$SLAM_RUN" ] || { echo "$SLAM_RUN missing: cargo build --release --workspace --bins" >&2; exit 2; }
[ -d "$DK" ] || { echo "no predicted depth in $DK (see the header)" >&2; exit 2; }
settings=("$@")
[ ${#settings[@]} -gt 0 ] || settings=(base motion_radius=6.5 motion_radius=7.5 local_map_radius=2.9
    local_map_radius=3.1 orb.n_features=990 orb.n_features=1010 close_depth=3.4)
CASES="1:0 2:0 2:1 3:0 3:1 3:2"
one() { # setting -> "setting s1o0=ATE ..." (ATE cm, nan when the run failed)
    local s=$1 d=$OUT/${1//[^A-Za-z0-9._-]/_} line=$1 st o a
    local -a set=()
    [ "$s" = base ] || set=(--set "$s")
    mkdir -p "$d"
    for c in $CASES; do
        st=${c%:*} o=${c#*:}
        "$SLAM_RUN" --dataset "$KITTI" --depth predicted --depth-dir "$DK" --stride "$st" --stride-offset "$o" \
            --out "$d/s${st}o$o.tum" "${set[@]}" "${xargs_[@]}" >"$d/s${st}o$o.log" 2>&1 || true
        a=$(sed -n 's/^ATE Sim3: rmse \([0-9.]*\) m.*/\1/p' "$d/s${st}o$o.log")
        line+=" s${st}o$o=$(awk -v a="${a:-nan}" 'BEGIN{ if (a == "nan") print "nan"; else printf "%.1f", 100 * a }')"
    done
    echo "$line"
}
export -f one
export SLAM_RUN KITTI DK OUT CASES XARGS
mkdir -p "$OUT"
printf '%s\n' "${settings[@]}" | xargs -P "$JOBS" -I{} bash -c 'read -r -a xargs_ <<<"${XARGS:-}"; one "$1"' _ {} | tee "$OUT/table.txt"
python3 - "$OUT/table.txt" <<'PY'
import math, statistics, sys
rows = [dict(kv.split("=") for kv in l.split()[1:]) for l in open(sys.argv[1]) if l.strip()]
f = lambda v: float(v) if v != "nan" else math.inf
s1 = [f(r["s1o0"]) for r in rows]
print(f"settings {len(rows)}  stride 1: {min(s1):.1f}-{max(s1):.1f} cm")
for st in ("s2", "s3"):
    v = [(f(a), f(r["s1o0"])) for r in rows for k, a in r.items() if k.startswith(st)]
    ok = sum(a <= 2 * b for a, b in v)
    print(f"stride {st[1]}: runs {len(v)}, ATE <= 2x stride 1: {ok}, > 100 cm: {sum(a > 100 for a, _ in v)}, "
          f"median {statistics.median(a for a, _ in v):.1f} cm")
PY
