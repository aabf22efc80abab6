"""Issue 11, ninth part: the consistency step's answers, grown and scored, and the one each rule keeps.

For every pair of the manifests: the matcher's own pairs (its consistency step off), the spectral
seed set, and the runner-up seed set (the same search without the first set's pairs), each grown
by the step (:func:`hiercorr.consistency._grow`), and each answer's true sparse error (Eq. 14,
the symmetric flip allowed, as ``hiercorr bench`` scores a pair). Then the mean error of the
answer each rule keeps, over the first two answers (what the step grows) and over all three:
``size`` and ``margin`` (the step's ``hypothesis_choice`` values), ``msac`` (the same margins on
each answer's own consensus, two more consensus passes) and ``oracle`` (the best answer there is).
``margin`` over two answers is the default matcher's sparse output (``size`` before the eighteenth
session): its column is a check.

``--shares`` also prints, for the tree's pairs and each answer, the share of its pairs within 0.05
x sqrt(area) of the truth and of the truth's symmetric image (geodesic, no flip): a mirror image
shows as 0 / 1, a mix of the two (a symmetric shape's limbs matched side by side, issue 11's
failures) as both well below 1.

Run: ``.venv/bin/python benchmarks/consistency_hypotheses.py MANIFEST.json [...] --cache DIR
[--solver lap] [--stride 3] [--shares]`` (the cache of a ``hiercorr bench`` run of the same manifests).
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
NEAR = 0.05
"""Within this (x sqrt(area)) of the truth, or of its mirror image, a pair counts as direct, or mirrored."""


def _shares(a: PreparedShape, b: PreparedShape, s: NDArray[np.int64], t: NDArray[np.int64],
            truth: NDArray[np.int64], sym: NDArray[np.int64] | None) -> str:
    """``direct/mirrored`` shares of the keypoint pairs ``(s, t)`` (no symmetric flip; "-" without a symmetry)."""
    if sym is None or s.size == 0:
        return "-"
    src, tgt = a.keypoint_vertices_original[s], b.keypoint_vertices_original[t]
    direct = evaluate(b.original, src, tgt, truth).errors_normalized
    mirror = evaluate(b.original, src, tgt, sym).errors_normalized
    return f"{np.mean(direct < NEAR):.2f}/{np.mean(mirror < NEAR):.2f}"


def _tree_pairs(pipe: Pipeline, a: PreparedShape, b: PreparedShape) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The matcher's own pairs (its consistency step off)."""
    kp = pipe.plugin("matching").match(a, b, pipe.plugin("solver")).pairs
    return np.asarray(kp.source, dtype=np.int64), np.asarray(kp.target, dtype=np.int64)


def _answers(s: NDArray[np.int64], t: NDArray[np.int64], a: PreparedShape, b: PreparedShape,
             truth: NDArray[np.int64], sym: NDArray[np.int64] | None) -> list[Answer | None]:
    """The tree's (pairs ``s``, ``t``), the seeds' and the runner-up seeds' answers of one pair,
    grown, with their errors."""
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
    ap.add_argument("--shares", action="store_true",
                    help="print each answer's shares of direct / mirrored pairs (within 0.05 x sqrt(area))")
    args = ap.parse_args()
    config = {"refine": "none", "matching": {"consistency": False}, "solver": args.solver}
    pipe = Pipeline(config, cache_dir=args.cache)
    rules = ("size", "margin", "msac", "oracle")
    errs: dict[tuple[str, int], list[float]] = {(r, n): [] for r in rules for n in (2, 3)}
    for path in args.manifests:
        for pair in load_manifest(path).pairs[::args.stride]:
            a, b = pipe.prepare(str(pair.source.mesh)), pipe.prepare(str(pair.target.mesh))
            truth, sym = pair_ground_truth(pair, a.original.n_vertices, b.original.n_vertices)
            s, t = _tree_pairs(pipe, a, b)
            answers = _answers(s, t, a, b, truth, sym)
            for n in (2, 3):
                there = [x for x in answers[:n] if x is not None]
                for r in rules:
                    if there:  # else the step leaves the matcher's pairs (not scored here)
                        errs[(r, n)].append(_keep(r, there, a, b))
            print(f"{pair.source.name}: " + ", ".join("-" if x is None else f"{x[1]:.4f} ({x[0][0].size})"
                                                      for x in answers), flush=True)
            if args.shares:  # the tree's pairs, then each answer: direct / mirrored
                print("    direct/mirrored: tree " + _shares(a, b, s, t, truth, sym) + ", answers " + ", ".join(
                    "-" if x is None else _shares(a, b, x[0][0], x[0][1], truth, sym) for x in answers), flush=True)
    print("\n| rule | two answers (the step's) | with the runner-up seeds |\n|---|---|---|")
    for r in rules:
        print(f"| {r} | {np.mean(errs[(r, 2)]):.4f} ({len(errs[(r, 2)])}) | {np.mean(errs[(r, 3)]):.4f} |")


if __name__ == "__main__":
    main()
