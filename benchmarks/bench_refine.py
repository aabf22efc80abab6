"""Time and peak memory of the fmap refiner at 10k and 50k working-mesh vertices (issue 12).

A torus grid of n vertices and its re-indexed, rigidly moved twin (the exact map is known),
160 Laplace-Beltrami eigenpairs each (the default preparation: 100, extended by
``extend_spectrum`` as ``[spectrum] refine_eigenpairs`` asks), 60 exact seed pairs. Peak memory
is the largest allocation tracked by tracemalloc (numpy reports its buffers to it) during
``refine``; the spectra themselves (n x 160 float64 each) are inputs and not counted. One BLAS thread. The
second session's refiner (no orientation restarts, 4 extraction cells) is timed in the same
process as the baseline of the ratio.

    .venv/bin/python benchmarks/bench_refine.py --sizes 10000 50000
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
from types import SimpleNamespace

import numpy as np

from hiercorr.config import CORE_DEFAULTS
from hiercorr.fmap import grid_sample
from hiercorr.mesh import Mesh
from hiercorr.plugins.refiners import FunctionalMapRefiner
from hiercorr.results import Correspondences, KeypointMatches, Keypoints
from hiercorr.spectral import eigenpairs, extend_spectrum


def torus(n: int) -> Mesh:
    """A torus grid of about n vertices (aspect 5:4 around / across), unit area."""
    nv = max(8, int(round(np.sqrt(n * 4 / 5))))
    nu = max(8, int(round(n / nv)))
    u, v = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv, indexing="ij")
    r, s = 1.0, 0.4
    x = np.stack([(r + s * np.cos(v)) * np.cos(u), (r + s * np.cos(v)) * np.sin(u), s * np.sin(v)], -1)
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b = idx, np.roll(idx, -1, 0)
    c, d = np.roll(idx, -1, 1), np.roll(np.roll(idx, -1, 0), -1, 1)
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    mesh = Mesh(x.reshape(-1, 3), faces)
    return Mesh(mesh.vertices / np.sqrt(mesh.area), faces)


def shape(mesh: Mesh, keypoints: np.ndarray) -> SimpleNamespace:
    spec = eigenpairs(mesh.vertices, mesh.faces, CORE_DEFAULTS["spectrum"]["n_eigenpairs"])
    spec = extend_spectrum(mesh.vertices, mesh.faces, spec, CORE_DEFAULTS["spectrum"]["refine_eigenpairs"])
    return SimpleNamespace(mesh=mesh, spectrum=spec, keypoints=Keypoints(keypoints, np.zeros(keypoints.size)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", nargs="+", type=int, default=[10000, 50000])
    args = ap.parse_args()
    print("| working vertices | refine s | second session's refiner s | ratio | peak extra memory MB | mean error (unit area) |")
    print("|---|---|---|---|---|---|")
    for n in args.sizes:
        target = torus(n)
        perm = np.random.default_rng(0).permutation(target.n_vertices)
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        rot = np.linalg.qr(np.random.default_rng(1).standard_normal((3, 3)))[0]
        source = Mesh(target.vertices[perm] @ rot.T, inv[target.faces])  # source i = target perm[i]
        kp_t = grid_sample(target.vertices, 60)
        a, b = shape(source, inv[kp_t]), shape(target, kp_t)
        z = np.zeros(kp_t.size)
        matches = KeypointMatches(Correspondences(np.arange(kp_t.size), np.arange(kp_t.size),
                                                  z.astype(np.int64), z))
        ref = FunctionalMapRefiner()
        base = FunctionalMapRefiner(k_init=15, orientation_rounds=0, n_cells=4)
        ref.refine(a, b, matches)  # warm-up (imports, caches)
        times: dict[str, float] = {}
        for label, r in (("default", ref), ("base", base), ("default", ref), ("base", base)):
            t0 = time.perf_counter()
            out = r.refine(a, b, matches)
            times[label] = min(times.get(label, np.inf), time.perf_counter() - t0)
        tracemalloc.start()
        out = ref.refine(a, b, matches)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        err = float(np.linalg.norm(target.vertices[out] - target.vertices[perm], axis=1).mean())
        print(f"| {target.n_vertices} | {times['default']:.2f} | {times['base']:.2f} | "
              f"{times['default'] / times['base']:.2f} | {peak / 2**20:.0f} | {err:.4f} |", flush=True)


if __name__ == "__main__":
    main()
