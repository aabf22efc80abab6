"""Which of its candidates each row of a leaf IQP takes, and how often that pair is right
(docs/calibration.md, "Tenth session": why ``n_candidates`` stays at 4).

For every pair of the manifests, the default matcher (sparse, its consistency step as usual)
is run and every leaf IQP's optimum recorded: for each row, the rank of its column among the
row's columns by linear cost (0: the cheapest), and the true error of the pair it makes (Eq. 14
per pair, the symmetric flip as ``hiercorr bench`` allows it). Printed: per rank, how many rows
took it, their mean error and the shares within 0.05 and beyond 0.25 (units of sqrt(area)).

Run: ``.venv/bin/python benchmarks/leaf_candidates.py --cache T/cache ../shared/data/benchmarks/tosca.json
[--n-candidates 4]`` (the cache of a ``hiercorr bench`` run of the same manifests).
"""

from __future__ import annotations

import argparse

import numpy as np

import hiercorr.matching as matching
from hiercorr import Pipeline
from hiercorr.bench.manifest import load_manifest, pair_ground_truth
from hiercorr.evaluation import evaluate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("manifests", nargs="+")
    ap.add_argument("--cache", required=True)
    ap.add_argument("--n-candidates", type=int, default=4)
    args = ap.parse_args()
    pipe = Pipeline({"refine": "none", "matching": {"n_candidates": args.n_candidates}}, cache_dir=args.cache)
    matcher, solver = pipe.plugin("matching"), pipe.plugin("solver")
    ranks: list[list[int]] = []  # of the leaf IQPs of the current pair, in solve order
    solve, leaf_pairs = matching._SolveLog.__call__, matching._leaf_pairs

    def logged(self, problem, what):  # the solver's answer, and each row's rank in it
        x = solve(self, problem, what)
        if what.startswith("leaves"):
            cost = np.asarray(problem.linear)
            ranks.append([int((cost[i] < cost[i, j]).sum()) for i, j in enumerate(x)])
        return x

    found: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def leaves(*a, **kw):  # a leaf's pairs come out in its problem's row order
        out = leaf_pairs(*a, **kw)
        found.append((out[0], out[1], np.array(ranks[-1])))
        return out

    matching._SolveLog.__call__, matching._leaf_pairs = logged, leaves
    all_ranks, all_errors = [], []
    try:
        for path in args.manifests:
            for pair in load_manifest(path).pairs:
                a, b = pipe.prepare(str(pair.source.mesh)), pipe.prepare(str(pair.target.mesh))
                found.clear()
                matcher.match(a, b, solver)
                src = np.concatenate([f[0] for f in found])
                tgt = np.concatenate([f[1] for f in found])
                truth, sym = pair_ground_truth(pair, a.original.n_vertices, b.original.n_vertices)
                rep = evaluate(b.original, a.keypoint_vertices_original[src], b.keypoint_vertices_original[tgt],
                               truth, symmetric_ground_truth=sym)
                all_ranks.append(np.concatenate([f[2] for f in found]))
                all_errors.append(np.asarray(rep.errors_normalized, dtype=float))
    finally:
        matching._SolveLog.__call__, matching._leaf_pairs = solve, leaf_pairs
    r, e = np.concatenate(all_ranks), np.concatenate(all_errors)
    ok = np.isfinite(e)
    print("| rank of the row's column | rows | mean error | share < 0.05 | share > 0.25 |\n|---|---|---|---|---|")
    for k in range(6):
        sel = ok & ((r == k) if k < 5 else (r >= 5))
        if sel.any():
            print(f"| {k if k < 5 else '>= 5'} | {int(sel.sum())} | {e[sel].mean():.3f} | {(e[sel] < 0.05).mean():.2f} | "
                  f"{(e[sel] > 0.25).mean():.2f} |")


if __name__ == "__main__":
    main()
