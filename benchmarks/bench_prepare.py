"""Time of each preparation stage against vertex count (5k to 50k), as ratios to the baseline.

Run: ``.venv/bin/python benchmarks/bench_prepare.py [--sizes 5000 10000 20000 50000] [--raw] [--repeat 2]``.
Issue 13's goals: ``prepare`` of a 10k-vertex shape <= 1.5x its own eigenpair solve (the
``spectrum`` stage, the floor), a 28k-vertex input (TOSCA cat0, ``--raw``) <= 2x; the column
``total / spectrum`` is that ratio, measured in the same run (``spectrum``: the descriptors' 100
eigenpairs, the Laplacian built once included). Since issue 13's seventh part the refiners' 60
more eigenpairs (:func:`hiercorr.spectral.extend_spectrum`) are no longer a preparation stage: they
are computed when a refiner first asks (:attr:`hiercorr.PreparedShape.refine_spectrum`), once per
shape; the columns ``refine_basis`` time that right after preparation, in the same process, and
``with refine_basis / spectrum`` is what a refined match pays for a shape it meets first. Each
input is prepared from a fresh copy of its mesh (no cached edges or components carried over);
``--repeat`` prepares every input that many times in turn, one row each. ``--processes 1 2``
prepares each input once per value of ``[parallel] processes`` in turn (2: the geodesics in a
forked second process beside the eigensolver, :mod:`hiercorr.beside`), so the two are compared
in one run; ``spectrum+geodesics`` is the wall time of the two together.
"""

from __future__ import annotations

import argparse
import time

from _common import baseline_seconds, mesh_at, table

from hiercorr.mesh import Mesh
from hiercorr.pipeline import Pipeline


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 10000, 20000, 50000])
    ap.add_argument("--raw", action="store_true",
                    help="also prepare TOSCA cat0 as it is (28k vertices) with the default 10k target")
    ap.add_argument("--repeat", type=int, default=1, help="prepare every input this many times (one row each)")
    ap.add_argument("--processes", type=int, nargs="+", default=[2],
                    help="[parallel] processes values, each input prepared once per value in turn")
    args = ap.parse_args()
    base = baseline_seconds()
    print(f"baseline (sparse LU of a 100x100 Poisson grid): {base * 1e3:.2f} ms\n")
    stages = ["clean", "simplify", "repair", "spectrum", "keypoints", "geodesics", "spectrum_and_geodesics",
              "density", "orientation", "descriptors", "tree"]
    inputs = [(f"{n}, {p} proc.", mesh_at(n), Pipeline({"preprocess": {"target_vertices": max(n, 100)},
                                                         "parallel": {"processes": p}}))
              for n in args.sizes for p in args.processes]
    if args.raw:
        from _common import DATA

        from hiercorr.meshfiles import read_mesh

        cat0 = read_mesh(DATA / "meshes" / "tosca" / "cat0.off")
        inputs += [(f"cat0, to 10k, {p} proc.", cat0, Pipeline({"parallel": {"processes": p}})) for p in args.processes]
    rows = []
    for _ in range(max(args.repeat, 1)):
        for label, mesh, pipe in inputs:
            fresh = Mesh(mesh.vertices, mesh.faces)  # no cached quantities from an earlier run
            t0 = time.perf_counter()
            shape = pipe.prepare(fresh)
            total = time.perf_counter() - t0
            t1 = time.perf_counter()
            shape.refine_spectrum  # the refiners' basis, as the first refined match of this shape pays it
            extra = time.perf_counter() - t1
            t = shape.timings
            spec = max(t.get("spectrum", 0.0), 1e-12)
            rows.append([f"{mesh.n_vertices} ({label})", *[t.get(s, 0.0) / base for s in stages], total / base,
                         total, total / spec, extra / base, extra / spec, (total + extra) / spec])
    print(table(["vertices", *[f"{s.replace('_and_', '+')} /base" for s in stages], "total /base", "total s", "total / spectrum",
                 "refine_basis /base", "refine_basis / spectrum", "with refine_basis / spectrum"], rows))


if __name__ == "__main__":
    main()
