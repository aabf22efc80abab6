"""The experiment behind the issue-11 matcher defaults (docs/calibration.md, "Issue 11").

Matches TOSCA pose pairs (identity ground truth, Eq. 14 with the class's symmetry map) with the
default pipeline and several ``[matching]`` overrides, on prepared shapes cached once. Prints,
per variant, the mean normalised error, the share of correspondences off by more than 0.25 and
M, on the calibration pairs and on the validation pairs separately.

Run: ``.venv/bin/python benchmarks/calibrate_accuracy.py --variants '{"orientation_weight": 0}' ...``
(defaults: calibration wolf1, wolf2, cat1, cat2; validation centaur1, dog1, horse5, gorilla5).
"""

from __future__ import annotations

import argparse
import json
import re

import numpy as np
from _common import DATA

from hiercorr import Pipeline
from hiercorr.evaluation import evaluate
from hiercorr.mapfiles import read_vertex_map

CALIBRATION = ["wolf1:wolf0", "wolf2:wolf0", "cat1:cat0", "cat2:cat0"]
VALIDATION = ["centaur1:centaur0", "dog1:dog0", "horse5:horse0", "gorilla5:gorilla1"]


def _cls(name: str) -> str:
    return re.sub(r"\d+$", "", name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cache", default="/tmp/hiercorr-accuracy-cache")
    ap.add_argument("--calibration", nargs="*", default=CALIBRATION)
    ap.add_argument("--validation", nargs="*", default=VALIDATION)
    ap.add_argument("--variants", nargs="+", default=["{}"], help="JSON [matching] overrides")
    ap.add_argument("--solver", default=None, help="solver plugin (default: the pipeline's)")
    ap.add_argument("--per-pair", action="store_true")
    args = ap.parse_args()
    groups = {"calibration": [p.split(":") for p in args.calibration],
              "validation": [p.split(":") for p in args.validation]}
    base = Pipeline(cache_dir=args.cache)
    names = {n for g in groups.values() for p in g for n in p}
    shapes = {n: base.prepare(DATA / "meshes" / "tosca" / f"{n}.off") for n in sorted(names)}
    maps = {c: DATA / "maps" / "tosca" / f"{c}.sym.txt" for c in {_cls(n) for n in names}}
    syms = {c: read_vertex_map(p) if p.exists() else None for c, p in maps.items()}  # gorilla: none
    print("| variant | group | mean | share > 0.25 | M | per pair (error/M) |\n|---|---|---|---|---|---|")
    for var in args.variants:
        over = json.loads(var)
        cfg = {"matching": over} if over else {}
        if args.solver:
            cfg["solver"] = {"use": args.solver}
        pipe = Pipeline(cfg, cache_dir=args.cache)
        for g, pairs in groups.items():
            errs, gross, ms, per = [], [], [], []
            for s, t in pairs:
                res = pipe.match(shapes[s], shapes[t])
                c = res.correspondences
                rep = evaluate(shapes[t].original, c.source, c.target, np.arange(shapes[s].original.n_vertices),
                               target_symmetry=syms[_cls(t)], method="heat")
                e = rep.errors / rep.sqrt_area
                errs.append(rep.mean_error_normalized)
                gross.append(float(np.mean(e > 0.25)) if e.size else 0.0)
                ms.append(len(c.source))
                per.append(f"{s} {rep.mean_error_normalized:.3f}/{len(c.source)}")
            print(f"| {var} | {g} | {np.mean(errs):.4f} | {np.mean(gross):.3f} | {np.mean(ms):.1f} | "
                  f"{', '.join(per) if args.per_pair else ''} |", flush=True)


if __name__ == "__main__":
    main()
