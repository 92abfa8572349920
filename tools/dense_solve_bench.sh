#!/usr/bin/env bash
# Dense solves of sol's SLAM (local BA's reduced camera system, 6x6 pose systems, Umeyama's 3x3
# SVD) with nalgebra, which sol uses, beside faer. The bench is a stand-alone crate outside the
# workspace (tools/dense_solve_bench), so faer is compiled only here.
# Usage: tools/dense_solve_bench.sh
set -euo pipefail
cd "$(dirname "$0")/dense_solve_bench"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$(cd ../.. && pwd)/target/dense-solve-bench}"
cargo run --release --quiet
