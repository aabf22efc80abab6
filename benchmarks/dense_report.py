"""Issue 12 tables from the results.jsonl of a `hiercorr bench ... --methods hierarchical pyfm` run:
per data set, hiercorr's sparse pairs before and after refinement, its dense map against pyFM's (same
pairs, same run), and the refinement time as a ratio to pyFM's ZoomOut on the same pair.

    .venv/bin/python benchmarks/dense_report.py OUT/results.jsonl [MORE/results.jsonl ...]
"""

import json
import sys

import numpy as np

rows = [json.loads(l) for f in sys.argv[1:] for l in open(f)]
by = {}
for r in rows:
    by.setdefault((r["manifest"], r["source_name"], r["target_name"]), {})[r["method"]] = r
sets = sorted({k[0] for k in by})
print(
    "| set | pairs | hiercorr sparse before refine | sparse after | hiercorr dense | pyFM dense | hiercorr better than pyFM | refine s | pyFM ZoomOut s | ratio refine / pyFM ZoomOut |"
)
print("|---|---|---|---|---|---|---|---|---|---|")
for s in sets:
    ks = [k for k in by if k[0] == s]
    h = [by[k].get("hierarchical") for k in ks]
    p = [by[k].get("pyfm") for k in ks]
    ok = [(a, b) for a, b in zip(h, p) if a and a.get("status") == "ok"]
    both = [(a, b) for a, b in ok if b and b.get("status") == "ok"]
    def f(xs):
        return np.mean(xs) if len(xs) else float("nan")
    seed = f([a["seed_error_normalised"] for a, _ in ok])
    sp = f([a["error_normalised"] for a, _ in ok])
    de = f([a["dense_error_normalised"] for a, _ in ok])
    pde = f([b["dense_error_normalised"] for _, b in both])
    better = sum(a["dense_error_normalised"] < b["dense_error_normalised"] for a, b in both)
    rt = f([a["refine"] for a, _ in ok])
    pz = f([b["peer_timings"]["zoomout"] for _, b in both])
    ratio = f([a["refine"] / b["peer_timings"]["zoomout"] for a, b in both])
    print(
        f"| {s} | {len(ok)} ({len(both)} with pyFM) | {seed:.4f} | {sp:.4f} | {de:.4f} | {pde:.4f} | {better}/{len(both)} | {rt:.2f} | {pz:.2f} | {ratio:.2f} |"
    )
print()
print("| set | pair | seed | sparse after | dense | pyFM dense | refine s | pyFM total s |")
print("|---|---|---|---|---|---|---|---|")
for k in sorted(by):
    a = by[k].get("hierarchical")
    b = by[k].get("pyfm")
    if not a or a.get("status") != "ok":
        continue
    pd = f"{b['dense_error_normalised']:.4f}" if b and b.get("status") == "ok" else "-"
    pt = f"{sum(b['peer_timings'].values()):.1f}" if b and b.get("status") == "ok" else "-"
    print(
        f"| {k[0]} | {k[1]} -> {k[2]} | {a['seed_error_normalised']:.4f} | {a['error_normalised']:.4f} | {a['dense_error_normalised']:.4f} | {pd} | {a['refine']:.2f} | {pt} |"
    )
