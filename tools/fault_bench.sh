#!/usr/bin/env bash
# Issue 13's fault floor in one command: a realtime run (CONFIG, default config/7scenes.toml)
# with the issue's fault schedule beside the same run without faults, ROUNDS rounds alternating
# (default 1). Prints each fault (detection and restart after injection, frames without pose over
# its seam, trajectory jump), the whole-run ATE Sim(3) of both and their ratio, and what was left
# behind after each run (processes of the run, iceoryx2 files in /dev/shm and /tmp/iceoryx2).
# Realtime: run it with nothing else busy; the load average is printed before and after.
#
#   tools/fault_bench.sh [extra sol-run args...]
#   FAULTS="kill:depth@8s, ..." ROUNDS=2 tools/fault_bench.sh
set -euo pipefail
CONFIG=${CONFIG:-config/7scenes.toml}
ROUNDS=${ROUNDS:-1}
OUT=${OUT:-out/fault_bench}
FAULTS=${FAULTS:-kill:depth@8s, stall:slam@12s+800ms, kill:slam@16s, kill:camera@20s, stall:depth@24s+2s}
S=${CARGO_TARGET_DIR:-target}/release/sol
mkdir -p "$OUT"
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "schedule: $FAULTS"
leftovers() {
  local id
  id=$(python3 -c "import json,sys;print(json.load(open(sys.argv[1]))['run_id'])" "$1/report.json")
  local procs shm
  procs=$(pgrep -f -- "$id" | wc -l || true)
  shm=$( (ls /dev/shm /tmp/iceoryx2 2>/dev/null || true) | grep -c -- "$id" || true)
  echo "$procs $shm" > "$1.leftovers"
}
for ((r = 1; r <= ROUNDS; r++)); do
  for row in faults clean; do
    d="$OUT/$row-$r"
    rm -rf "$d"
    extra=()
    [ "$row" = faults ] && extra=(--faults "$FAULTS")
    "$S" run "$CONFIG" "${extra[@]}" "$@" --out "$d" > "$d.log" 2>&1 \
      || { echo "$row-$r: sol run failed (exit $?), see $d.log"; exit 1; }
    leftovers "$d"
  done
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$OUT" "$S" "$ROUNDS" <<'PY'
import json, os, subprocess, sys
out, sol, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
def ate(d, ds):
    p = subprocess.run([sol, "eval", "traj", "--gt", os.path.join(ds, "groundtruth.txt"), "--est",
                        os.path.join(d, "trajectory.tum"), "--format", "tum", "--align", "sim3", "--json"],
                       capture_output=True, text=True)
    return json.loads(p.stdout)["ate_rmse_m"] * 100 if p.returncode == 0 else float("nan")
for r in range(1, rounds + 1):
    res = {}
    for row in ("faults", "clean"):
        d = os.path.join(out, f"{row}-{r}")
        rep = json.load(open(os.path.join(d, "report.json")))
        procs, shm = open(d + ".leftovers").read().split()
        res[row] = (rep, ate(d, rep["dataset"]), procs, shm)
    rep = res["faults"][0]
    print(f"round {r}: faults run ended {rep['exit'].get('reason')}, poses {rep['realtime']['poses']}/{rep['realtime']['frames_published']}")
    print(f"  {'fault':<24} {'detected ms':>11} {'restarted ms':>12} {'no-pose fr':>10} {'jump':>7}  outcome")
    for f in rep.get("faults", []):
        jump = f.get("trajectory_jump")
        print(f"  {f['fault']:<24} {str(f.get('detected_after_ms')):>11} {str(f.get('restarted_after_ms')):>12} "
              f"{str(f.get('frames_without_pose')):>10} {(f'{jump:.3f}' if isinstance(jump, (int, float)) else '-'):>7}  {f.get('outcome', f.get('not_injected'))}")
    fa, cl = res["faults"][1], res["clean"][1]
    print(f"  ATE Sim(3) cm: faults {fa:.2f}, clean {cl:.2f}, ratio {fa / cl:.3f}")
    for row in ("faults", "clean"):
        print(f"  left behind after the {row} run: {res[row][2]} processes, {res[row][3]} shared-memory files")
PY
