"""Time of the fmap refiner on real pairs, against earlier refiners in the same process (issue 12).

The torus of ``bench_refine.py`` never needs an orientation restart; real pairs do. For each
named pair of a manifest, the shapes are prepared (or read from ``--cache``) and matched once;
then the refiners below refine the same matches, each twice in alternation, and the smaller
time is kept. One BLAS thread (the refiner sets it). Ratios are to the sixth, fifth, fourth and
second sessions' refiners timed in the same process:

- ``default``: today's refiner (a second start from snapped seed targets, the two starts on two
  threads; polish steps at k = 120, 160 on the 160-eigenpair basis, fitted with area weights);
- ``1 thread``: the same on one thread (``threads = 1``), the same map to the bit;
- ``sixth``: the sixth session's: one thread, unweighted polish fits and its nearest-row search
  (the squared norms subtracted after the matrix product: :func:`sixth_nearest_rows`; the
  consensus is today's stacked solve, the same maps);
- ``fifth``: the fifth session's (no seed snapping: one start);
- ``fourth``: the fourth session's (k_init = 15, polish steps at k = 90, 100);
- ``third``: the third session's (no mirror restarts, every restart grown to ``k_final``, no
  polish steps);
- ``second``: the second session's (no orientation restarts, 4 extraction cells).

    .venv/bin/python benchmarks/bench_refine_pairs.py ../shared/data/benchmarks/tosca.json \\
        --pairs horse5 centaur2 cat1 dog2 --cache OUT/cache
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import hiercorr.fmap
import hiercorr.plugins.refiners
from hiercorr import Pipeline
from hiercorr.bench.manifest import load_manifest
from hiercorr.plugins.refiners import FunctionalMapRefiner

REFINERS = {
    "default": FunctionalMapRefiner(),
    "1 thread": FunctionalMapRefiner(threads=1),
    "sixth": FunctionalMapRefiner(threads=1, polish_area_weights=False),
    "fifth": FunctionalMapRefiner(snap_radius=0.0, threads=1, polish_area_weights=False),
    "fourth": FunctionalMapRefiner(k_init=15, polish_k=(90, 100), snap_radius=0.0, polish_area_weights=False),
    "third": FunctionalMapRefiner(k_init=15, mirror_restarts=False, restart_judge_k=0, polish_k=(), snap_radius=0.0),
    "second": FunctionalMapRefiner(k_init=15, orientation_rounds=0, n_cells=4, snap_radius=0.0),
}
RATIOS = ("1 thread", "sixth", "fifth", "second")


def sixth_nearest_rows(query: NDArray[Any], base: NDArray[Any]) -> NDArray[np.int64]:
    """The sixth session's :func:`hiercorr.fmap.nearest_rows`: ``|b|^2 - 2 q.b`` per block of
    1024 queries, the squared norms subtracted after the float32 product."""
    q = np.asarray(query, dtype=np.float32)
    b = np.asarray(base, dtype=np.float32)
    bb = np.einsum("ij,ij->i", b, b)
    out = np.empty(q.shape[0], dtype=np.int64)
    for s in range(0, q.shape[0], 1024):
        out[s:s + 1024] = np.argmin(bb[None, :] - 2.0 * (q[s:s + 1024] @ b.T), axis=1)
    return out


@contextmanager
def nearest_rows_as(search: Callable[[NDArray[Any], NDArray[Any]], NDArray[np.int64]]) -> Iterator[None]:
    """Run the refiners with another nearest-row search (in :mod:`hiercorr.fmap` and the refiner)."""
    saved = hiercorr.fmap.nearest_rows
    hiercorr.fmap.nearest_rows = hiercorr.plugins.refiners.nearest_rows = search  # type: ignore[assignment]
    try:
        yield
    finally:
        hiercorr.fmap.nearest_rows = hiercorr.plugins.refiners.nearest_rows = saved  # type: ignore[assignment]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("manifest", type=Path)
    ap.add_argument("--pairs", nargs="+", required=True, help="source shape names of the manifest's pairs")
    ap.add_argument("--cache", type=Path, default=None, help="prepared-shape cache (e.g. a bench run's)")
    args = ap.parse_args()
    pipe = Pipeline({"refine": "none"}, cache_dir=args.cache)
    pairs = {p.source.name: p for p in load_manifest(args.manifest).pairs}
    print("| pair | working vertices | " + " | ".join(f"{k} s" for k in REFINERS)
          + "".join(f" | default / {k}" for k in RATIOS) + " |")
    print("|---" * (len(REFINERS) + len(RATIOS) + 2) + "|")
    for name in args.pairs:
        pair = pairs[name]
        a, b = pipe.prepare(str(pair.source.mesh)), pipe.prepare(str(pair.target.mesh))
        found = pipe.plugin("matching").match(a, b, pipe.plugin("solver"))
        REFINERS["second"].refine(a, b, found)  # warm-up (imports, caches)
        best: dict[str, float] = {}
        for _ in range(2):
            for label, ref in REFINERS.items():
                with nearest_rows_as(sixth_nearest_rows if label == "sixth" else hiercorr.fmap.nearest_rows):
                    t0 = time.perf_counter()
                    ref.refine(a, b, found)
                    best[label] = min(best.get(label, float("inf")), time.perf_counter() - t0)
        cells = " | ".join(f"{best[k]:.2f}" for k in REFINERS)
        ratios = " | ".join(f"{best['default'] / best[k]:.2f}" for k in RATIOS)
        print(f"| {name} | {a.mesh.n_vertices} | {cells} | {ratios} |", flush=True)


if __name__ == "__main__":
    main()
