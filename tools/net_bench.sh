#!/usr/bin/env bash
# Side-by-side network speed: sol (candle + custom kernels) vs the TFLite runtime (XNNPACK) on
# the same .tflite models, same thread count, N runs, measured in one command.
# Wall-clock and process-CPU medians and the fastest (min) run are shown: on a loaded machine
# the CPU and min ratios are the meaningful ones. sol's table rows time the network on a
# prepared input, as the peer times invoke() on an input tensor set beforehand; the full
# per-frame calls (with the image resize + normalisation) follow the table.
# Usage (from the repository root): tools/net_bench.sh [threads=1] [runs=20]
set -euo pipefail
THREADS=${1:-1}
RUNS=${2:-20}
SHARED=${SOL_SHARED:-../shared}
export RAYON_NUM_THREADS=$THREADS
# The workspace build, not `-p sol-tools`: building one candle crate alone unifies features
# differently and recompiles candle for minutes.
cargo build --release -q --workspace --bins
BIN=${CARGO_TARGET_DIR:-target}/release/net_bench
field() { sed -n "s/.* $1=\([0-9.]*\).*/\1/p"; }
# Timed like the peer: the network on a prepared input. The full per-frame calls (with the
# image resize + normalisation) are printed after the table.
EXTRA=$(mktemp)
trap 'rm -f "$EXTRA"' EXIT
printf '%-11s %7s %9s %11s %7s %9s %11s %7s %9s %11s %7s\n' model threads sol_ms tflite_ms ratio sol_cpu tflite_cpu ratio sol_min tflite_min ratio
for m in fastdepth pascal cityscapes; do
  S=$("$BIN" --models-dir "$SHARED/models" --threads "$THREADS" --runs "$RUNS" --models "$m")
  P=$(python3 tools/peers/tflite_bench.py --models-dir "$SHARED/models" --threads "$THREADS" --runs "$RUNS" --models "$m" 2>/dev/null)
  N=$(echo "$S" | grep "^SOL $m ")
  sw=$(echo "$N" | field median_ms); pw=$(echo "$P" | field median_ms)
  sc=$(echo "$N" | field cpu_median_ms); pc=$(echo "$P" | field cpu_median_ms)
  sm=$(echo "$N" | field min_ms); pm=$(echo "$P" | field min_ms)
  echo "$S" | grep -v "^SOL $m " >>"$EXTRA" || true
  printf '%-11s %7s %9s %11s %7s %9s %11s %7s %9s %11s %7s\n' "$m" "$THREADS" "$sw" "$pw" \
    "$(python3 -c "print(f'{$sw/$pw:.2f}')")" "$sc" "$pc" "$(python3 -c "print(f'{$sc/$pc:.2f}')")" \
    "$sm" "$pm" "$(python3 -c "print(f'{$sm/$pm:.2f}')")"
done
cat "$EXTRA"
RAYON_NUM_THREADS=2 "$BIN" --models-dir "$SHARED/models" --runs "$RUNS" --models train --train-threads 2 --batch 4
# The same step with candle's own element-wise thread pool off (our kernels keep their 2
# threads): candle's pool spin-waits, which costs CPU and, on a loaded machine, wall time.
echo "# CANDLE_NUM_THREADS=1:"
CANDLE_NUM_THREADS=1 RAYON_NUM_THREADS=2 "$BIN" --models-dir "$SHARED/models" --runs "$RUNS" --models train --train-threads 2 --batch 4
