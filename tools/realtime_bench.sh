#!/usr/bin/env bash
# Issue 12's realtime floors in one command, each figure beside its peer measured in the same
# command: the README main job (CONFIG, default config/7scenes.toml, realtime) and the same run
# with `--no-adapt`, ROUNDS rounds alternating (default 2), then one run at `--stride 3`, then
# one `--save-depth` pair whose AbsRel is compared on the frames both runs saved
# (`sol eval depth --baseline`; a learning run's depth service saves fewer frames).
# Realtime figures depend on what else the machine runs: the load average is printed before and
# after; run it with nothing else busy (a niced background job still starves the learner,
# which runs at SCHED_IDLE).
#
#   tools/realtime_bench.sh [extra sol-run args...]
#   e.g. ROUNDS=3 tools/realtime_bench.sh
#        CONFIG=config/kitti07.toml tools/realtime_bench.sh   (KITTI-07, 10 Hz; its ATE from
#        poses/07.txt; the --save-depth pair then reports that there is no depth ground truth)
#
# Output: one row per run (poses, deadline misses, learning steps, CPU per step, tracking and
# glass-to-pose p99, cores used, ATE Sim(3)), then the ratios the floors name. Runs in $OUT
# (default out/realtime_bench).
set -euo pipefail
CONFIG=${CONFIG:-config/7scenes.toml}
ROUNDS=${ROUNDS:-2}
OUT=${OUT:-out/realtime_bench}
S=${CARGO_TARGET_DIR:-target}/release/sol
mkdir -p "$OUT"
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
run() {
  local name=$1
  shift
  rm -rf "${OUT:?}/$name"
  "$S" run "$CONFIG" "$@" --out "$OUT/$name" > "$OUT/$name.log" 2>&1 \
    || { echo "$name: sol run failed, see $OUT/$name.log"; exit 1; }
}
for ((r = 1; r <= ROUNDS; r++)); do
  run "adapt-$r" "$@"
  run "noadapt-$r" --no-adapt "$@"
done
run stride3 --stride 3 "$@"
run sd-adapt --save-depth "$@"
run sd-noadapt --save-depth --no-adapt "$@"
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$OUT" "$S" "$ROUNDS" <<'PY'
import json, os, subprocess, sys
out, sol, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
def ate(d, ds):
    # TUM layout (groundtruth.txt) or KITTI odometry (poses/NN.txt beside sequences/NN).
    gt, est, fmt = os.path.join(ds, "groundtruth.txt"), os.path.join(d, "trajectory.tum"), "tum"
    poses = os.path.join(ds, "poses")
    if not os.path.exists(gt) and os.path.isdir(poses) and len(os.listdir(poses)) == 1:
        gt = os.path.join(poses, os.listdir(poses)[0])
        est, fmt = os.path.join(d, "trajectory.kitti"), "kitti"
    if not os.path.exists(gt):
        return float("nan")
    p = subprocess.run([sol, "eval", "traj", "--gt", gt, "--est", est,
                        "--format", fmt, "--align", "sim3", "--json"], capture_output=True, text=True)
    return json.loads(p.stdout)["ate_rmse_m"] * 100 if p.returncode == 0 else float("nan")
rows = {}
print(f"{'run':<11} {'poses':>11} {'misses':>7} {'steps':>5} {'cpu/step':>8} {'trk p99':>7} {'g2p p99':>7} {'cores':>5} {'ATE cm':>7}")
names = [f"{k}-{r}" for r in range(1, rounds + 1) for k in ("adapt", "noadapt")] + ["stride3", "sd-adapt", "sd-noadapt"]
for n in names:
    d = os.path.join(out, n)
    r = json.load(open(os.path.join(d, "report.json")))
    rt = r["realtime"]
    lr = rt.get("learning") or {}
    row = dict(poses=rt["poses"], pub=rt["frames_published"], misses=rt["deadline"]["misses"],
               steps=lr.get("steps", 0), cps=lr.get("cpu_ms_per_step") or float("nan"),
               trk=r["tracking"]["time_ms"]["p99"], g2p=rt["glass_to_pose_ms"]["p99"],
               cores=rt["cpu_cores_used"], ate=ate(d, r["dataset"]))
    rows[n] = row
    print(f"{n:<11} {row['poses']:>5}/{row['pub']:<5} {row['misses']:>7} {row['steps']:>5} {row['cps']:>8.0f} "
          f"{row['trk']:>7.1f} {row['g2p']:>7.1f} {row['cores']:>5.2f} {row['ate']:>7.2f}")
def mean(k, key):
    v = [rows[f"{k}-{r}"][key] for r in range(1, rounds + 1)]
    return sum(v) / len(v)
print(f"tracking p99 learning / --no-adapt (mean of {rounds}): {mean('adapt', 'trk') / mean('noadapt', 'trk'):.3f}x")
print(f"ATE learning / --no-adapt (mean of {rounds}): {mean('adapt', 'ate') / mean('noadapt', 'ate'):.3f}x")
print(f"learning steps per run: {', '.join(str(rows[f'adapt-{r}']['steps']) for r in range(1, rounds + 1))}")
ds = json.load(open(os.path.join(out, "sd-adapt", "report.json")))["dataset"]
p = subprocess.run([sol, "eval", "depth", "--dataset", ds, "--pred", os.path.join(out, "sd-adapt", "depth"),
                    "--baseline", os.path.join(out, "sd-noadapt", "depth")], capture_output=True, text=True)
print("--save-depth pair, AbsRel on the frames both saved:")
print(p.stdout.strip() or (p.stderr.strip().splitlines() or ["(no output)"])[0])
PY
