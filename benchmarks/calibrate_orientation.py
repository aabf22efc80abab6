"""The experiment behind :data:`hiercorr.orientation.DISK_RADIUS` (docs/calibration.md, Issue 11).

For a null shape and copies of it (an isometric pose with identity ground truth, and noise /
shot noise of ``hiercorr perturb``, ids kept), computes the keypoint frames at the *same*
vertices (the null shape's keypoints) on every copy and reports the share of keypoint triples
whose triple orientation T keeps its sign (triples with ``|T| > 0.1`` on the null shape), and
the share that flips for a mirrored copy (expected: all), for several disk radii.

Run: ``.venv/bin/python benchmarks/calibrate_orientation.py --classes wolf cat``.
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import DATA

from hiercorr import Pipeline
from hiercorr.bench.perturb import perturb
from hiercorr.mesh import Mesh
from hiercorr.meshfiles import read_mesh
from hiercorr.orientation import keypoint_frames, triple_orientation


def _frames(pipe: Pipeline, mesh: Mesh, kp: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    v = (mesh.vertices - mesh.vertices.mean(axis=0)) / np.sqrt(mesh.area)
    m = Mesh(v, mesh.faces)
    dist = pipe.plugin("geodesics").distances(m, kp)
    return keypoint_frames(m.vertices, m.faces, dist, kp, radius)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--classes", nargs="+", default=["wolf", "cat"])
    ap.add_argument("--radii", nargs="+", type=float, default=[0.005, 0.01, 0.02, 0.04, 0.08])
    args = ap.parse_args()
    pipe = Pipeline()
    rng = np.random.default_rng(0)
    print("| class | copy | " + " | ".join(f"r={r:g}" for r in args.radii) + " |")
    print("|---|---|" + "---|" * len(args.radii))
    for cls in args.classes:
        null = read_mesh(DATA / "meshes" / "tosca" / f"{cls}0.off")
        kp = pipe.plugin("keypoints").detect(null).indices
        tri = rng.integers(0, kp.size, (3, 4000))
        tri = tri[:, (tri[0] != tri[1]) & (tri[1] != tri[2]) & (tri[0] != tri[2])]
        copies = {"pose 1": read_mesh(DATA / "meshes" / "tosca" / f"{cls}1.off"),
                  "mirror": Mesh(null.vertices * np.array([-1.0, 1.0, 1.0]), null.faces)}
        for t, s in (("noise", 3), ("noise", 5), ("shot_noise", 3)):
            copies[f"{t} {s}"] = perturb(null, t, s, seed=1).mesh
        for name, mesh in copies.items():
            row = []
            for r in args.radii:
                g0, n0 = _frames(pipe, null, kp, r)
                g1, n1 = _frames(pipe, mesh, kp, r)
                t0 = triple_orientation(g0, n0, *tri)
                t1 = triple_orientation(g1, n1, *tri)
                sel = np.abs(t0) > 0.1
                row.append(f"{float(np.mean(np.sign(t0[sel]) == np.sign(t1[sel]))):.3f}")
            print(f"| {cls} | {name} | " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
