"""Choose the fmap refiner's constants on some classes, check them on others (issue 12).

Matches each pair once with the default pipeline (refine = none), then runs the refiner with
each candidate setting on the same matches, scoring the dense map by Eq. 14 on the seeded
sample of :func:`hiercorr.evaluation.dense_sample` and timing the refinement alone.

    .venv/bin/python benchmarks/calibrate_refiner.py --classes wolf cat --sets tosca tosca5k
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np

from hiercorr import Pipeline
from hiercorr.bench.manifest import load_manifest, pair_ground_truth
from hiercorr.evaluation import evaluate, evaluate_dense
from hiercorr.registry import make_registry

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "benchmarks"


def true_seed(found, a, b, gt):
    """The matches with each source keypoint sent to the target keypoint nearest its true image."""
    from scipy.spatial import cKDTree

    from hiercorr.results import Correspondences, KeypointMatches

    src = found.pairs.source
    truth = gt[a.keypoint_vertices_original[src]]
    ok = truth >= 0
    _, tgt = cKDTree(b.original.vertices[b.keypoint_vertices_original]).query(b.original.vertices[truth[ok]])
    p = found.pairs
    return KeypointMatches(Correspondences(src[ok], np.asarray(tgt), p.level[ok], p.cost[ok]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", nargs="+", default=["tosca", "tosca5k"])
    ap.add_argument("--classes", nargs="+", default=["wolf", "cat"])
    ap.add_argument("--cache", default="/tmp/dense/prep/cache")
    ap.add_argument("--grid", default="{}", help="JSON: parameter -> list of values")
    ap.add_argument("--max-pairs", type=int, default=2, help="pairs per class and set")
    ap.add_argument("--true-seed", action="store_true",
                    help="seed with the ground truth of the matched source keypoints (tests the refiner alone)")
    args = ap.parse_args()
    grid = json.loads(args.grid)
    names = list(grid)
    settings = [dict(zip(names, vals)) for vals in itertools.product(*grid.values())] or [{}]
    pipe = Pipeline({"refine": "none"}, cache_dir=args.cache)
    reg = make_registry()
    rows: dict[int, list] = {i: [] for i in range(len(settings))}
    for set_name in args.sets:
        man = load_manifest(DATA / f"{set_name}.json")
        for cls in args.classes:
            pairs = [p for p in man.pairs if p.source.name.startswith(cls)][: args.max_pairs]
            for pair in pairs:
                a, b = pipe.prepare(str(pair.source.mesh)), pipe.prepare(str(pair.target.mesh))
                found = pipe.plugin("matching").match(a, b, pipe.plugin("solver"))
                gt, sym = pair_ground_truth(pair, a.original.n_vertices, b.original.n_vertices)
                if args.true_seed:
                    found = true_seed(found, a, b, gt)
                src = a.keypoint_vertices_original[found.pairs.source]
                tgt = b.keypoint_vertices_original[found.pairs.target]
                sparse = evaluate(b.original, src, tgt, gt, symmetric_ground_truth=sym).mean_error_normalized
                for i, s in enumerate(settings):
                    ref = reg.create("refiner", "fmap", s)
                    t0 = time.perf_counter()
                    work = ref.refine(a, b, found)
                    secs = time.perf_counter() - t0
                    dense = b.to_original[work[a.from_original]]
                    de = evaluate_dense(b.original, dense, gt, symmetric_ground_truth=sym).mean_error_normalized
                    re = evaluate(b.original, src, dense[src], gt, symmetric_ground_truth=sym).mean_error_normalized
                    rows[i].append((de, re, sparse, secs))
                    print(f"{set_name} {pair.source.name}->{pair.target.name} n={a.mesh.n_vertices} {s}: "
                          f"dense {de:.4f} sparse {sparse:.4f} -> re-read {re:.4f}  refine {secs:.2f} s", flush=True)
    print("\nsetting | mean dense | mean sparse before | after | mean refine s")
    for i, s in enumerate(settings):
        r = np.array(rows[i])
        print(f"{s} | {r[:, 0].mean():.4f} | {r[:, 2].mean():.4f} | {r[:, 1].mean():.4f} | {r[:, 3].mean():.2f}")


if __name__ == "__main__":
    main()
