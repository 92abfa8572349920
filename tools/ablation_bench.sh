#!/usr/bin/env bash
# Issue 11's ablation table: the paper's ablations (config/ablation/7scenes-*.toml, learner-paced
# lockstep, each differing from the full method only in its one switch) and the frozen network
# (the full config with --no-adapt), every run with --save-depth, by the same binary. Learner-paced
# lockstep is deterministic (the table does not depend on machine load) and simulates a learner
# as fast as the paper's GPU: it is not what a realtime run gets (tools/realtime_bench.sh).
#
#   tools/ablation_bench.sh [extra sol-run args...]
#   e.g. MAX_FRAMES=300 tools/ablation_bench.sh
#
# Output: per run AbsRel and delta<1.25 over every saved frame (lockstep saves the same frames in
# every run), ATE Sim(3), learning steps, and AbsRel / ATE relative to the frozen network.
# Runs in $OUT (default out/ablation_bench); ROWS selects a subset (e.g. ROWS="full frozen");
# KEEP=1 keeps a row whose run already finished (its report.json exists) instead of re-running it.
set -euo pipefail
OUT=${OUT:-out/ablation_bench}
ROWS=${ROWS:-full no-sdd no-dce no-msc no-mgc sparse-map frozen}
S=${CARGO_TARGET_DIR:-target}/release/sol
mkdir -p "$OUT"
extra=("$@")
[ -n "${MAX_FRAMES:-}" ] && extra+=(--max-frames "$MAX_FRAMES")
for row in $ROWS; do
  d="$OUT/$row"
  [ -n "${KEEP:-}" ] && [ -f "$d/report.json" ] && continue
  rm -rf "$d"
  case $row in
    frozen) args=(config/ablation/7scenes-full.toml --no-adapt) ;;
    *) args=("config/ablation/7scenes-$row.toml") ;;
  esac
  "$S" run "${args[@]}" --save-depth "${extra[@]}" --out "$d" > "$d.log" 2>&1 \
    || { echo "$row: sol run failed, see $d.log"; exit 1; }
done
python3 - "$OUT" "$S" $ROWS <<'PY'
import json, os, subprocess, sys
out, sol, rows = sys.argv[1], sys.argv[2], sys.argv[3:]
def run(*a):
    p = subprocess.run([sol, *a, "--json"], capture_output=True, text=True)
    return json.loads(p.stdout) if p.returncode == 0 else None
res = {}
for row in rows:
    d = os.path.join(out, row)
    rep = json.load(open(os.path.join(d, "report.json")))
    ds = rep["dataset"]
    t = run("eval", "traj", "--gt", os.path.join(ds, "groundtruth.txt"), "--est", os.path.join(d, "trajectory.tum"),
            "--format", "tum", "--align", "sim3")
    e = run("eval", "depth", "--dataset", ds, "--pred", os.path.join(d, "depth"))
    steps = ((rep.get("learning") or {}).get("loss_reports")) or 0
    res[row] = (e["mean"]["abs_rel"] if e else float("nan"), e["mean"]["delta1"] if e else float("nan"),
                e["images"] if e else 0, t["ate_rmse_m"] * 100 if t else float("nan"), steps)
f = res.get("frozen")
print(f"{'run':<11} {'AbsRel':>7} {'d1':>6} {'images':>6} {'ATE cm':>7} {'steps':>5} {'AbsRel/frozen':>13} {'ATE/frozen':>10}")
for row in rows:
    a, d1, n, ate, steps = res[row]
    ra = f"{a / f[0]:.3f}" if f else "-"
    rt = f"{ate / f[3]:.3f}" if f else "-"
    print(f"{row:<11} {a:>7.4f} {d1:>6.3f} {n:>6} {ate:>7.2f} {steps:>5} {ra:>13} {rt:>10}")
PY
