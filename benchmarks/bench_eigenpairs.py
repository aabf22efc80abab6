"""The eigensolver's settings (ARPACK ncv, tolerance) and the number of eigenpairs k.

Run: ``.venv/bin/python benchmarks/bench_eigenpairs.py [--ncv 201 150 120] [--ks 50 70 100]``.

* Timing: ``eigenpairs(k=100)`` of TOSCA cat0 decimated to 10k vertices for each ``ncv`` (and
  ``tol``), as ratios to the first setting, measured in the same process (``--rounds``
  rounds, settings interleaved), with the largest eigenvalue difference to the first setting.
* Accuracy against k: on TOSCA pairs (identity ground truth, prepared as the pipeline does:
  unit area, decimated to 10k vertices), the HKS and WKS of the first k eigenpairs at every
  vertex; for 1000 fixed vertices of the source, the nearest target vertex in descriptor space
  and its Euclidean distance to the true image (units of sqrt(area)), and the ratio of the
  descriptor distance to the true image over that to a random target vertex (lower is better).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import DATA, table
from scipy.spatial import cKDTree

from hiercorr.meshfiles import read_mesh
from hiercorr.pipeline import _unit_area
from hiercorr.plugins.spectral_descriptors import HeatKernelSignature, WaveKernelSignature
from hiercorr.preprocess import VertexMap, simplify_mesh
from hiercorr.results import Spectrum
from hiercorr.spectral import eigenpairs


def prepared(name: str, target: int = 10000) -> VertexMap:
    mesh = _unit_area(read_mesh(DATA / "meshes" / "tosca" / f"{name}.off"))
    vm = simplify_mesh(mesh, target) if mesh.n_vertices > target else VertexMap.identity(mesh)
    return VertexMap(mesh=_unit_area(vm.mesh), to_input=vm.to_input, from_input=vm.from_input,
                     report=vm.report)


def truncated(s: Spectrum, k: int) -> Spectrum:
    return Spectrum(eigenvalues=s.eigenvalues[:k], eigenvectors=s.eigenvectors[:, :k], mass=s.mass)


def timing(ncvs: list[int], tols: list[float], rounds: int) -> None:
    m = prepared("cat0").mesh
    settings = [(c, t) for c in ncvs for t in tols]
    secs: dict[tuple[int, float], list[float]] = {s: [] for s in settings}
    lams: dict[tuple[int, float], np.ndarray] = {}
    for _ in range(rounds):
        for c, t in settings:
            t0 = time.perf_counter()
            sp = eigenpairs(m.vertices, m.faces, 100, ncv=c, tol=t)
            secs[(c, t)].append(time.perf_counter() - t0)
            lams[(c, t)] = sp.eigenvalues
    ref = settings[0]
    rows = []
    for s in settings:
        rel = np.max(np.abs(lams[s] - lams[ref])) / lams[ref][-1]
        ratios = [a / b for a, b in zip(secs[s], secs[ref])]
        rows.append([s[0], s[1], " ".join(f"{x:.2f}" for x in secs[s]), " ".join(f"{r:.2f}" for r in ratios),
                     f"{np.median(ratios):.2f}", f"{rel:.1e}"])
    print(f"eigenpairs(k=100), cat0 at {m.n_vertices} vertices")
    print(table(["ncv", "tol", "s (each round)", "/ first setting (each round)", "median ratio",
                 "max |eigenvalue diff| / lambda_max"], rows))


def accuracy(pairs: list[tuple[str, str]], ks: list[int], n_probe: int = 1000) -> None:
    rows = []
    for a_name, b_name in pairs:
        a, b = prepared(a_name), prepared(b_name)
        sa = eigenpairs(a.mesh.vertices, a.mesh.faces, max(ks))
        sb = eigenpairs(b.mesh.vertices, b.mesh.faces, max(ks))
        rng = np.random.default_rng(0)
        probe = np.sort(rng.choice(a.mesh.n_vertices, size=min(n_probe, a.mesh.n_vertices), replace=False))
        truth = b.from_input[a.to_input[probe]]          # identity ground truth on the inputs
        rand = rng.integers(0, b.mesh.n_vertices, size=probe.size)
        xb = b.mesh.vertices
        for k in ks:
            for desc in (HeatKernelSignature(), WaveKernelSignature()):
                da = desc.compute(truncated(sa, k), probe).values
                db = desc.compute(truncated(sb, k), np.arange(b.mesh.n_vertices)).values
                _, nn = cKDTree(db).query(da)
                err = np.linalg.norm(xb[nn] - xb[truth], axis=1)
                ratio = np.linalg.norm(da - db[truth], axis=1).mean() / np.linalg.norm(da - db[rand], axis=1).mean()
                rows.append([f"{a_name}-{b_name}", k, desc.name, f"{err.mean():.4f}", f"{np.median(err):.4f}",
                             f"{ratio:.3f}"])
    print(table(["pair", "k", "descriptor", "NN error mean", "NN error median", "true / random distance"], rows))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ncv", type=int, nargs="*", default=[201, 150, 120])
    ap.add_argument("--tol", type=float, nargs="*", default=[0.0])
    ap.add_argument("--rounds", type=int, default=3, help="timing rounds (settings interleaved)")
    ap.add_argument("--ks", type=int, nargs="*", default=[50, 70, 100])
    ap.add_argument("--pairs", nargs="*", default=["wolf0:wolf1", "cat0:cat1"])
    args = ap.parse_args()
    if args.ncv:
        timing(args.ncv, args.tol, args.rounds)
    if args.ks:
        accuracy([tuple(p.split(":")) for p in args.pairs], args.ks)  # type: ignore[misc]


if __name__ == "__main__":
    main()
