#!/usr/bin/env bash
# Cost of `sol run --trace`: the same lockstep run with tracing off and on, alternating, so
# both see similar load. Per run: CPU time of the whole run (perf stat task-clock over the
# supervisor and every service, the trace merge included; hardware counters such as
# instructions:u are not available on every machine, ours included), the SLAM
# service's CPU time (report.json realtime.cpu_s.slam) and its mean tracking time per frame
# (the tracking_time histogram, wall clock: noisy under load).
# Usage: tools/trace_bench.sh [CONFIG=config/7scenes-rgbd.toml] [FRAMES=300] [PAIRS=2]
# (from the repository root, after `cargo build --release --workspace --bins`)
set -euo pipefail
config=${1:-config/7scenes-rgbd.toml}
frames=${2:-300}
pairs=${3:-2}
sol=${CARGO_TARGET_DIR:-target}/release/sol
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for p in $(seq "$pairs"); do
  for mode in off on; do
    out="$tmp/$mode-$p"
    extra=()
    [ "$mode" = on ] && extra=(--trace "$out.trace.json")
    RUST_LOG=warn perf stat -x, -e task-clock -o "$out.perf" \
      "$sol" run "$config" --mode lockstep --max-frames "$frames" --out "$out" "${extra[@]}" >/dev/null
    echo "$mode $out" >>"$tmp/runs"
  done
done
python3 - "$tmp/runs" <<'PY'
import glob, json, statistics, sys
rows = {"off": [], "on": []}
for line in open(sys.argv[1]):
    mode, out = line.split()
    perf = [l for l in open(out + ".perf") if "task-clock" in l]
    instr = float(perf[0].split(",")[0]) / 1e3
    report = json.load(open(out + "/report.json"))
    cpu = report["realtime"]["cpu_s"]["slam"]
    stats = [json.load(open(p)) for p in glob.glob(out + "/stats/slam-*.json")]
    h = [s["latency"]["tracking_time"] for s in stats]
    n = sum(x["count"] for x in h)
    mean_ms = sum(x["sum_ns"] for x in h) / n / 1e6
    dropped = sum(s["counters"].get("trace_spans_dropped", 0) for s in stats)
    rows[mode].append((instr, cpu, mean_ms))
    print(f"{mode:3s} run CPU {instr:7.2f} s  slam CPU {cpu:6.2f} s  tracking mean {mean_ms:7.3f} ms over {n} frames  spans dropped {dropped}")
med = {k: [statistics.median(r[i] for r in v) for i in range(3)] for k, v in rows.items()}
for i, name in enumerate(["run CPU", "slam CPU", "tracking mean"]):
    a, b = med["off"][i], med["on"][i]
    print(f"median {name}: on/off {b / a:.4f} ({(b - a) / a * 100:+.2f} %)")
PY
