#!/usr/bin/env bash
# Side-by-side network speed: sol (candle + custom kernels) vs the TFLite runtime (XNNPACK) on
# the same .tflite models, same thread count, median of N runs, measured in one command.
# Usage: tools/net_bench.sh [threads=1] [runs=20]   (run from the repository root)
set -euo pipefail
THREADS=${1:-1}
RUNS=${2:-20}
SHARED=${SOL_SHARED:-../shared}
export RAYON_NUM_THREADS=$THREADS
cargo build --release -q -p sol-tools --bin net_bench
BIN=${CARGO_TARGET_DIR:-target}/release/net_bench
declare -A SOL PEER
for m in fastdepth pascal cityscapes; do
  SOL[$m]=$("$BIN" --models-dir "$SHARED/models" --threads "$THREADS" --runs "$RUNS" --models "$m" | sed -n 's/.*median_ms=\([0-9.]*\).*/\1/p')
  PEER[$m]=$(python3 tools/peers/tflite_bench.py --models-dir "$SHARED/models" --threads "$THREADS" --runs "$RUNS" --models "$m" | sed -n 's/.*median_ms=\([0-9.]*\).*/\1/p')
done
printf '%-12s %8s %12s %12s %8s\n' model threads sol_ms tflite_ms ratio
for m in fastdepth pascal cityscapes; do
  printf '%-12s %8s %12s %12s %8s\n' "$m" "$THREADS" "${SOL[$m]}" "${PEER[$m]}" "$(python3 -c "print(f'{${SOL[$m]}/${PEER[$m]}:.2f}')")"
done
RAYON_NUM_THREADS=2 "$BIN" --models-dir "$SHARED/models" --runs "$RUNS" --models train --train-threads 2 --batch 4
