#!/usr/bin/env bash
# Stress benchmark of issue 10 (not a test): sol beside the OpenCV frame-to-frame PnP peer
# (tools/peers/opencv_pnp.py) on the same frames, in the same command.
#
#   tools/stress_bench.sh [CASE|GROUP ...]      (default: all cases)
#
# Cases (lockstep, `sol run ... --mode lockstep`, then `sol eval traj`):
#   rgbd-s{1,3,6,10,15} rgbd-drop5 rgbd-x0.6        config/7scenes-rgbd.toml (dataset depth), SE(3)
#   pseudo-s{1,3,6,10,15} pseudo-drop5 pseudo-x0.6  config/7scenes.toml --no-adapt, Sim(3)
#   kitti-s{1,2,3}                                  config/kitti07.toml --no-adapt, Sim(3)
# Groups: rgbd, pseudo, kitti, all. sN = `--stride N`; drop5 = stride 1 with `--drop-fraction
# 0.05` (seed run.drop_seed = 0); x0.6 = a 0.6× copy of 7-Scenes made by tools/scale_dataset.py
# (intrinsics scaled; cached in $STRESS_TMP). The pseudo RGB-D peer uses the depth sol predicted
# in the same case (`--save-depth`); the RGB-D peer the dataset depth.
#
# Environment: STRESS_CASES (instead of arguments), STRESS_MAX_FRAMES (published frames per
# run, quick runs), STRESS_KEEP=1 (keep cases already evaluated in STRESS_OUT instead of running
# them again), STRESS_TABLE_ONLY=1 (only print the table of earlier results), STRESS_OUT (default out/stress), STRESS_TMP (default ${TMPDIR:-/tmp}/sol-stress),
# SOL_SHARED (default ../shared), SOL (default target/release/sol), PYTHON (default python3).
# Columns: ATE (cm), RPE rotation RMSE (deg per published frame), losses / relocalisations /
# frames without pose / map breaks, tracking time (`tracking.time_ms`, the tracker's own time)
# and the lockstep wait for local mapping after each frame (`tracking.lockstep_mapping_wait_ms`
# p99, not part of the tracking time) from report.json (`-` where the report has no such
# field), restarts of any service. Needs `pip install opencv-python-headless`.
set -euo pipefail
cd "$(dirname "$0")/.."
SOL=${SOL:-target/release/sol}
PY=${PYTHON:-python3}
SHARED=${SOL_SHARED:-../shared}
OUT=${STRESS_OUT:-out/stress}
TMP=${STRESS_TMP:-${TMPDIR:-/tmp}/sol-stress}
MAXF=${STRESS_MAX_FRAMES:-0}
SCENES=$SHARED/data/7scenes-redkitchen
KITTI=$SHARED/data/kitti-odometry-07

ALL="rgbd-s1 rgbd-s3 rgbd-s6 rgbd-s10 rgbd-s15 rgbd-drop5 rgbd-x0.6 \
pseudo-s1 pseudo-s3 pseudo-s6 pseudo-s10 pseudo-s15 pseudo-drop5 pseudo-x0.6 kitti-s1 kitti-s2 kitti-s3"
sel="${*:-${STRESS_CASES:-all}}"
cases=""
for w in ${sel//,/ }; do
    case $w in
        all) cases="$cases $ALL" ;;
        rgbd | pseudo | kitti) cases="$cases $(tr ' ' '\n' <<<"$ALL" | grep "^$w-" | tr '\n' ' ')" ;;
        *) grep -qw -- "$w" <<<"$ALL" || { echo "unknown case $w (known: $ALL)" >&2; exit 2; }
           cases="$cases $w" ;;
    esac
done
[ -x "$SOL" ] || { echo "$SOL missing: cargo build --release --workspace --bins" >&2; exit 2; }
mkdir -p "$OUT"
echo "load at start: $(uptime)"

run_case() { # id
    local id=$1 kind=${1%%-*} var=${1#*-} dir=$OUT/$1 stride=1 drop=0 data cfg align fmt gt est
    local -a extra=()
    case $var in
        s*) stride=${var#s} ;;
        drop5) drop=0.05 ;;
        x0.6) "$PY" tools/scale_dataset.py "$SCENES" "$TMP/7scenes-x0.6" 0.6 ;;
    esac
    case $kind in
        rgbd) cfg=config/7scenes-rgbd.toml align=se3 fmt=tum data=$SCENES ;;
        pseudo) cfg=config/7scenes.toml align=sim3 fmt=tum data=$SCENES extra=(--no-adapt --save-depth) ;;
        kitti) cfg=config/kitti07.toml align=sim3 fmt=kitti data=$KITTI extra=(--no-adapt --save-depth) ;;
    esac
    [ "$var" = x0.6 ] && { data=$TMP/7scenes-x0.6; extra+=(--dataset "$(cd "$data" && pwd)"); }
    rm -rf "$dir" && mkdir -p "$dir"
    "$SOL" run "$cfg" --mode lockstep --out "$dir/sol" --stride "$stride" --drop-fraction "$drop" \
        --max-frames "$MAXF" "${extra[@]}" >"$dir/sol.log" 2>&1 || echo "$id: sol run failed (see $dir/sol.log)" >&2
    local -a peer=(--dataset "$data" --stride "$stride" --drop-fraction "$drop" --max-frames "$MAXF" --out "$dir/peer.tum")
    [ "$kind" = rgbd ] || peer+=(--depth-dir "$dir/sol/depth")
    if [ $fmt = kitti ]; then
        gt=$KITTI/poses/07.txt est=$dir/sol/trajectory.kitti peer+=(--out-kitti "$dir/peer.kitti")
    else
        gt=$data/groundtruth.txt est=$dir/sol/trajectory.tum
    fi
    "$PY" tools/peers/opencv_pnp.py "${peer[@]}" >"$dir/peer.json" 2>"$dir/peer.log" || echo "$id: peer failed" >&2
    "$SOL" eval traj --gt "$gt" --est "$est" --format $fmt --align $align --json >"$dir/sol_eval.json" 2>>"$dir/sol.log" || true
    "$SOL" eval traj --gt "$gt" --est "$dir/peer.$fmt" --format $fmt --align $align --json >"$dir/peer_eval.json" 2>>"$dir/peer.log" || true
    echo "$id done ($(date -u +%H:%M:%S))" >&2
}

for c in $cases; do
    [ "${STRESS_TABLE_ONLY:-0}" = 1 ] && continue
    [ "${STRESS_KEEP:-0}" = 1 ] && [ -s "$OUT/$c/sol_eval.json" ] && [ -s "$OUT/$c/peer_eval.json" ] && continue
    run_case "$c"
done

"$PY" - "$OUT" $cases <<'EOF'
import json, sys
out, cases = sys.argv[1], sys.argv[2:]
def load(p):
    try:
        return json.load(open(p))
    except (OSError, ValueError):
        return {}
def get(d, *paths):
    """First present value of the dotted paths, else None."""
    for p in paths:
        v = d
        for k in p.split("."):
            v = v.get(k) if isinstance(v, dict) else None
        if v is not None:
            return v
    return None
f = lambda v, fmt: "-" if v is None else fmt.format(v)
def pick(*vals):
    """The first value that is present (0 counts: `or` would skip it)."""
    return next((v for v in vals if v is not None), None)


rows = [("case", "frames", "ATE cm", "peer", "RPE deg", "peer", "losses", "reloc", "no pose", "peer",
         "breaks", "restarts", "trk ms p50/p99", "map wait p99", "peer ms p50/p99")]
for c in cases:
    r, se, pe, pj = (load(f"{out}/{c}/{n}") for n in ("sol/report.json", "sol_eval.json", "peer_eval.json", "peer.json"))
    slam = get(r, "services.slam.counters") or {}
    restarts = sum(s.get("restarts", 0) for s in (r.get("services") or {}).values()) if r else None
    # report.json's tracking.time_ms: the SLAM's per-frame tracker time (ms percentiles),
    # without the lockstep wait for local mapping (its own field).
    p50 = get(r, "tracking.time_ms.p50")
    p99 = get(r, "tracking.time_ms.p99")
    wait99 = get(r, "tracking.lockstep_mapping_wait_ms.p99")
    rows.append((c, f(get(r, "frames.published"), "{}"),
                 f(se.get("ate_rmse_m") and se["ate_rmse_m"] * 100, "{:.2f}"), f(pe.get("ate_rmse_m") and pe["ate_rmse_m"] * 100, "{:.2f}"),
                 f(se.get("rpe_rot_rmse_deg"), "{:.3f}"), f(pe.get("rpe_rot_rmse_deg"), "{:.3f}"),
                 f(pick(get(r, "tracking.losses"), slam.get("losses")), "{}"),
                 f(pick(get(r, "tracking.relocalisations"), slam.get("relocalisations")), "{}"),
                 # The SLAM counts these only when they happen: absent with a report = 0.
                 f(pick(get(r, "tracking.frames_without_pose"), slam.get("frames_without_pose", 0 if slam else None)), "{}"),
                 f(pj.get("frames_without_pose"), "{}"),
                 f(slam.get("trajectory_breaks", 0 if slam else None), "{}"), f(restarts, "{}"),
                 "-" if p50 is None else f"{p50:.1f}/{p99:.1f}",
                 f(wait99, "{:.1f}"),
                 "-" if not pj else f"{pj['track_ms_median']:.1f}/{pj['track_ms_p99']:.1f}"))
w = [max(len(str(r[i])) for r in rows) for i in range(len(rows[0]))]
for r in rows:
    print("  ".join(str(v).rjust(w[i]) if i else str(v).ljust(w[i]) for i, v in enumerate(r)))
EOF
echo "load at end: $(uptime)"
