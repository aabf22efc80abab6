"""CPU time of each preparation stage (and optionally a cProfile), for finding what to cut.

Run: ``.venv/bin/python benchmarks/profile_prepare.py [--repeat 3] [--profile 30] [--inputs 10k cat0]``.

``bench_prepare.py`` reports wall times as ratios to an in-process baseline (the issue's
measure); on a machine shared with other jobs those move with the load. This script reports
each stage's *CPU* time (``time.process_time``, the best of ``--repeat`` fresh preparations), which
moves less, and the ratio of the whole preparation's CPU time to the spectrum's. ``10k`` is TOSCA
cat0 decimated to 10,000 vertices (as in ``bench_prepare.py``), ``cat0`` the 27,894-vertex
original with the default 10k target. ``--profile N`` prints the N most expensive functions
(own time) of one more preparation of each input.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import pstats
import time
from collections.abc import Iterator

from _common import DATA, mesh_at

import hiercorr.pipeline as pipeline_module
from hiercorr.mesh import Mesh
from hiercorr.meshfiles import read_mesh
from hiercorr.pipeline import Pipeline

_CPU: dict[str, float] = {}
_wall_timed = pipeline_module._timed


@contextlib.contextmanager
def _timed(timings: dict[str, float], key: str) -> Iterator[None]:
    """The pipeline's stage timer, recording the stage's CPU time as well."""
    c0 = time.process_time()
    try:
        with _wall_timed(timings, key):
            yield
    finally:
        _CPU[key] = _CPU.get(key, 0.0) + time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--inputs", nargs="+", default=["10k", "cat0"], choices=["10k", "cat0"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", type=int, default=0, help="print the N most expensive functions")
    args = ap.parse_args()
    pipeline_module._timed = _timed  # type: ignore[assignment]  # a diagnostic: CPU time per stage
    meshes = {"10k": mesh_at(10000), "cat0": read_mesh(DATA / "meshes" / "tosca" / "cat0.off")}
    pipe = Pipeline({"refine": "none"})
    pipe.prepare(Mesh(meshes["cat0"].vertices, meshes["cat0"].faces))  # imports and first calls
    for name in args.inputs:
        mesh = meshes[name]
        best: dict[str, float] = {}
        for _ in range(max(args.repeat, 1)):
            _CPU.clear()
            fresh = Mesh(mesh.vertices, mesh.faces)
            c0 = time.process_time()
            pipe.prepare(fresh)
            total = time.process_time() - c0
            for key, secs in [*_CPU.items(), ("total", total)]:
                best[key] = min(best.get(key, float("inf")), secs)
        rest = best["total"] - best["spectrum"]
        stages = " ".join(f"{k} {v * 1e3:.0f}" for k, v in best.items())
        print(f"{name}: CPU ms (best of {args.repeat}): {stages}; non-spectrum {rest * 1e3:.0f}, "
              f"total / spectrum {best['total'] / best['spectrum']:.3f}")
        if args.profile:
            prof = cProfile.Profile()
            fresh = Mesh(mesh.vertices, mesh.faces)
            prof.enable()
            pipe.prepare(fresh)
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(args.profile)


if __name__ == "__main__":
    main()
