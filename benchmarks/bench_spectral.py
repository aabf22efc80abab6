"""Speed of :func:`hiercorr.spectral.eigenpairs` (k = 100) at about 5k, 10k and 20k vertices.

Run as a plain script::

    python benchmarks/bench_spectral.py [--mesh PATH] [--k 100] [--repeat 3] [--no-threads-compare]

The meshes are a TOSCA shape (default ``cat0``, 27,894 vertices) simplified with open3d's
quadric decimation and scaled to unit area, as the pipeline does. Each time is also given as a
ratio to two baselines measured in the same process, so that figures from different machines
compare: the sparse LU factorisation (``scipy.sparse.linalg.splu``) of the same shifted matrix
``L - sigma M``, and the eigenpairs time of the smallest mesh. Finally the 10k case is timed once
with the one-thread BLAS limit and once without it.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import open3d as o3d
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_info

from hiercorr import spectral
from hiercorr.mesh import Mesh

log = logging.getLogger("bench_spectral")

SIZES = (5_000, 10_000, 20_000)


def data_dir() -> Path:
    env = os.environ.get("HIERCORR_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"


def simplified(path: Path, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """The mesh at ``path`` decimated to about ``n_vertices`` and scaled to unit area."""
    m = o3d.io.read_triangle_mesh(str(path))
    if len(m.vertices) > n_vertices:
        m = m.simplify_quadric_decimation(target_number_of_triangles=2 * n_vertices)
    m.remove_degenerate_triangles()
    m.remove_duplicated_triangles()
    m.remove_unreferenced_vertices()
    v, f = np.asarray(m.vertices), np.asarray(m.triangles).astype(np.int64)
    return v / np.sqrt(Mesh(v, f).area), f


def best_of(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Median wall time and median process CPU time of ``repeat`` calls of ``fn``, in seconds.

    CPU time is the sum over this process's threads; on a loaded machine it is the steadier
    figure, wall time the one a user waits.
    """
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def lu_baseline(v: np.ndarray, f: np.ndarray) -> Callable[[], object]:
    """A call that factorises ``L - sigma M`` as eigenpairs' shift-invert does."""
    L = spectral.cotangent_laplacian(v, f)
    mass = spectral.mass_matrix(v, f)
    sigma = -spectral._SHIFT_FACTOR * float(np.median(L.diagonal() / mass))
    A = (L - sigma * sp.diags(mass)).tocsc()
    return lambda: spla.splu(A)


@contextlib.contextmanager
def no_thread_limit() -> Iterator[None]:
    """Run eigenpairs with the BLAS libraries' default thread counts (for comparison only)."""
    original = spectral.threadpool_limits
    spectral.threadpool_limits = lambda limits=None: contextlib.nullcontext()  # type: ignore[assignment]
    try:
        yield
    finally:
        spectral.threadpool_limits = original


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=data_dir() / "meshes" / "tosca" / "cat0.off")
    parser.add_argument("--k", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-threads-compare", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if not args.mesh.exists():
        print(f"mesh {args.mesh} not found (set HIERCORR_DATA or pass --mesh)", file=sys.stderr)
        return 2

    blas = ", ".join(f"{i['internal_api']}:{i['num_threads']}" for i in threadpool_info()) or "none"
    print(f"eigenpairs(k={args.k}) on {args.mesh.name} simplified; median of {args.repeat}; "
          f"cpus={os.cpu_count()}; BLAS threads by default: {blas}")
    rows = []
    meshes = {}
    for size in SIZES:
        v, f = simplified(args.mesh, size)
        meshes[size] = (v, f)
        t_lu = best_of(lu_baseline(v, f), args.repeat)
        t_eig = best_of(lambda: spectral.eigenpairs(v, f, args.k), args.repeat)
        rows.append((size, len(v), t_eig, t_lu))
    first = rows[0][2]
    print(f"{'target':>7} {'vertices':>9} {'eig wall s':>11} {'eig cpu s':>10} {'splu wall s':>12} "
          f"{'eig/splu':>9} {'eig/eig(5k)':>12}   (ratios of wall times)")
    for size, n, (w, c), (lw, _) in rows:
        print(f"{size:>7} {n:>9} {w:>11.3f} {c:>10.3f} {lw:>12.4f} {w / lw:>9.1f} {w / first[0]:>12.2f}")

    if not args.no_threads_compare:
        v, f = meshes[10_000]
        one = best_of(lambda: spectral.eigenpairs(v, f, args.k), 1)
        with no_thread_limit():
            default = best_of(lambda: spectral.eigenpairs(v, f, args.k), 1)
        print(f"10k vertices, one run each: one BLAS thread {one[0]:.3f} s wall ({one[1]:.3f} s cpu); "
              f"default threads {default[0]:.3f} s wall ({default[1]:.3f} s cpu); "
              f"wall ratio {default[0] / one[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
