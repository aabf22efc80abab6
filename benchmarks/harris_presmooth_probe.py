"""Issue 11 probe (not integrated): Harris 3D keypoint repeatability on noisy copies of wolf0/cat0, detected on
the mesh as is or after Taubin smoothing (5 or 10 passes). Run: .venv/bin/python benchmarks/harris_presmooth_probe.py"""

import sys

sys.path.insert(0, "benchmarks")
import numpy as np
import scipy.sparse as sp
from _common import DATA
from scipy.spatial import cKDTree

from hiercorr import Pipeline
from hiercorr.bench.perturb import perturb
from hiercorr.mesh import Mesh
from hiercorr.meshfiles import read_mesh

pipe = Pipeline()
det = pipe.plugin("keypoints")


def smooth(m, it):
    if it == 0:
        return m
    A = m.adjacency.astype(float)
    d = np.asarray(A.sum(1)).ravel()
    L = sp.diags(1 / d) @ A
    v = m.vertices.copy()
    for _ in range(it):
        v = v + 0.5 * (L @ v - v)
        v = v - 0.53 * (L @ v - v)  # Taubin lambda/mu
    return Mesh(v, m.faces)


for cls in ["wolf", "cat"]:
    null = read_mesh(DATA / "meshes" / "tosca" / f"{cls}0.off")
    sa = np.sqrt(null.area)
    for it in (0, 5, 10):
        k0 = det.detect(smooth(null, it)).indices
        row = []
        for t, s in (("noise", 1), ("noise", 3), ("shot_noise", 1), ("shot_noise", 3)):
            m = perturb(null, t, s, seed=1).mesh
            k1 = det.detect(smooth(m, it)).indices
            d, _ = cKDTree(null.vertices[k1]).query(null.vertices[k0])
            row.append(f"{t}{s} {np.mean(d <= 0.02 * sa):.2f}")
        print(cls, "taubin", it, row, flush=True)
