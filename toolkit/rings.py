"""k-ring neighbourhoods of mesh vertices, as sparse matrices (no loop over vertices)."""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .errors import InvalidInputError
from .mesh import Mesh

__all__ = ["ring_matrix", "k_rings", "adaptive_rings"]

log = logging.getLogger(__name__)


def ring_matrix(mesh: Mesh) -> sp.csr_matrix:
    """(n, n) boolean CSR: the 1-ring adjacency of ``mesh`` with every vertex its own neighbour."""
    n = mesh.n_vertices
    a = (mesh.adjacency != 0).astype(np.int8) + sp.identity(n, dtype=np.int8, format="csr")
    return (a != 0).tocsr()


def k_rings(mesh: Mesh, k: int) -> sp.csr_matrix:
    """(n, n) boolean CSR: row ``i`` marks the vertices within ``k`` edges of vertex ``i``.

    Parameters
    ----------
    mesh : Mesh
        The mesh.
    k : int
        Number of rings, ``k >= 0`` (0 gives the identity).
    """
    if not isinstance(k, (int, np.integer)) or k < 0:
        raise InvalidInputError(f"k must be an int >= 0, got {k!r}")
    one = ring_matrix(mesh).astype(np.int32)
    out = sp.identity(mesh.n_vertices, dtype=np.int32, format="csr")
    for _ in range(int(k)):
        out = ((out @ one) != 0).astype(np.int32)
    return (out != 0).tocsr()


def _row_max_distance(nbhd: sp.csr_matrix, rows: NDArray[np.int64],
                      vertices: NDArray[np.float64]) -> NDArray[np.float64]:
    """Largest distance from vertex ``rows[i]`` to the vertices marked in row ``i`` of ``nbhd``."""
    counts = np.diff(nbhd.indptr)
    owner = np.repeat(rows, counts)
    squared = np.zeros(nbhd.indices.size)  # what np.linalg.norm(diff, axis=1) takes the root of
    for c in range(3):  # one coordinate at a time: 1-d gathers, the same sums in the same order
        coord = np.ascontiguousarray(vertices[:, c])
        delta = coord[nbhd.indices] - coord[owner]
        delta *= delta
        squared += delta
    out = np.zeros(rows.size)
    nonempty = counts > 0
    # the root of the largest square: the largest root, to the last bit (a correctly rounded
    # square root never decreases), for one root a row instead of one an entry
    out[nonempty] = np.sqrt(np.maximum.reduceat(squared, nbhd.indptr[:-1][nonempty]))
    return out


def adaptive_rings(mesh: Mesh, radius: float, min_rings: int = 1,
                   max_rings: int = 10) -> tuple[sp.csr_matrix, NDArray[np.int64]]:
    """Grow k-rings per vertex until the neighbourhood reaches ``radius``.

    Vertex ``i``'s neighbourhood is its ``k_i``-ring, where ``k_i`` is the smallest ``k`` in
    ``[min_rings, max_rings]`` whose ring holds a vertex at Euclidean distance ``>= radius``
    from ``i`` (``max_rings`` if none does, or once the ring stops growing, e.g. on a small
    component).

    Parameters
    ----------
    mesh : Mesh
        The mesh.
    radius : float
        Target neighbourhood radius, in the mesh's units.
    min_rings, max_rings : int
        Bounds on the number of rings, ``1 <= min_rings <= max_rings``.

    Returns
    -------
    neighbourhoods : (n, n) boolean CSR
        Row ``i`` marks the neighbourhood of vertex ``i`` (it includes ``i``).
    n_rings : (n,) int64
        The number of rings ``k_i`` used for each vertex.
    """
    if not (1 <= min_rings <= max_rings):
        raise InvalidInputError(f"need 1 <= min_rings <= max_rings, got {min_rings} and {max_rings}")
    n = mesh.n_vertices
    one = ring_matrix(mesh).astype(np.int32)
    v = mesh.vertices
    n_rings = np.zeros(n, dtype=np.int64)
    blocks: list[sp.csr_matrix] = []
    block_rows: list[NDArray[np.int64]] = []
    active = np.arange(n, dtype=np.int64)
    current = one  # rows of `active`: their k-ring
    prev_nnz = np.ones(n, dtype=np.int64)
    for k in range(1, max_rings + 1):
        counts = np.diff(current.indptr)
        if k >= max_rings:
            done = np.ones(active.size, bool)
        elif k < min_rings:  # nothing is done yet: no need to measure the rings
            done = np.zeros(active.size, bool)
        else:
            stalled = counts == prev_nnz  # the ring did not grow: the component is exhausted
            done = (_row_max_distance(current, active, v) >= radius) | stalled
        if done.any():
            blocks.append(current[np.flatnonzero(done)])
            block_rows.append(active[done])
            n_rings[active[done]] = k
        keep = np.flatnonzero(~done)
        if keep.size == 0:
            break
        prev_nnz = counts[keep]
        current = ((current[keep] if keep.size < active.size else current) @ one).tocsr()
        current.data[:] = 1  # path counts -> membership (every stored product is positive)
        active = active[keep]
    rows = np.concatenate(block_rows)
    stacked = sp.vstack(blocks, format="csr")
    perm = np.empty(n, dtype=np.int64)
    perm[rows] = np.arange(n)
    nbhd = (stacked[perm] != 0).tocsr()
    nbhd.sort_indices()
    return nbhd, n_rings
