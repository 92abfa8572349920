#!/usr/bin/env bash
# Accuracy of a strided case over several stride offsets (issue 10): at stride N the frames
# `offset, offset+N, ...` for offset 0..N-1 are N different subsequences of the same motion, and
# a result at one offset alone is largely luck (7-Scenes stride 10 ATE spans 4.2-27.8 cm over
# the ten offsets). Runs the offline tracker (`slam_run`, lockstep, deterministic) per offset and
# the OpenCV frame-to-frame PnP peer (tools/peers/opencv_pnp.py) on the same frames, and prints
# per-offset and median/max ATE and RPE rotation of both.
#
#   tools/stride_offsets.sh CASE...         CASE = rgbd-sN | pseudo-sN | kitti-sN
#
# rgbd: 7-Scenes redkitchen, dataset depth (with config/7scenes-rgbd.toml's
# depth_residual_baseline), ATE SE(3). pseudo: 7-Scenes with predicted depth
# PNGs from $DEPTH_7S, ATE Sim(3). kitti: KITTI-07 with predicted depth from $DEPTH_KITTI,
# ATE Sim(3). Predicted depth folders hold `<timestamp>.png` (metres × 5000), as written by
# `net_predict_dataset` or by `sol run --save-depth` (its `depth/` folder).
#
# Offsets: 0..min(N, $MAX_OFFSETS)-1 (MAX_OFFSETS default 5); stride 1 has offset 0 only.
# Environment: OUT (default out/stride_offsets; per-run logs and trajectories), XARGS (extra
# slam_run arguments, e.g. "--set depth_residual=false"), PEER=0 (no peer columns), PEER_CACHE
# (default ${TMPDIR:-/tmp}/sol-peer-cache: the peer does not depend on sol, so its evaluation
# per case and offset is kept there and reused), SLAM_RUN (default target/release/slam_run),
# SOL (default target/release/sol, for `sol eval traj`), SOL_SHARED (default ../shared),
# DEPTH_7S / DEPTH_KITTI (default out/depthcache/7s, out/depthcache/kitti), PYTHON.
# The line per case `CASE median ...` is the one to compare between builds; it evaluates the
# poses as published online (`sol.tum`). `CASE final median ...` evaluates the final
# keyframe-relative trajectory of the same runs (`sol.final.tum`, slam_run --out-final: each
# frame relative to its reference keyframe after the last local BA, as ORB-SLAM3 saves it).
# Measured (this script, medians online -> final, RPE rotation deg; ATE cm): rgbd-s1 0.235 ->
# 0.233, s3 0.370 -> 0.369, s6 0.589 -> 0.587, s10 0.862 -> 0.850, s15 1.254 -> 1.225 (ATE
# 4.19/4.15/4.41/5.23/6.21 -> 4.14/4.07/4.24/5.22/6.01); pseudo-s10 1.191 -> 1.135 (ATE 17.59
# -> 17.38); kitti-s1 0.113 -> 0.102 (ATE 28.92 -> 28.57).
set -euo pipefail
cd "$(dirname "$0")/.."
SLAM_RUN=${SLAM_RUN:-target/release/slam_run}
SOL=${SOL:-target/release/sol}
PY=${PYTHON:-python3}
SHARED=${SOL_SHARED:-../shared}
OUT=${OUT:-out/stride_offsets}
MAXO=${MAX_OFFSETS:-5}
PEER=${PEER:-1}
PCACHE=${PEER_CACHE:-${TMPDIR:-/tmp}/sol-peer-cache}
D7=${DEPTH_7S:-out/depthcache/7s}
DK=${DEPTH_KITTI:-out/depthcache/kitti}
SCENES=$SHARED/data/7scenes-redkitchen
KITTI=$SHARED/data/kitti-odometry-07
read -r -a xargs_ <<<"${XARGS:-}"
[ $# -gt 0 ] || { sed -n 2,31p "$0"; exit 2; }
[ -x "$SLAM_RUN" ] && [ -x "$SOL" ] || { echo "$SLAM_RUN or $SOL missing: cargo build --release --workspace --bins" >&2; exit 2; }
mkdir -p "$OUT" "$PCACHE"
echo "load at start: $(uptime)"

# eval GT EST FMT ALIGN -> "ate_cm rpe_deg" (or "nan nan")
evaluate() {
    "$SOL" eval traj --gt "$1" --est "$2" --format "$3" --align "$4" --json 2>/dev/null |
        "$PY" -c "import json,sys;d=json.load(sys.stdin);print('%.2f %.3f'%(d['ate_rmse_m']*100,d['rpe_rot_rmse_deg']))" ||
        echo "nan nan"
}

for c in "$@"; do
    kind=${c%%-*} stride=${c#*-s}
    [[ $stride =~ ^[0-9]+$ ]] && [ "$stride" -ge 1 ] || { echo "bad case $c (rgbd-sN, pseudo-sN, kitti-sN)" >&2; exit 2; }
    case $kind in
        # slam_run takes the built-in tracker defaults: rgbd adds the key config/7scenes-rgbd.toml sets.
        rgbd) data=$SCENES dm=(--depth dataset --set depth_residual_baseline=0.08) gt=$SCENES/groundtruth.txt fmt=tum align=se3 pdepth=() ;;
        pseudo) data=$SCENES dm=(--depth predicted --depth-dir "$D7") gt=$SCENES/groundtruth.txt fmt=tum align=sim3 pdepth=(--depth-dir "$D7") ;;
        kitti) data=$KITTI dm=(--depth predicted --depth-dir "$DK") gt=$KITTI/poses/07.txt fmt=kitti align=sim3 pdepth=(--depth-dir "$DK") ;;
        *) echo "bad case $c (rgbd-sN, pseudo-sN, kitti-sN)" >&2; exit 2 ;;
    esac
    n=$((stride < MAXO ? stride : MAXO))
    rows=""
    for ((o = 0; o < n; o++)); do
        d=$OUT/$c-o$o
        mkdir -p "$d"
        "$SLAM_RUN" --dataset "$data" "${dm[@]}" --stride "$stride" --stride-offset $o \
            --out "$d/sol.tum" --out-final "$d/sol.final.tum" "${xargs_[@]}" >"$d/sol.log" 2>&1 || echo "$c offset $o: slam_run failed (see $d/sol.log)" >&2
        est=$d/sol.tum
        [ $fmt = kitti ] && est=$d/sol.kitti
        s=$(evaluate "$gt" "$est" $fmt $align)
        fest=$d/sol.final.tum
        [ $fmt = kitti ] && fest=$d/sol.final.kitti
        sf=$(evaluate "$gt" "$fest" $fmt $align)
        lost=$(sed -n 's/.*frames-without-pose \([0-9]*\).*/\1/p' "$d/sol.log" | head -1)
        p="- -"
        if [ "$PEER" = 1 ]; then
            pc=$PCACHE/$c-o$o.eval
            if [ ! -s "$pc" ]; then
                pargs=(--dataset "$data" --stride "$stride" --stride-offset $o --out "$d/peer.tum" "${pdepth[@]}")
                [ $fmt = kitti ] && pargs+=(--out-kitti "$d/peer.kitti")
                if "$PY" tools/peers/opencv_pnp.py "${pargs[@]}" >"$d/peer.json" 2>"$d/peer.log"; then
                    evaluate "$gt" "$d/peer.$fmt" $fmt $align >"$pc"
                else
                    echo "$c offset $o: peer failed (see $d/peer.log)" >&2
                fi
            fi
            [ -s "$pc" ] && p=$(cat "$pc")
        fi
        rows+="$o $s ${lost:--} $p $sf"$'\n'
    done
    "$PY" - "$c" "$rows" <<'EOF'
import math, statistics, sys
case, text = sys.argv[1], sys.argv[2]
rows = [l.split() for l in text.splitlines() if l.strip()]
num = lambda v: float(v) if v not in ("-", "nan") else math.nan
print(f"{'case':<12} {'off':>3} {'ATE cm':>7} {'peer':>7} {'RPE deg':>8} {'peer':>7} {'no pose':>7}")
for o, ate, rpe, lost, pate, prpe, _, _ in rows:
    print(f"{case:<12} {o:>3} {ate:>7} {pate:>7} {rpe:>8} {prpe:>7} {lost:>7}")
def stat(i, f):
    v = [num(r[i]) for r in rows]
    v = [x for x in v if not math.isnan(x)]
    return f(v) if len(v) == len(rows) and v else math.nan
for name, f in (("median", statistics.median), ("max", max)):
    ate, rpe, pate, prpe = (stat(i, f) for i in (1, 2, 4, 5))
    ratio = rpe / prpe if prpe and not math.isnan(prpe) else math.nan
    print(f"{case:<12} {name:>6} ATE {ate:.2f} peer {pate:.2f}  RPE {rpe:.3f} peer {prpe:.3f} (x{ratio:.2f})  offsets {len(rows)}")
for name, f in (("median", statistics.median), ("max", max)):
    ate, rpe, prpe = (stat(i, f) for i in (6, 7, 5))
    ratio = rpe / prpe if prpe and not math.isnan(prpe) else math.nan
    print(f"{case:<12} final {name:>6} ATE {ate:.2f}  RPE {rpe:.3f} (x{ratio:.2f})")
EOF
done
