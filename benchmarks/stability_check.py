"""Issue 11 stability check: a mesh, and the same mesh moved by 1e6 units and written with 9
significant digits, matched against the same null shape, must give nearly the same answer.

Prints, for the default matcher and the previous default (orientation and consistency off), the
error of both answers and the share of the correspondences of the first found by the second; and,
where the result has a dense map, how far apart the two dense maps put each source vertex (3-D,
x sqrt(area) of the target): their mean and the share of vertices within 0.01.

Run: ``.venv/bin/python benchmarks/stability_check.py --pairs wolf1:wolf0 cat1:cat0``.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

import numpy as np
from _common import DATA

from hiercorr import Pipeline
from hiercorr.evaluation import evaluate
from hiercorr.mapfiles import read_vertex_map
from hiercorr.meshfiles import read_mesh


def _moved_copy(path: Path, folder: Path) -> Path:
    mesh = read_mesh(path)
    out = folder / f"{path.stem}-moved.off"
    with out.open("w") as fh:
        fh.write(f"OFF\n{mesh.n_vertices} {mesh.n_faces} 0\n")
        np.savetxt(fh, mesh.vertices + 1e6, fmt="%.9g")
        np.savetxt(fh, np.column_stack([np.full(mesh.n_faces, 3), mesh.faces]), fmt="%d")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pairs", nargs="+", default=["wolf1:wolf0", "cat1:cat0"])
    args = ap.parse_args()
    variants = {"default": {}, "previous default": {"matching": {"orientation_weight": 0.0, "consistency": False}}}
    print("| pair | method | error | error (moved) | M | M (moved) | pairs kept | dense maps apart (mean) "
          "| dense within 0.01 |\n|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for pair in args.pairs:
            s, t = pair.split(":")
            src = DATA / "meshes" / "tosca" / f"{s}.off"
            tgt = DATA / "meshes" / "tosca" / f"{t}.off"
            moved = _moved_copy(src, Path(tmp))
            sym = read_vertex_map(DATA / "maps" / "tosca" / f"{re.sub(r'[0-9]+$', '', t)}.sym.txt")
            for label, cfg in variants.items():
                pipe = Pipeline(cfg)
                target = pipe.prepare(tgt)
                results = [pipe.match(mesh, target) for mesh in (src, moved)]
                out = [r.correspondences for r in results]
                dense = "| - | - |"
                if results[0].dense is not None and results[1].dense is not None:
                    pts = target.original.vertices
                    apart = np.linalg.norm(pts[results[0].dense] - pts[results[1].dense], axis=1)
                    apart /= np.sqrt(target.original.area)
                    dense = f"| {apart.mean():.4f} | {np.mean(apart <= 0.01):.2f} |"
                n_src = read_mesh(src).n_vertices
                errs = [evaluate(target.original, c.source, c.target, np.arange(n_src), target_symmetry=sym,
                                 method="heat").mean_error_normalized for c in out]
                a = {(int(x), int(y)) for x, y in zip(out[0].source, out[0].target)}
                b = {(int(x), int(y)) for x, y in zip(out[1].source, out[1].target)}
                print(f"| {pair} | {label} | {errs[0]:.4f} | {errs[1]:.4f} | {len(a)} | {len(b)} | "
                      f"{len(a & b) / max(len(a), 1):.2f} {dense}", flush=True)


if __name__ == "__main__":
    main()
