"""The experiment behind the matcher's guidance defaults (docs/calibration.md, "Guidance").

Prepares TOSCA shapes once (heat geodesics, cached), rebuilds their decomposition trees with
several clusterer settings, and matches calibration pairs (wolf1, wolf2, cat1) and validation
pairs (centaur1, dog1, horse5) with several anchor weights and leaf scopes. Internal and small
leaf IQPs are solved exactly (<= 10 rows), larger leaves by linear assignment, so that the grid
runs in minutes. Prints the mean normalised Eq. 14 error on each group and per pair (error/M).

Run: ``.venv/bin/python benchmarks/calibrate_matching.py [--cache DIR]``.
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import replace

import numpy as np
from _common import DATA

from hiercorr import Pipeline
from hiercorr.decomposition import build_tree
from hiercorr.evaluation import evaluate
from hiercorr.mapfiles import read_vertex_map
from hiercorr.matching import MatchWeights, match_flat, match_trees
from hiercorr.registry import make_registry

CALIBRATION = [("wolf1", "wolf0"), ("wolf2", "wolf0"), ("cat1", "cat0")]
VALIDATION = [("centaur1", "centaur0"), ("dog1", "dog0"), ("horse5", "horse0")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cache", default="/tmp/hiercorr-calibration-cache")
    args = ap.parse_args()
    reg = make_registry()
    exact = reg.create("iqp_solver", "exact", {"time_limit": 0.5})
    lap = reg.create("iqp_solver", "lap")

    def solve(p):
        return exact.solve(p) if p.shape[0] <= 10 else lap.solve(p)

    pipe = Pipeline({"geodesics": "heat"}, cache_dir=args.cache)
    pairs = CALIBRATION + VALIDATION
    shapes = {n: pipe.prepare(DATA / "meshes" / "tosca" / f"{n}.off") for p in pairs for n in p}
    classes = {"".join(c for c in t if not c.isdigit()) for _, t in pairs}
    syms = {c: read_vertex_map(DATA / "maps" / "tosca" / f"{c}.sym.txt") for c in classes}

    def score(km, s, t):
        a, b = shapes[s], shapes[t]
        src, tgt = a.keypoint_vertices_original[km.pairs.source], b.keypoint_vertices_original[km.pairs.target]
        sym = syms["".join(c for c in t if not c.isdigit())]
        rep = evaluate(b.original, src, tgt, np.arange(a.original.n_vertices), target_symmetry=sym, method="heat")
        return rep.mean_error_normalized, len(src)

    def report(label, results):
        cal = np.mean([e for e, _ in results[:len(CALIBRATION)]])
        val = np.mean([e for e, _ in results[len(CALIBRATION):]])
        print(f"{label:70s} calibration {cal:.3f}  validation {val:.3f}  ",
              " ".join(f"{e:.3f}/{m}" for e, m in results), flush=True)

    base = MatchWeights(alpha=1, beta=1, gamma=1, leaf_alpha=1, leaf_beta=1, n_candidates=8)
    report("flat (one Eq. 13 IQP over all keypoints)", [
        score(match_flat(shapes[s].geodesics, shapes[t].geodesics, shapes[s].point_descriptors.values,
                         shapes[t].point_descriptors.values, solve, base), s, t) for s, t in pairs])
    for clus in [{"min_cluster_size": 10}, {"min_cluster_size": 5}, {"min_cluster_size": 10, "assign_leftovers": True}]:
        c = reg.create("clusterer", "adaptive_medoid", clus)
        trees = {n: build_tree(sh.mesh, sh.keypoints.indices, sh.geodesics, sh.region_descriptors.values, c)
                 for n, sh in shapes.items()}
        for aw, scope in itertools.product([0.0, 1.0, 3.0, 10.0], [0, 1]):
            w = replace(base, anchor_weight=aw, leaf_scope=scope)
            results = []
            for s, t in pairs:
                a, b = shapes[s], shapes[t]
                km = match_trees(trees[s], trees[t], a.geodesics, b.geodesics, a.point_descriptors.values,
                                 b.point_descriptors.values, a.region_descriptors.values,
                                 b.region_descriptors.values, solve, w)
                results.append(score(km, s, t))
            report(f"{json.dumps(clus)} anchor_weight {aw} leaf_scope {scope}", results)


if __name__ == "__main__":
    main()
