"""Shared pieces of the benchmarks: the in-process baseline, test meshes, table printing.

Every figure is reported as a ratio to a baseline workload timed in the same process, because
these machines are shared and noisy: the baseline is a sparse LU factorisation of a fixed
2-D Poisson matrix (100 x 100 grid), a stand-in for "how fast is this machine right now".
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

DATA = Path(os.environ.get("HIERCORR_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def best_of(func: Callable[[], object], repeat: int = 3) -> float:
    """Smallest wall time of ``repeat`` runs (seconds)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        func()
        times.append(time.perf_counter() - t0)
    return min(times)


def baseline_seconds(repeat: int = 5) -> float:
    """Time of the reference workload (best of ``repeat``)."""
    n = 100
    lap1 = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    eye = sp.identity(n)
    a = (sp.kron(lap1, eye) + sp.kron(eye, lap1)).tocsc()
    return best_of(lambda: spla.splu(a), repeat)


def mesh_at(n_vertices: int):
    """A real shape (TOSCA cat0 when the shared data is there, else the demo figure) at about
    ``n_vertices`` vertices."""
    from hiercorr.meshfiles import read_mesh
    from hiercorr.preprocess import simplify_mesh

    path = DATA / "meshes" / "tosca" / "cat0.off"
    if path.exists():
        mesh = read_mesh(path)
    else:
        from hiercorr.bench.demo import demo_pair

        mesh = demo_pair(resolution=max(n_vertices, 6000)).target
    if mesh.n_vertices < n_vertices:
        import open3d as o3d

        from hiercorr import Mesh

        m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.array(mesh.vertices)),
                                      o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))
        while len(m.vertices) < n_vertices:
            m = m.subdivide_midpoint(1)
        mesh = Mesh(np.asarray(m.vertices), np.asarray(m.triangles))
    if mesh.n_vertices > 1.05 * n_vertices:
        mesh = simplify_mesh(mesh, n_vertices).mesh
    return mesh


def table(header: list[str], rows: list[list[object]]) -> str:
    """A markdown table."""
    def fmt(v: object) -> str:
        return f"{v:.3g}" if isinstance(v, float) else str(v)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def median(values: list[float]) -> float:
    return statistics.median(values)
