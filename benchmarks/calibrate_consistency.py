"""Issue 11: the consistency step's tolerances, on cached matcher answers (fast).

Runs the hierarchical matcher once per pair with the consistency step off (orientation on),
then applies :func:`hiercorr.consistency.refine_pairs` with each variant of
:class:`hiercorr.consistency.ConsistencyParams` and scores the result (Eq. 14, symmetric flip).

Run: ``.venv/bin/python benchmarks/calibrate_consistency.py --variants '{"quantile": 0.75}' ...``
"""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import replace

import numpy as np
from _common import DATA

from hiercorr import Pipeline
from hiercorr.consistency import ConsistencyParams, refine_pairs
from hiercorr.evaluation import evaluate
from hiercorr.mapfiles import read_vertex_map
from hiercorr.matching import descriptor_scale

CALIBRATION = ["wolf1:wolf0", "wolf2:wolf0", "cat1:cat0", "cat2:cat0"]
VALIDATION = ["centaur1:centaur0", "centaur2:centaur0", "dog1:dog0", "horse5:horse0", "horse7:horse0",
              "gorilla5:gorilla1"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cache", default="/tmp/hiercorr-accuracy-cache")
    ap.add_argument("--variants", nargs="+", default=["{}"])
    args = ap.parse_args()
    pipe = Pipeline({"matching": {"consistency": False}}, cache_dir=args.cache)
    groups = {"calibration": CALIBRATION, "validation": VALIDATION}
    cache = {}
    for pairs in groups.values():
        for p in pairs:
            s, t = p.split(":")
            a = pipe.prepare(DATA / "meshes" / "tosca" / f"{s}.off")
            b = pipe.prepare(DATA / "meshes" / "tosca" / f"{t}.off")
            kp = pipe.match(a, b).keypoint_pairs
            sym_path = DATA / "maps" / "tosca" / f"{re.sub(r'[0-9]+$', '', t)}.sym.txt"
            cache[p] = (a, b, kp, read_vertex_map(sym_path) if sym_path.exists() else None)
    print("| variant | group | mean | share > 0.25 | M | per pair (error/M) |\n|---|---|---|---|---|---|")
    for var in args.variants:
        params = replace(ConsistencyParams(), **json.loads(var))
        for g, pairs in groups.items():
            errs, gross, ms, per = [], [], [], []
            for p in pairs:
                a, b, kp, sym = cache[p]
                scale = descriptor_scale(a.point_descriptors.values, b.point_descriptors.values)
                s, t, _, _ = refine_pairs(a.geodesics, b.geodesics, (a.directions, a.normals),
                                          (b.directions, b.normals), a.point_descriptors.values,
                                          b.point_descriptors.values, kp[:, 0], kp[:, 1], params, scale)
                rep = evaluate(b.original, a.keypoint_vertices_original[s], b.keypoint_vertices_original[t],
                               np.arange(a.original.n_vertices), target_symmetry=sym, method="heat")
                e = rep.errors / rep.sqrt_area
                errs.append(rep.mean_error_normalized)
                gross.append(float(np.mean(e > 0.25)))
                ms.append(s.size)
                per.append(f"{p.split(':')[0]} {rep.mean_error_normalized:.3f}/{s.size}")
            print(f"| {var} | {g} | {np.mean(errs):.4f} | {np.mean(gross):.3f} | {np.mean(ms):.1f} | "
                  f"{', '.join(per)} |", flush=True)


if __name__ == "__main__":
    main()
