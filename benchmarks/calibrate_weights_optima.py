"""Issue 13: the matcher's Eq. 10 / Eq. 13 weights re-scored now that every IQP is proven optimal.

docs/calibration.md chose ``alpha = beta = gamma = leaf_alpha = leaf_beta = 1`` on incumbents
stopped by a time limit. This re-runs a one-at-a-time grid around those defaults with the
current default matcher (orientation, anchors, consistency step; no dense refinement) on the
protocol's calibration pairs (TOSCA wolf1, wolf2, cat1, cat2 -> their null shape) and checks on
its validation pairs (TOSCA centaur1, centaur2, dog1, horse5), reading prepared shapes from a
``hiercorr bench`` cache. Score: the mean normalised Eq. 14 error of the matcher's own pairs;
every IQP must be proven (the count of unproven ones is printed).

Run: ``.venv/bin/python benchmarks/calibrate_weights_optima.py --cache OUT/cache``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import DATA, table

from hiercorr.bench.manifest import load_manifest, pair_ground_truth
from hiercorr.evaluation import evaluate
from hiercorr.pipeline import Pipeline

CALIBRATION = ["wolf1", "wolf2", "cat1", "cat2"]
VALIDATION = ["centaur1", "centaur2", "dog1", "horse5"]
WEIGHTS = ["alpha", "beta", "gamma", "leaf_alpha", "leaf_beta"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cache", required=True, help="prepared-shape cache of the default pipeline")
    ap.add_argument("--manifest", default=str(DATA / "benchmarks" / "tosca.json"))
    ap.add_argument("--values", nargs="+", type=float, default=[0.3, 3.0])
    args = ap.parse_args()
    pairs = {p.source.name: p for p in load_manifest(args.manifest).pairs}
    base = Pipeline({}, cache_dir=args.cache)
    shapes = {n: (pairs[n], base.prepare(pairs[n].source.mesh), base.prepare(pairs[n].target.mesh))
              for n in CALIBRATION + VALIDATION}
    truths = {}
    for n, (entry, a, b) in shapes.items():
        truths[n] = pair_ground_truth(entry, a.original.n_vertices, b.original.n_vertices)
    grid = [("default", {})] + [(f"{w} = {v:g}", {w: v}) for w in WEIGHTS for v in args.values]
    rows = []
    for label, change in grid:
        pipe = Pipeline({"matching": change}, cache_dir=args.cache)
        matcher, solver = pipe.plugin("matching"), pipe.plugin("solver")
        errs, unproven, secs = {}, 0, 0.0
        for n, (entry, a, b) in shapes.items():
            t0 = time.perf_counter()
            found = matcher.match(a, b, solver)
            secs += time.perf_counter() - t0
            unproven += sum("not solved to optimality" in w for w in found.warnings)
            truth, sym = truths[n]
            rep = evaluate(b.original, a.keypoint_vertices_original[found.pairs.source],
                           b.keypoint_vertices_original[found.pairs.target], truth, symmetric_ground_truth=sym)
            errs[n] = rep.mean_error_normalized
        cal = float(np.mean([errs[n] for n in CALIBRATION]))
        val = float(np.mean([errs[n] for n in VALIDATION]))
        rows.append([label, cal, val, unproven, secs, " ".join(f"{errs[n]:.3f}" for n in CALIBRATION + VALIDATION)])
        print(f"{label:18s} calibration {cal:.4f} validation {val:.4f} unproven {unproven} ({secs:.1f} s)", flush=True)
    print()
    print(table(["weights", "calibration mean", "validation mean", "unproven IQPs", "matching s (8 pairs)",
                 "per pair (" + ", ".join(CALIBRATION + VALIDATION) + ")"], rows))


if __name__ == "__main__":
    main()
