"""Prepare a fixed set of real and messy shapes, save them, and compare with an earlier save.

Run before a change to the preparation code: ``.venv/bin/python benchmarks/check_prepared.py
--save DIR_BEFORE``; after it: ``... --save DIR_AFTER --against DIR_BEFORE``. Every array of
every prepared shape (working mesh, maps, spectrum, keypoints, geodesics, descriptors,
orientation frames) and the tree are compared: integers and the tree must be equal, floats are
reported by their largest difference relative to the array's largest magnitude.

Shapes: TOSCA cat0 as it is (27,894 vertices, decimated to 10k) and at 10k, wolf0, centaur1,
dog2, gorilla1, topkids kid03, tosca5k horse5, and wolf1 made messy (duplicated vertices and
faces, a degenerate face, a second component, non-manifold edges, 300 flipped faces).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _common import DATA, mesh_at

from hiercorr.mesh import Mesh
from hiercorr.meshfiles import read_mesh
from hiercorr.pipeline import Pipeline


def messy_wolf1() -> Mesh:
    """wolf1 with the faults of a scan (see the module docstring)."""
    m = read_mesh(DATA / "meshes" / "tosca" / "wolf1.off")
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    n = v.shape[0]
    v2 = np.vstack([v, v[:50], v[:3] + 100.0, v[[5, 9]] + [0.001, 0.002, 0.0]])
    f2 = np.vstack([f, f[:20], [[n, n + 1, n + 2]], [[0, 0, 1]], f[100:130],
                    [[n + 50, n + 51, n + 52]], [[f[7, 0], f[7, 1], n + 53]], [[n + 54, f[40, 1], f[40, 2]]]])
    f2[5:15] = np.where(f2[5:15] < 50, f2[5:15] + n, f2[5:15])
    flip = np.random.default_rng(1).choice(f.shape[0], 300, replace=False)
    f2[flip] = f2[flip][:, [0, 2, 1]]
    return Mesh(v2, f2)


SHAPES = {
    "cat0_raw": lambda: read_mesh(DATA / "meshes" / "tosca" / "cat0.off"),
    "cat0_10k": lambda: mesh_at(10000),
    "wolf0": lambda: read_mesh(DATA / "meshes" / "tosca" / "wolf0.off"),
    "centaur1": lambda: read_mesh(DATA / "meshes" / "tosca" / "centaur1.off"),
    "dog2": lambda: read_mesh(DATA / "meshes" / "tosca" / "dog2.off"),
    "gorilla1": lambda: read_mesh(DATA / "meshes" / "tosca" / "gorilla1.off"),
    "kid03": lambda: read_mesh(DATA / "meshes" / "topkids" / "kid03.off"),
    "t5k_horse5": lambda: read_mesh(DATA / "meshes" / "tosca5k" / "horse5.off"),
    "messy_wolf1": messy_wolf1,
}


def compare(before: Path, after: Path) -> float:
    """Print what differs between two folders of saved shapes; return the worst relative float difference."""
    worst = 0.0
    for fa in sorted(before.glob("*.npz")):
        fb = after / fa.name
        if not fb.exists():
            print(f"{fa.stem}: missing in {after}")
            continue
        za, zb = np.load(fa), np.load(fb)
        notes = []
        for key in za.files:
            x = za[key]
            if key not in zb.files:
                notes.append(f"{key} missing")
                continue
            y = zb[key]
            if key == "meta":
                ma, mb = json.loads(bytes(x).decode()), json.loads(bytes(y).decode())
                notes += [f"meta {k} differs" for k in ma if k not in ("timings", "version", "config_digest")
                          and ma[k] != mb.get(k)]
            elif x.shape != y.shape:
                notes.append(f"{key} shape {x.shape} != {y.shape}")
            elif x.dtype.kind in "iub":
                if not np.array_equal(x, y):
                    notes.append(f"{key}: {int(np.sum(x != y))} entries differ")
            elif x.size:
                rel = float(np.max(np.abs(x - y))) / max(float(np.max(np.abs(x))), 1e-300)
                worst = max(worst, rel)
                if rel:
                    notes.append(f"{key} max rel diff {rel:.1e}")
        print(f"{fa.stem}: {'identical' if not notes else '; '.join(notes)}")
    print(f"worst relative float difference: {worst:.1e}")
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--save", type=Path, required=True, help="folder to write the prepared shapes to")
    ap.add_argument("--against", type=Path, help="folder of an earlier --save to compare with")
    ap.add_argument("--shapes", nargs="+", choices=sorted(SHAPES), default=list(SHAPES))
    args = ap.parse_args()
    args.save.mkdir(parents=True, exist_ok=True)
    pipe = Pipeline({"refine": "none"})
    for name in args.shapes:
        mesh = SHAPES[name]()
        t0 = time.perf_counter()
        shape = pipe.prepare(mesh)
        print(f"{name}: {mesh.n_vertices} -> {shape.mesh.n_vertices} vertices, {len(shape.keypoints)} keypoints, "
              f"{time.perf_counter() - t0:.2f} s")
        shape.save(args.save / f"{name}.npz")
    if args.against is not None:
        compare(args.against, args.save)


if __name__ == "__main__":
    main()
