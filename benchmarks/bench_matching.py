"""Hierarchical vs flat matching and every IQP solver, side by side in one run.

For TOSCA pose pairs (simplified to 10k vertices, 100 Harris keypoints, as in the paper) each
method matches the same prepared shapes; the table gives the mean normalised geodesic error
(Eq. 14), M and the matching time (preparation excluded), also as a ratio to the in-process
baseline. Run: ``.venv/bin/python benchmarks/bench_matching.py [--pairs cat1:cat0 ...]``.
The issue's goal: the default matching time at 10k vertices and 100 keypoints <= 0.1 s.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
from _common import DATA, baseline_seconds, table

from hiercorr.evaluation import evaluate
from hiercorr.meshfiles import read_mesh
from hiercorr.mapfiles import read_vertex_map
from hiercorr.pipeline import Pipeline

METHODS = {
    "hierarchical + pulp (default)": {},
    "hierarchical + game": {"solver": {"use": "game"}},
    "hierarchical + lap": {"solver": {"use": "lap"}},
    "flat + pulp": {"matching": {"use": "flat"}},
    "flat + game": {"matching": {"use": "flat"}, "solver": {"use": "game"}},
    "flat + lap": {"matching": {"use": "flat"}, "solver": {"use": "lap"}},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pairs", nargs="+", default=["cat1:cat0", "centaur1:centaur0", "dog1:dog0", "horse5:horse0"])
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    args = ap.parse_args()
    base = baseline_seconds()
    print(f"baseline: {base * 1e3:.2f} ms")
    cache = tempfile.mkdtemp(prefix="hiercorr-bench-")
    stats: dict[str, list[tuple[float, int, float]]] = {m: [] for m in args.methods}
    for spec in args.pairs:
        src, tgt = spec.split(":")
        cls = "".join(ch for ch in tgt if not ch.isdigit())
        src_p, tgt_p = DATA / "meshes" / "tosca" / f"{src}.off", DATA / "meshes" / "tosca" / f"{tgt}.off"
        target = read_mesh(tgt_p)
        sym = read_vertex_map(DATA / "maps" / "tosca" / f"{cls}.sym.txt")
        for method in args.methods:
            pipe = Pipeline(METHODS[method], cache_dir=cache)
            a, b = pipe.prepare(src_p), pipe.prepare(tgt_p)
            t0 = time.perf_counter()
            result = pipe.match(a, b)
            secs = time.perf_counter() - t0
            c = result.correspondences
            rep = evaluate(target, c.source, c.target, np.arange(a.original.n_vertices), target_symmetry=sym)
            stats[method].append((rep.mean_error_normalized, len(result), secs))
            print(f"{spec:20s} {method:30s} err {rep.mean_error_normalized:.4f}  M {len(result):3d}  {secs:.3f} s")
    rows = []
    for method, vals in stats.items():
        err, m, secs = (np.mean([v[i] for v in vals]) for i in range(3))
        rows.append([method, float(err), float(m), float(secs), float(secs / base)])
    print()
    print(table(["method", "mean error / sqrt(area)", "M", "matching s", "matching / baseline"], rows))


if __name__ == "__main__":
    main()
