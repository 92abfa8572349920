#!/usr/bin/env python3
"""Which guard score tracks ground truth: reads `guard_pairs.csv` (adapt_offline --guard-diag)
and, for each score (sparse_rel, loss, photometric), compares a state's relative change
against the frozen network with the relative change of its ground-truth AbsRel on the same
held-out keyframe (whole image). Prints the Spearman rank correlation over (check, pair)
rows, the sign agreement (the score says "better than frozen" exactly when ground truth
does), and the same two over checks (the mean change over a check's pairs, what the guard
decides on). Usage: tools/guard_score_corr.py out/DIR/guard_pairs.csv [more.csv ...]"""
import csv, sys
from collections import defaultdict

SCORES = ["sparse_rel", "loss", "photometric"]


def ranks(xs):
    order = sorted(range(len(xs)), key=lambda i: xs[i])
    r = [0.0] * len(xs)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and xs[order[j + 1]] == xs[order[i]]:
            j += 1
        for k in range(i, j + 1):
            r[order[k]] = (i + j) / 2
        i = j + 1
    return r


def spearman(a, b):
    if len(a) < 3:
        return float("nan")
    ra, rb = ranks(a), ranks(b)
    ma, mb = sum(ra) / len(ra), sum(rb) / len(rb)
    cov = sum((x - ma) * (y - mb) for x, y in zip(ra, rb))
    va = sum((x - ma) ** 2 for x in ra) ** 0.5
    vb = sum((y - mb) ** 2 for y in rb) ** 0.5
    return cov / (va * vb) if va > 0 and vb > 0 else float("nan")


def num(x):
    try:
        v = float(x)
        return v if v == v and abs(v) != float("inf") else None
    except ValueError:
        return None


for path in sys.argv[1:]:
    rows = defaultdict(dict)
    for r in csv.DictReader(open(path)):
        rows[(int(r["step"]), int(r["seq_t"]))][r["state"]] = r
    per_pair = {s: ([], []) for s in SCORES}
    per_check = defaultdict(lambda: {s: ([], []) for s in SCORES})
    for (step, _), st in rows.items():
        f = st.get("frozen")
        if f is None or num(f["gt_abs_rel"]) is None:
            continue
        for name in ["candidate", "accepted"]:
            a = st.get(name)
            if a is None or num(a["gt_abs_rel"]) is None:
                continue
            gt = num(a["gt_abs_rel"]) / num(f["gt_abs_rel"]) - 1
            if name == "accepted" and abs(gt) < 1e-9:
                continue  # the accepted state is the frozen one
            for s in SCORES:
                x, y = num(a[s]), num(f[s])
                if x is None or y is None or y <= 0:
                    continue
                d = x / y - 1
                per_pair[s][0].append(d)
                per_pair[s][1].append(gt)
                per_check[(step, name)][s][0].append(d)
                per_check[(step, name)][s][1].append(gt)
    print(path)
    for s in SCORES:
        d, g = per_pair[s]
        agree = sum((x < 0) == (y < 0) for x, y in zip(d, g)) / max(1, len(d))
        cd = [sum(v[s][0]) / len(v[s][0]) for v in per_check.values() if v[s][0]]
        cg = [sum(v[s][1]) / len(v[s][1]) for v in per_check.values() if v[s][0]]
        cagree = sum((x < 0) == (y < 0) for x, y in zip(cd, cg)) / max(1, len(cd))
        print(f"  {s:<12} pairs {len(d):>4}: spearman {spearman(d, g):+.3f}, sign agreement {agree:.3f} | "
              f"checks {len(cd):>3}: spearman {spearman(cd, cg):+.3f}, sign agreement {cagree:.3f}")
