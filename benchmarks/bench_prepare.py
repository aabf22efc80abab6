"""Time of each preparation stage against vertex count (5k to 50k), as ratios to the baseline.

Run: ``.venv/bin/python benchmarks/bench_prepare.py [--sizes 5000 10000 20000 50000]``.
Issue 13's goals: ``prepare`` of a 10k-vertex shape <= 1.5x its own eigenpair solve (the
``spectrum`` stage, the floor), a 28k-vertex input (TOSCA cat0, ``--raw``) <= 2x; the column
``total / spectrum`` is that ratio, measured in the same run.
"""

from __future__ import annotations

import argparse
import time

from _common import baseline_seconds, mesh_at, table

from hiercorr.pipeline import Pipeline


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 10000, 20000, 50000])
    ap.add_argument("--raw", action="store_true",
                    help="also prepare TOSCA cat0 as it is (28k vertices) with the default 10k target")
    args = ap.parse_args()
    base = baseline_seconds()
    print(f"baseline (sparse LU of a 100x100 Poisson grid): {base * 1e3:.2f} ms\n")
    stages = ["clean", "simplify", "repair", "spectrum", "keypoints", "geodesics", "density", "descriptors", "tree"]
    rows = []
    for n in args.sizes:
        mesh = mesh_at(n)
        pipe = Pipeline({"preprocess": {"target_vertices": max(n, 100)}})
        t0 = time.perf_counter()
        shape = pipe.prepare(mesh)
        total = time.perf_counter() - t0
        t = shape.timings
        rows.append([mesh.n_vertices, *[t.get(s, 0.0) / base for s in stages], total / base, total,
                     total / max(t.get("spectrum", 0.0), 1e-12)])
    if args.raw:
        from _common import DATA

        from hiercorr.meshfiles import read_mesh

        mesh = read_mesh(DATA / "meshes" / "tosca" / "cat0.off")
        t0 = time.perf_counter()
        shape = Pipeline().prepare(mesh)
        total = time.perf_counter() - t0
        t = shape.timings
        rows.append([f"{mesh.n_vertices} (cat0, to 10k)", *[t.get(s, 0.0) / base for s in stages], total / base,
                     total, total / max(t.get("spectrum", 0.0), 1e-12)])
    print(table(["vertices", *[f"{s} /base" for s in stages], "total /base", "total s", "total / spectrum"], rows))


if __name__ == "__main__":
    main()
