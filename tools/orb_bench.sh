#!/usr/bin/env bash
# ORB extraction speed, sol vs OpenCV, on the same grey frames, one thread each.
# Usage: tools/orb_bench.sh [FRAMES=100] [ROUNDS=2]   (from the repository root)
# Alternates sol and OpenCV for ROUNDS rounds (3 timed passes each) so both see similar load,
# then prints the median over all timed extractions of each and the ratio sol / OpenCV.
set -euo pipefail
frames=${1:-100}
rounds=${2:-2}
# The workspace build, not `-p sol-tools`: building one candle crate alone unifies features
# differently and recompiles candle for minutes.
cargo build --release -q --workspace --bins
bin=${CARGO_TARGET_DIR:-target}/release/orb_bench
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$bin" --frames "$frames" --passes 1 --dump-gray "$tmp/frames.u8" >/dev/null
for r in $(seq "$rounds"); do
  "$bin" --frames "$frames" --passes 3 >>"$tmp/sol.jsonl"
  python3 tools/peers/opencv_orb.py "$tmp/frames.u8" 3 >>"$tmp/cv.jsonl"
done
python3 - "$tmp/sol.jsonl" "$tmp/cv.jsonl" <<'EOF'
import json, statistics, sys
def load(p):
    rows = [json.loads(l) for l in open(p)]
    return rows, statistics.median(r["median_ms"] for r in rows)
sol, s = load(sys.argv[1])
cv, c = load(sys.argv[2])
for name, rows in (("sol", sol), ("opencv", cv)):
    for r in rows:
        print(f"{name:7s} median {r['median_ms']:.3f} ms  p90 {r['p90_ms']:.3f} ms  features {r['median_features']}  ({r['impl']}, {r['frames']} frames x {r['passes']} passes, {r['width']}x{r['height']})")
print(f"median of rounds: sol {s:.3f} ms, opencv {c:.3f} ms, ratio sol/opencv {s / c:.3f}")
EOF
