#!/usr/bin/env python3
"""Peer benchmark: the original .tflite files run by the TFLite runtime (ai-edge-litert, XNNPACK).

Prints one line per model: `PEER <name> threads=<n> median_ms=<m> min_ms=<m> cpu_median_ms=<m> runs=<r>`
(cpu = process CPU time per run, robust to other load on the machine).
"""
import argparse
import os
import statistics
import time

import numpy as np
from ai_edge_litert.interpreter import Interpreter

MODELS = {
    "fastdepth": "fastdepth-nyu-224/fast_depth_224.tflite",
    "pascal": "deeplabv3-mnv2-pascal-513/deeplabv3_mnv2_pascal_quant.tflite",
    "cityscapes": "deeplab-edgetpu-cityscapes-513/deeplab_mobilenet_edgetpu_slim_cityscapes_quant.tflite",
}


def bench(path, threads, runs, warmup):
    it = Interpreter(model_path=path, num_threads=threads)
    it.allocate_tensors()
    inp = it.get_input_details()[0]
    rng = np.random.default_rng(0)
    if np.issubdtype(inp["dtype"], np.integer):
        info = np.iinfo(inp["dtype"])
        x = rng.integers(info.min, info.max, size=inp["shape"], dtype=inp["dtype"])
    else:
        x = rng.random(size=inp["shape"], dtype=np.float32)
    it.set_tensor(inp["index"], x)
    for _ in range(warmup):
        it.invoke()
    times, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        it.invoke()
        cpu.append((time.process_time() - c0) * 1e3)
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), min(times), statistics.median(cpu)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models-dir", default=os.path.join(os.environ.get("SOL_SHARED", "../shared"), "models"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--models", default="fastdepth,pascal,cityscapes")
    a = ap.parse_args()
    for name in a.models.split(","):
        med, mn, cpu = bench(os.path.join(a.models_dir, MODELS[name]), a.threads, a.runs, a.warmup)
        print(f"PEER {name} threads={a.threads} median_ms={med:.2f} min_ms={mn:.2f} cpu_median_ms={cpu:.2f} runs={a.runs}", flush=True)


if __name__ == "__main__":
    main()
