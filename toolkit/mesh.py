"""The triangle mesh that every stage of hiercorr works on."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ._arrays import readonly, set_frozen
from .errors import InvalidMeshError

__all__ = ["Mesh", "unique_rows", "edge_keys", "merge_duplicate_vertices"]


def _packed_keys(rows: NDArray[np.generic]) -> NDArray[np.int64] | None:
    """One int64 per row of an integer array that sorts like the rows (lexicographically), or
    None when the product of the columns' ranges does not fit 62 bits."""
    if rows.shape[1] == 0 or rows.shape[0] == 0:
        return None
    lo = [int(x) for x in rows.min(axis=0)]  # Python ints: no overflow whatever the dtype
    span = [int(x) - a + 1 for x, a in zip(rows.max(axis=0), lo)]
    total = 1
    for s in span:
        total *= s
    if total >= 2 ** 62:
        return None
    key = np.zeros(rows.shape[0], dtype=np.int64)
    for c in range(rows.shape[1]):
        key *= span[c]
        col = rows[:, c] if rows.dtype.itemsize == 8 else rows[:, c].astype(np.int64)
        low = np.asarray(lo[c]).astype(col.dtype)  # in the column's own type (uint64 stays exact)
        key += np.subtract(col, low).astype(np.int64)  # in [0, span) by the check above
    return key


def unique_rows(rows: NDArray[np.generic]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """The distinct rows of a 2-d array, as ``np.unique(rows, axis=0)`` orders them.

    The same answer as ``np.unique(rows, axis=0, return_index=True, return_inverse=True,
    return_counts=True)`` (rows sorted lexicographically, column 0 first; floats compared as
    numbers, so ``-0.0 == 0.0``), several times faster: integer rows are packed into one int64
    key each (when their range fits) and sorted once, other rows by ``np.lexsort``.

    Parameters
    ----------
    rows : (r, c) array of int or float (no NaN)

    Returns
    -------
    first : (u,) int64
        Index of the first occurrence of each distinct row, in the sorted order of the rows.
    inverse : (r,) int64
        The distinct row of each row: ``rows == rows[first][inverse]``.
    counts : (u,) int64
        How many times each distinct row occurs.
    """
    r = rows.shape[0]
    key = _packed_keys(rows) if rows.dtype.kind in "iu" else None
    if key is not None:
        order = np.argsort(key, kind="stable")
        sk = key[order]
        change = sk[1:] != sk[:-1]
    else:
        order = np.lexsort(rows.T[::-1])  # stable; the last key given is the primary one
        sr = rows[order]
        change = np.any(sr[1:] != sr[:-1], axis=1)
    starts = np.concatenate([[0], np.flatnonzero(change) + 1]).astype(np.int64) if r else np.zeros(0, np.int64)
    group = np.zeros(r, dtype=np.int64)
    if r:
        group[1:] = np.cumsum(change)
    inverse = np.empty(r, dtype=np.int64)
    inverse[order] = group
    counts = np.diff(np.append(starts, r)).astype(np.int64)
    return order[starts].astype(np.int64), inverse, counts


def edge_keys(faces: NDArray[np.int64], n_vertices: int) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """``low * n + high`` of every face corner pair (3m,), edges (0,1), (1,2), (2,0) of each face
    in turn, and a (3m,) mask of those that are real edges (two different vertices).

    Sorting these keys sorts the edges as ``(low, high)`` rows; ``key // n, key % n`` decodes them.
    """
    f = faces
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return lo * np.int64(n_vertices) + hi, lo != hi


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh with read-only arrays and cached derived quantities.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex positions; copied to float64.
    faces : (m, 3) array_like of int
        Vertex indices of each triangle; copied to int64.

    Raises
    ------
    InvalidMeshError
        If the arrays have the wrong shape, the mesh has no vertices or faces, a coordinate is
        NaN or infinite, or a face index is out of range.

    Notes
    -----
    The arrays are copies that cannot be written to, so a ``Mesh`` never aliases the caller's
    data. Derived quantities (areas, edges, adjacency) are computed once on first use.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]

    def __post_init__(self) -> None:
        try:
            v = np.asarray(self.vertices, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidMeshError(f"vertices must be numbers, got {exc}") from None
        try:
            f_raw = np.asarray(self.faces)
        except (TypeError, ValueError) as exc:
            raise InvalidMeshError(f"faces must be integers, got {exc}") from None
        if v.ndim != 2 or v.shape[1] != 3:
            raise InvalidMeshError(f"vertices must have shape (n, 3), got {v.shape}")
        if f_raw.ndim != 2 or (f_raw.size and f_raw.shape[1] != 3):
            raise InvalidMeshError(f"faces must have shape (m, 3) (triangles), got {f_raw.shape}")
        if v.shape[0] == 0:
            raise InvalidMeshError("the mesh is empty: expected at least 3 vertices, got 0")
        if f_raw.shape[0] == 0:
            raise InvalidMeshError(
                f"the mesh has {v.shape[0]} vertices but no faces: expected a triangle mesh, "
                "got a point cloud"
            )
        if f_raw.dtype.kind == "f":
            if not np.all(np.isfinite(f_raw)) or np.any(f_raw != np.round(f_raw)):
                raise InvalidMeshError("faces must hold integer vertex indices, got fractions")
        elif f_raw.dtype.kind not in "iu":
            raise InvalidMeshError(f"faces must hold integers, got dtype {f_raw.dtype}")
        f = f_raw.astype(np.int64)
        bad = ~np.isfinite(v)
        if bad.any():
            rows = np.flatnonzero(bad.any(axis=1))
            raise InvalidMeshError(
                f"vertex coordinates must be finite, got NaN or infinity in {rows.size} "
                f"vertices (first: {rows[:5].tolist()})"
            )
        lo, hi = int(f.min()), int(f.max())
        if lo < 0 or hi >= v.shape[0]:
            raise InvalidMeshError(
                f"face indices must lie in [0, {v.shape[0] - 1}], got values in [{lo}, {hi}]"
            )
        set_frozen(self, "vertices", readonly(v))
        set_frozen(self, "faces", readonly(f))

    # -- sizes ---------------------------------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        """Number of vertices ``n``."""
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        """Number of faces ``m``."""
        return int(self.faces.shape[0])

    # -- geometry ------------------------------------------------------------------------------
    @cached_property
    def face_areas(self) -> NDArray[np.float64]:
        """(m,) float64: area of each triangle."""
        return readonly(0.5 * np.linalg.norm(self._face_cross, axis=1))

    @cached_property
    def _face_cross(self) -> NDArray[np.float64]:
        p = self.vertices[self.faces]
        return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])

    @cached_property
    def area(self) -> float:
        """Total surface area."""
        return float(self.face_areas.sum())

    @cached_property
    def vertex_areas(self) -> NDArray[np.float64]:
        """(n,) float64: barycentric vertex areas (a third of each incident face's area)."""
        out = np.zeros(self.n_vertices)
        np.add.at(out, self.faces.ravel(), np.repeat(self.face_areas / 3.0, 3))
        return readonly(out)

    @cached_property
    def face_normals(self) -> NDArray[np.float64]:
        """(m, 3) float64: unit normal of each face (zero for a degenerate face)."""
        c = self._face_cross
        norm = np.linalg.norm(c, axis=1, keepdims=True)
        return readonly(np.divide(c, norm, out=np.zeros_like(c), where=norm > 0))

    @cached_property
    def vertex_normals(self) -> NDArray[np.float64]:
        """(n, 3) float64: area-weighted unit vertex normals."""
        # np.bincount adds in the order np.add.at did (corner 0 of every face, then 1, then 2)
        corners = self.faces.T.reshape(-1)
        acc = np.column_stack([np.bincount(corners, weights=np.tile(self._face_cross[:, c], 3),
                                           minlength=self.n_vertices) for c in range(3)])
        norm = np.linalg.norm(acc, axis=1, keepdims=True)
        return readonly(np.divide(acc, norm, out=np.zeros_like(acc), where=norm > 0))

    @cached_property
    def bbox_diagonal(self) -> float:
        """Length of the diagonal of the axis-aligned bounding box."""
        return float(np.linalg.norm(self.vertices.max(axis=0) - self.vertices.min(axis=0)))

    # -- topology ------------------------------------------------------------------------------
    @cached_property
    def _edge_keys_and_counts(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The sorted distinct keys of :func:`edge_keys` (real edges only) and how many face
        sides each occurs on: one sort serves :attr:`edges` and :attr:`edge_face_counts`."""
        key, real = edge_keys(self.faces, self.n_vertices)
        key = np.sort(key[real])  # sort and drop repeats: 8x faster than np.unique's hashing here
        if not key.size:
            return key, np.zeros(0, dtype=np.int64)
        starts = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
        return key[starts], np.diff(np.append(starts, key.size)).astype(np.int64)

    @cached_property
    def edges(self) -> NDArray[np.int64]:
        """(e, 2) int64: unique undirected edges, each as (smaller, larger) vertex index,
        sorted by smaller then larger index."""
        key = self._edge_keys_and_counts[0]
        n = np.int64(self.n_vertices)
        return readonly(np.column_stack([key // n, key % n]))

    @cached_property
    def edge_lengths(self) -> NDArray[np.float64]:
        """(e,) float64: length of each edge of :attr:`edges`."""
        v = self.vertices
        return readonly(np.linalg.norm(v[self.edges[:, 0]] - v[self.edges[:, 1]], axis=1))

    @cached_property
    def adjacency(self) -> sp.csr_matrix:
        """(n, n) sparse CSR matrix of edge lengths between adjacent vertices."""
        e, w = self.edges, self.edge_lengths
        n = self.n_vertices
        a = sp.coo_matrix(
            (np.concatenate([w, w]), (np.concatenate([e[:, 0], e[:, 1]]),
                                      np.concatenate([e[:, 1], e[:, 0]]))),
            shape=(n, n),
        ).tocsr()
        return a

    @cached_property
    def edge_face_counts(self) -> NDArray[np.int64]:
        """(e,) int64: how many faces share each edge of :attr:`edges` (2 on a closed manifold)."""
        return readonly(self._edge_keys_and_counts[1].copy())

    @cached_property
    def components(self) -> NDArray[np.int64]:
        """(n,) int64: connected-component label of each vertex (0 is the largest by area)."""
        if "adjacency" in self.__dict__:  # already built (cached_property)
            graph = self.adjacency
        else:  # connectivity only: the face corner pairs as they are (duplicates are harmless)
            f, n = self.faces, self.n_vertices
            graph = sp.csr_matrix((np.ones(3 * f.shape[0], dtype=bool),
                                   (f.reshape(-1), f[:, [1, 2, 0]].reshape(-1))), shape=(n, n))
        # labels number the components by their smallest vertex, whatever the graph's entries
        n_comp, labels = sp.csgraph.connected_components(graph, directed=False)
        if n_comp > 1:
            areas = np.bincount(labels, weights=self.vertex_areas, minlength=n_comp)
            order = np.argsort(-areas, kind="stable")
            rank = np.empty_like(order)
            rank[order] = np.arange(n_comp)
            labels = rank[labels]
        return readonly(labels.astype(np.int64))

    @property
    def n_components(self) -> int:
        """Number of connected components (isolated vertices count as components)."""
        return int(self.components.max()) + 1

    # -- identity ------------------------------------------------------------------------------
    @cached_property
    def content_hash(self) -> str:
        """SHA-256 hex digest of the vertex and face arrays (identifies the mesh's content)."""
        h = hashlib.sha256()
        h.update(np.asarray(self.vertices.shape, dtype=np.int64).tobytes())
        h.update(self.vertices.tobytes())
        h.update(np.asarray(self.faces.shape, dtype=np.int64).tobytes())
        h.update(self.faces.tobytes())
        return h.hexdigest()

    def __repr__(self) -> str:
        return f"Mesh(n_vertices={self.n_vertices}, n_faces={self.n_faces}, area={self.area:.4g})"


def merge_duplicate_vertices(vertices: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Group exactly equal vertex positions, numbering the groups by first appearance.

    The answer of ``np.unique(vertices, axis=0)`` with first indices, by :func:`unique_rows`
    (2x faster); used by the mesh readers and by :func:`hiercorr.preprocess.clean_mesh`.

    Parameters
    ----------
    vertices : (n, 3) float64

    Returns
    -------
    keep : (k,) int64
        The first input vertex of each group, increasing.
    new_of_old : (n,) int64
        The group of each input vertex.
    """
    first, inverse, _ = unique_rows(vertices)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return first[order], rank[inverse]
