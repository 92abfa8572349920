#!/usr/bin/env bash
# Poisoned supervision (issue 11, item 5): the offline closed loop (GT poses, epipolar matches)
# on 7-Scenes with the relative pose of POISON_COUNT consecutive keyframe events rotated by
# POISON_DEG degrees, with and without the regression guard. Each run also runs the frozen
# network on every frame (--baseline); the report's `poison` section gives the online AbsRel
# relative to the frozen network's over the frames of the corrupted window
# (`during_abs_rel_change`) and from its first frame to the end (`from_start_abs_rel_change`).
# The floor: with the guard both stay within +2 %; without it AbsRel degrades.
# The supervision gate runs in both rows (its pose-consistency check, `adapt.gate.max_epipolar_px`,
# refuses a pair whose pose does not explain its matches); `gate` in the summary counts the pairs
# it refused and how many of them were corrupted. Extra arguments go to adapt_offline, e.g.
# `--no-gate` (the loop before the check) or `--config FILE`.
# Usage (from the repository root):
#   tools/poison_bench.sh [frames=600] [poison_from=40] [poison_count=20] [poison_deg=5] [extra adapt_offline args...]
set -euo pipefail
FRAMES=${1:-600}
FROM=${2:-40}
COUNT=${3:-20}
DEG=${4:-5}
shift $(( $# < 4 ? $# : 4 ))
SHARED=${SOL_SHARED:-../shared}
OUT=${OUT:-out/poison_bench}
# The workspace build (a `-p sol-tools` build unifies features differently and rebuilds candle).
cargo build --release -q --workspace --bins
BIN=${CARGO_TARGET_DIR:-target}/release/adapt_offline
summary() {
  python3 - "$1" "$2" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
p, g, gate = r["poison"], r.get("guard"), r.get("gate")
f = lambda x: "n/a" if x is None else f"{100 * x:+.2f} %"
print(f"{sys.argv[2]:<9} steps {r['steps']:>4}  corrupted events {p['corrupted_events']} "
      f"(frames {p['first_frame']}-{p['last_frame']})  AbsRel vs frozen: during {f(p['during_abs_rel_change'])}, "
      f"from start to end {f(p['from_start_abs_rel_change'])}  "
      f"(online {p['from_start_online']['mean']['abs_rel']:.4f} / frozen {p['from_start_baseline']['mean']['abs_rel']:.4f})"
      + (f"  guard {g}" if g else "")
      + (f"  gate: used {gate['used']}, gated {gate['gated']} (of them corrupted {gate['gated_poisoned']}; "
         f"inconsistent_pose {gate['gated_by_reason']['inconsistent_pose']})" if gate else ""))
PY
}
for variant in guard no-guard; do
  flag=()
  [[ $variant == no-guard ]] && flag=(--no-guard)
  dir="$OUT/$variant"
  mkdir -p "$dir"
  "$BIN" --dataset "$SHARED/data/7scenes-redkitchen" --model "$SHARED/models/fastdepth-nyu-224" \
    --frames "$FRAMES" --baseline --poison-from "$FROM" --poison-count "$COUNT" --poison-deg "$DEG" \
    --out "$dir" "${flag[@]}" "$@" >"$dir/report.json" 2>"$dir/log.txt"
  summary "$dir/report.json" "$variant"
done
