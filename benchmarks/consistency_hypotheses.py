"""Issue 11, ninth part: the consistency step's answers, grown and scored, and the one each rule keeps.

For every pair of the manifests: the matcher's own pairs (its consistency step off), the spectral
seed set, and the runner-up seed set (the same search without the first set's pairs), each grown
by the step (:func:`hiercorr.consistency._grow`), and each answer's true sparse error (Eq. 14,
the symmetric flip allowed, as ``hiercorr bench`` scores a pair). Then the mean error of the
answer each rule keeps, over the first two answers (what the step grows) and over all three:
``size`` and ``margin`` (the step's ``hypothesis_choice`` values), ``msac`` (the same margins on
each answer's own consensus, two more consensus passes) and ``oracle`` (the best answer there is).
``size`` over two answers is the default matcher's sparse output: its column is a check.

Run: ``.venv/bin/python benchmarks/consistency_hypotheses.py MANIFEST.json [...] --cache DIR
[--solver lap] [--stride 3]`` (the cache of a ``hiercorr bench`` run of the same manifests).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from hiercorr import Pipeline
from hiercorr import consistency as cons
from hiercorr.bench.manifest import load_manifest, pair_ground_truth
from hiercorr.evaluation import evaluate
from hiercorr.matching import descriptor_scale
from hiercorr.prepared import PreparedShape

Answer = tuple[cons.Grown, float]  # a grown answer and its true mean error


def _answers(pipe: Pipeline, a: PreparedShape, b: PreparedShape, truth: NDArray[np.int64], sym: NDArray[np.int64] | None) -> list[Answer | None]:
    """The tree's, the seeds' and the runner-up seeds' answers of one pair, grown, with their errors."""
    kp = pipe.plugin("matching").match(a, b, pipe.plugin("solver")).pairs
    s, t = np.asarray(kp.source, dtype=np.int64), np.asarray(kp.target, dtype=np.int64)
    params, tab = cons.ConsistencyParams(), (a.triples, b.triples)
    frames_s, frames_t = (a.directions, a.normals), (b.directions, b.normals)
    ds, dt = a.point_descriptors.values, b.point_descriptors.values
    dd = cons._descriptor_distances(ds, dt, descriptor_scale(ds, dt))
    cs, ct, prior = cons._candidates(dd, s, t, params.n_descriptor)
    seeds = cons.consistent_seeds(a.geodesics, b.geodesics, frames_s, frames_t, cs, ct, prior,
                                  params.max_geodesic, params.max_orientation, triples=tab)
    taken = set(zip(seeds[0].tolist(), seeds[1].tolist()))
    rest = np.array([(i, j) not in taken for i, j in zip(cs.tolist(), ct.tolist())], dtype=bool)
    runner_up = cons.consistent_seeds(a.geodesics, b.geodesics, frames_s, frames_t, cs[rest], ct[rest], prior[rest],
                                      params.max_geodesic, params.max_orientation, triples=tab)
    out: list[Answer | None] = []
    for seed_s, seed_t in ((s, t), seeds, runner_up):
        grown = cons._grow(a.geodesics, b.geodesics, frames_s, frames_t, dd, s, t, seed_s, seed_t, params, tab)
        if grown is None:
            out.append(None)
            continue
        rep = evaluate(b.original, a.keypoint_vertices_original[grown[0]], b.keypoint_vertices_original[grown[1]],
                       truth, symmetric_ground_truth=sym)
        out.append((grown, rep.mean_error_normalized))
    return out


def _msac(a: PreparedShape, b: PreparedShape) -> Callable[[cons.Grown], float]:
    """The margins of an answer's pairs on its own consensus (median against all its other pairs)."""
    params = cons.ConsistencyParams()

    def score(g: cons.Grown) -> float:
        geo, ori = cons.pair_consensus(a.geodesics, b.geodesics, (a.directions, a.normals), (b.directions, b.normals),
                                       g[0], g[1], triples=(a.triples, b.triples))
        return cons._margins(geo, ori, params)
    return score


def _keep(rule: str, answers: Sequence[Answer], a: PreparedShape, b: PreparedShape) -> float:
    """The error of the answer ``rule`` keeps."""
    if rule == "oracle":
        return min(err for _, err in answers)
    grown = [g for g, _ in answers]
    if rule == "msac":
        score = _msac(a, b)
        pick = max(range(len(grown)), key=lambda k: (score(grown[k]), -k))
    else:
        best = cons._choose(a.geodesics, b.geodesics, (a.directions, a.normals), (b.directions, b.normals), grown,
                            cons.ConsistencyParams(choice=rule), (a.triples, b.triples))
        pick = next(k for k, g in enumerate(grown) if g is best)
    return answers[pick][1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("manifests", nargs="+")
    ap.add_argument("--cache", required=True)
    ap.add_argument("--solver", default="pulp", help="the IQP solver of the trees (pulp, lap)")
    ap.add_argument("--stride", type=int, default=1, help="every n-th pair of each manifest")
    args = ap.parse_args()
    config = {"refine": "none", "matching": {"consistency": False}, "solver": args.solver}
    pipe = Pipeline(config, cache_dir=args.cache)
    rules = ("size", "margin", "msac", "oracle")
    errs: dict[tuple[str, int], list[float]] = {(r, n): [] for r in rules for n in (2, 3)}
    for path in args.manifests:
        for pair in load_manifest(path).pairs[::args.stride]:
            a, b = pipe.prepare(str(pair.source.mesh)), pipe.prepare(str(pair.target.mesh))
            truth, sym = pair_ground_truth(pair, a.original.n_vertices, b.original.n_vertices)
            answers = _answers(pipe, a, b, truth, sym)
            for n in (2, 3):
                there = [x for x in answers[:n] if x is not None]
                for r in rules:
                    if there:  # else the step leaves the matcher's pairs (not scored here)
                        errs[(r, n)].append(_keep(r, there, a, b))
            print(f"{pair.source.name}: " + ", ".join("-" if x is None else f"{x[1]:.4f} ({x[0][0].size})"
                                                      for x in answers), flush=True)
    print("\n| rule | two answers (the step's) | with the runner-up seeds |\n|---|---|---|")
    for r in rules:
        print(f"| {r} | {np.mean(errs[(r, 2)]):.4f} ({len(errs[(r, 2)])}) | {np.mean(errs[(r, 3)]):.4f} |")


if __name__ == "__main__":
    main()
