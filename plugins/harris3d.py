"""Harris 3D keypoints (Sipiran & Bustos 2011), vectorised over all vertices.

For every vertex ``v``:

1. an adaptive neighbourhood: k-rings grown (at least ``min_rings``) until a ring vertex lies
   at least ``ring_fraction`` x (bounding-box diagonal) from ``v``
   (:func:`hiercorr.rings.adaptive_rings`). The box is aligned with the shape's principal
   axes, so that its diagonal, unlike the axis-aligned one's, is unchanged by rotation;
2. PCA of the neighbourhood: the eigenvector of the smallest eigenvalue is the local ``z``
   axis, oriented to agree with the vertex normal; the largest gives ``x``, and ``y = z x x``;
3. the neighbourhood, translated so that ``v`` is the origin and divided by the target
   radius ``ring_fraction x diagonal`` (so that the fit is scale-free), is fitted by least
   squares with ``z = p1/2 x^2 + p2 xy + p3/2 y^2 + p4 x + p5 y + p6``;
4. the Gaussian-weighted integrals of the fit's derivatives give the 2x2 matrix
   ``E = [[A, C], [C, B]]`` with (Sipiran & Bustos, Eq. 10-12)::

       A = p4^2 + 2 p1^2 + 2 p2^2
       B = p5^2 + 2 p2^2 + 2 p3^2
       C = p4 p5 + 2 p1 p2 + 2 p2 p3

   (this is, up to a constant factor, the exact integral of ``fx^2``, ``fy^2``, ``fx fy``
   against a normalised Gaussian of variance 2 in the normalised coordinates). The
   original C++ code computes one term of ``C`` with ``c10`` where the symmetric formula
   has ``c01``; we use the symmetric formula above, which makes ``E`` transform as a tensor
   under in-plane rotations (the response does not depend on the choice of ``x`` axis);
5. the response ``h = det(E) - k tr(E)^2``.

Candidates are the strict local maxima of ``h`` over the 1-ring. Ties are broken by a total
order that does not depend on vertex numbering: response, then x, y, z of the position.
From the candidates, strongest first, either

* ``selection="spacing"`` (default): a candidate is kept if no kept keypoint lies within
  ``spacing x sqrt(area)`` (Euclidean), until ``n_points`` are kept; if fewer than
  ``n_points`` pass, the strongest suppressed candidates fill up the rest;
* ``selection="fraction"``: the ``ceil(fraction x n_vertices)`` strongest candidates
  (Sipiran & Bustos' "fraction" mode; ``n_points`` is ignored).

Calibration (``benchmarks/bench_keypoints.py --repeatability`` and a sweep over 7 TOSCA
pose pairs at full resolution: share of keypoints whose true image lies within
2 % of sqrt(area), geodesically, of a keypoint of the other pose): ``min_rings=1`` gave a
mean repeatability of 0.60, ``min_rings=2`` 0.65 (1-rings of about 7 vertices barely
determine the 6 quadric coefficients); with ``min_rings=2``, ``spacing=0.05`` gave 0.65 and
``spacing=0.03`` 0.76, so the defaults are ``min_rings=2`` and ``spacing=0.03``.
``ring_fraction`` 0.02 and 0.03 (with ``min_rings=1``) did not help (0.64, 0.61).

Because the ring radius is relative to the principal bounding-box diagonal, the spacing to
``sqrt(area)``, and the fit is done in normalised coordinates, the keypoints do not change
under rigid motion, uniform scaling, or a renumbering of the vertices (up to floating-point
ties).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from hiercorr.hookspecs import hookimpl
from hiercorr.mesh import Mesh
from hiercorr.params import check_choice, check_float, check_int
from hiercorr.results import Keypoints
from hiercorr.rings import adaptive_rings, ring_matrix

__all__ = [
    "Harris3D",
    "harris_response",
    "principal_bbox_diagonal",
    "local_frames",
    "fit_quadrics",
    "harris_from_quadrics",
    "local_maxima",
    "vertex_order",
    "select_spaced",
]

log = logging.getLogger(__name__)

# (i, j) pairs of the 6 quadric basis functions, for the normal equations
_PAIRS = [(i, j) for i in range(6) for j in range(i, 6)]


def _owners(indptr: NDArray[np.int64]) -> NDArray[np.int64]:
    """(nnz,) int64: the CSR row of each stored entry."""
    return np.repeat(np.arange(indptr.size - 1), np.diff(indptr))


def _segment_sum(values: NDArray[np.float64], indptr: NDArray[np.int64]) -> NDArray[np.float64]:
    """(n,) sums of the 1-d ``values`` (nnz,) over the CSR rows given by ``indptr`` (n + 1,).

    One ``np.add.reduceat`` on a contiguous column: the same sums, to the last bit, as the
    former ``reduceat`` of a whole (nnz, c) array along axis 0 (numpy sums each column
    segment the same way, pairwise), without first stacking the columns into that array,
    which had cost more than the sums (issue 13, fourth part; the test pins the equality).
    """
    counts = np.diff(indptr)
    out = np.zeros(counts.size)
    nonempty = counts > 0
    out[nonempty] = np.add.reduceat(np.ascontiguousarray(values), indptr[:-1][nonempty])
    return out


BLOCK_ENTRIES = 16384
"""Neighbourhood entries per block in :func:`local_frames` and :func:`fit_quadrics`: the rows
are processed a block at a time so that each block's temporaries (a dozen arrays of
16k doubles, 128 KB each) stay in cache. Every row's numbers are computed by the same
operations in the same order as in one pass (each row's sums and solve are its own), so the
results are the same to the last bit (the tests compare). Chosen on cat0 at 10k, checked on
kid03 (215k and 187k entries; frames + fit, CPU time, best of five, loaded shared machine):
blocks of 4k entries 52 / 46 ms, 16k 42 / 38 ms, 64k 47 / 43 ms, one pass 59 / 49 ms."""


def _row_blocks(indptr: NDArray[np.int64], entries: int = BLOCK_ENTRIES) -> list[tuple[int, int]]:
    """Consecutive row ranges ``[r0, r1)`` of a CSR matrix with about ``entries`` stored entries
    each (at least one row a block)."""
    n = indptr.size - 1
    cuts = np.searchsorted(indptr, np.arange(entries, int(indptr[-1]), entries), side="left")
    bounds = np.unique(np.concatenate([[0], np.clip(cuts, 1, n), [n]])) if n else np.array([0])
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]


def local_frames(vertices: NDArray[np.float64], normals: NDArray[np.float64],
                 nbhd: sp.csr_matrix) -> NDArray[np.float64]:
    """PCA frames of the neighbourhoods.

    Parameters
    ----------
    vertices : (n, 3) float64
    normals : (n, 3) float64
        Vertex normals, used only to orient the local ``z`` axis.
    nbhd : (n, n) boolean CSR
        Row ``i`` marks the neighbourhood of vertex ``i``.

    Returns
    -------
    (n, 3, 3) float64
        Rows ``frames[i] = [x, y, z]``: orthonormal, right-handed, ``z`` the PCA normal with
        ``z . normals[i] >= 0``.
    """
    n = vertices.shape[0]
    coords = [np.ascontiguousarray(vertices[:, c]) for c in range(3)]
    cov = np.empty((n, 3, 3))
    for r0, r1 in _row_blocks(nbhd.indptr):
        indptr = nbhd.indptr[r0:r1 + 1] - nbhd.indptr[r0]
        indices = nbhd.indices[nbhd.indptr[r0]:nbhd.indptr[r1]]
        counts = np.maximum(np.diff(indptr), 1).astype(np.float64)
        owner = _owners(indptr)
        cols = []  # per coordinate (1-d gathers): the neighbours' offsets from their mean
        for coord in coords:
            p = coord[indices]
            mean = _segment_sum(p, indptr) / counts
            cols.append(p - mean[owner])
        block = cov[r0:r1]
        for i in range(3):
            for j in range(i, 3):  # d_i d_j == d_j d_i exactly: six sums fill the symmetric matrix
                block[:, i, j] = block[:, j, i] = _segment_sum(cols[i] * cols[j], indptr)
        block /= counts[:, None, None]
    _, vec = np.linalg.eigh(cov)  # ascending eigenvalues; columns are eigenvectors
    z = vec[:, :, 0]
    flip = np.einsum("ij,ij->i", z, normals) < 0
    z[flip] *= -1.0
    x = vec[:, :, 2]
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def fit_quadrics(vertices: NDArray[np.float64], frames: NDArray[np.float64], nbhd: sp.csr_matrix,
                 scale: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Least-squares fit of ``z = p1/2 x^2 + p2 xy + p3/2 y^2 + p4 x + p5 y + p6`` per vertex.

    Parameters
    ----------
    vertices : (n, 3) float64
    frames : (n, 3, 3) float64
        From :func:`local_frames`.
    nbhd : (n, n) boolean CSR
        Neighbourhoods.
    scale : float
        Local coordinates are divided by it (the target neighbourhood radius).

    Returns
    -------
    coeffs : (n, 6) float64
        ``p1 .. p6`` (zero where the fit is not defined).
    valid : (n,) bool
        False where the neighbourhood has fewer than 6 points.
    """
    n = vertices.shape[0]
    valid = np.diff(nbhd.indptr) >= 6
    coeffs = np.zeros((n, 6))
    coords = [np.ascontiguousarray(vertices[:, c]) for c in range(3)]
    for r0, r1 in _row_blocks(nbhd.indptr):
        indptr = nbhd.indptr[r0:r1 + 1] - nbhd.indptr[r0]
        indices = nbhd.indices[nbhd.indptr[r0]:nbhd.indptr[r1]]
        coeffs[r0:r1] = _fit_rows(coords, frames, indptr, indices, r0, scale, valid[r0:r1])
    return coeffs, valid


def _fit_rows(coords: list[NDArray[np.float64]], frames: NDArray[np.float64], indptr: NDArray[np.int64],
              indices: NDArray[np.int64], first: int, scale: float, valid: NDArray[np.bool_]) -> NDArray[np.float64]:
    """:func:`fit_quadrics` for the rows ``first, first + 1, ...`` given by ``indptr`` (r + 1,)
    and ``indices``; ``coords`` the vertices' three coordinates, each contiguous -> (r, 6)."""
    r = indptr.size - 1
    counts = np.diff(indptr)
    owner = first + _owners(indptr)
    rel = np.empty((owner.size, 3))
    for c, coord in enumerate(coords):  # per coordinate: 1-d gathers
        rel[:, c] = (coord[indices] - coord[owner]) / scale
    q = np.einsum("eij,ej->ei", frames[owner], rel)  # (nnz, 3) local x, y, z
    x, y, z = (np.ascontiguousarray(q[:, c]) for c in range(3))
    basis = [0.5 * x * x, x * y, 0.5 * y * y, x, y, np.ones_like(x)]
    # the normal equations, one segment sum per entry (no (nnz, 21) array of products)
    ata = np.empty((r, 6, 6))
    for i, j in _PAIRS:
        # basis[5] is 1: b * 1 == b exactly, and a sum of ones is the count
        term = basis[i] if j == 5 else basis[i] * basis[j]
        ata[:, i, j] = ata[:, j, i] = counts if i == j == 5 else _segment_sum(term, indptr)
    atb = np.column_stack([_segment_sum(b * z, indptr) for b in basis[:5]] + [_segment_sum(z, indptr)])
    # a tiny ridge keeps the solve defined where a neighbourhood is degenerate (e.g. collinear)
    # (relative to each diagonal entry, so the bias is ~1e-12 of each coefficient's scale)
    diag = np.einsum("nii->ni", ata)
    diag += 1e-12 * diag + 1e-300
    out = np.zeros((r, 6))
    if valid.any():
        out[valid] = np.linalg.solve(ata[valid], atb[valid][:, :, None])[:, :, 0]
    return out


def harris_from_quadrics(coeffs: NDArray[np.float64], k: float) -> NDArray[np.float64]:
    """Harris response ``det(E) - k tr(E)^2`` from quadric coefficients (n, 6) -> (n,).

    ``E = [[A, C], [C, B]]`` with ``A = p4^2 + 2 p1^2 + 2 p2^2``,
    ``B = p5^2 + 2 p2^2 + 2 p3^2``, ``C = p4 p5 + 2 p1 p2 + 2 p2 p3`` (symmetric form).
    """
    p1, p2, p3, p4, p5 = (coeffs[:, i] for i in range(5))
    a = p4 * p4 + 2.0 * p1 * p1 + 2.0 * p2 * p2
    b = p5 * p5 + 2.0 * p2 * p2 + 2.0 * p3 * p3
    c = p4 * p5 + 2.0 * p1 * p2 + 2.0 * p2 * p3
    return a * b - c * c - k * (a + b) ** 2


def principal_bbox_diagonal(vertices: NDArray[np.float64]) -> float:
    """Diagonal of the bounding box aligned with the principal axes of ``vertices`` (n, 3).

    Unlike the axis-aligned box's, it does not change when the shape is rotated.
    """
    centred = vertices - vertices.mean(axis=0)
    _, axes = np.linalg.eigh(centred.T @ centred)
    proj = centred @ axes
    return float(np.linalg.norm(proj.max(axis=0) - proj.min(axis=0)))


def harris_response(mesh: Mesh, ring_fraction: float = 0.01, k: float = 0.04,
                    min_rings: int = 1, max_rings: int = 10) -> NDArray[np.float64]:
    """Harris 3D response of every vertex.

    Parameters
    ----------
    mesh : Mesh
    ring_fraction : float
        Target neighbourhood radius as a fraction of the diagonal of the principal-axes
        bounding box (:func:`principal_bbox_diagonal`).
    k : float
        Harris constant.
    min_rings, max_rings : int
        Bounds on the number of rings of each neighbourhood.

    Returns
    -------
    (n,) float64
        The response; ``-inf`` where the neighbourhood has fewer than 6 vertices.
    """
    radius = ring_fraction * principal_bbox_diagonal(mesh.vertices)
    nbhd, _ = adaptive_rings(mesh, radius, min_rings=min_rings, max_rings=max_rings)
    frames = local_frames(mesh.vertices, mesh.vertex_normals, nbhd)
    coeffs, valid = fit_quadrics(mesh.vertices, frames, nbhd, radius)
    resp = harris_from_quadrics(coeffs, k)
    resp[~valid] = -np.inf
    return resp


def vertex_order(response: NDArray[np.float64], vertices: NDArray[np.float64]) -> NDArray[np.int64]:
    """(n,) int64 rank of each vertex in the total order (response, x, y, z); 0 is the lowest.

    The order does not depend on how the vertices are numbered.
    """
    order = np.lexsort((vertices[:, 2], vertices[:, 1], vertices[:, 0], response))
    rank = np.empty(order.size, dtype=np.int64)
    rank[order] = np.arange(order.size)
    return rank


def local_maxima(rank: NDArray[np.int64], ring: sp.csr_matrix) -> NDArray[np.bool_]:
    """(n,) bool: vertices whose rank exceeds that of every other vertex in their ``ring`` row."""
    owner = _owners(ring.indptr)
    higher = rank[ring.indices] > rank[owner]
    return np.bincount(owner[higher], minlength=rank.size) == 0


def select_spaced(points: NDArray[np.float64], n_points: int, min_distance: float) -> NDArray[np.int64]:
    """Greedy selection of well-spaced points, in the given order (strongest first).

    Parameters
    ----------
    points : (c, 3) float64
        Candidate positions, strongest first.
    n_points : int
        How many to return (fewer if there are fewer candidates).
    min_distance : float
        A candidate within this Euclidean distance of a kept one is suppressed; suppressed
        candidates fill up, strongest first, if fewer than ``n_points`` pass.

    Returns
    -------
    (min(c, n_points),) int64
        Indices into ``points``: first the passing ones in order, then fill-ups in order.
    """
    c = points.shape[0]
    if c == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(min_distance, output_type="ndarray")
    close = sp.coo_matrix((np.ones(len(pairs), bool), (pairs[:, 0], pairs[:, 1])), shape=(c, c))
    close = (close + close.T).tocsr()
    suppressed = np.zeros(c, dtype=bool)
    kept: list[int] = []
    for i in range(c):  # sequential by nature; runs over candidates (local maxima), not vertices
        if suppressed[i]:
            continue
        kept.append(i)
        if len(kept) == n_points:
            break
        suppressed[close.indices[close.indptr[i]:close.indptr[i + 1]]] = True
    out = np.asarray(kept, dtype=np.int64)
    if out.size < n_points:
        rest = np.setdiff1d(np.arange(c), out)[: n_points - out.size]
        log.debug("spacing rule kept %d of %d wanted keypoints; %d filled up", out.size, n_points, rest.size)
        out = np.concatenate([out, rest])
    return out


@dataclass(frozen=True, kw_only=True)
class Harris3D:
    """Harris 3D keypoint detector (Sipiran & Bustos 2011).

    Parameters
    ----------
    n_points : int
        Number of keypoints to return in ``"spacing"`` mode (fewer if the mesh has fewer
        local maxima).
    ring_fraction : float
        The adaptive neighbourhood grows rings until its radius reaches this fraction of the
        diagonal of the principal-axes bounding box.
    k : float
        Harris constant in ``det(E) - k tr(E)^2``.
    min_rings : int
        Smallest number of rings of a neighbourhood.
    max_rings : int
        Largest number of rings of a neighbourhood.
    selection : str
        ``"spacing"`` (strongest local maxima at least ``spacing x sqrt(area)`` apart) or
        ``"fraction"`` (the strongest ``fraction x n_vertices`` local maxima).
    spacing : float
        Minimum Euclidean distance between keypoints in ``"spacing"`` mode, as a fraction of
        sqrt(surface area).
    fraction : float
        Share of the vertex count to return in ``"fraction"`` mode.
    """

    name: ClassVar[str] = "harris3d"
    n_points: int = 100
    ring_fraction: float = 0.01
    k: float = 0.04
    min_rings: int = 2
    max_rings: int = 10
    selection: str = "spacing"
    spacing: float = 0.03
    fraction: float = 0.01

    def __post_init__(self) -> None:
        check_int(self.name, "n_points", self.n_points, low=1)
        check_float(self.name, "ring_fraction", self.ring_fraction, low=0.0, high=1.0, closed="right")
        check_float(self.name, "k", self.k, low=0.0, high=0.25, closed="left")
        check_int(self.name, "min_rings", self.min_rings, low=1)
        check_int(self.name, "max_rings", self.max_rings, low=self.min_rings)
        check_choice(self.name, "selection", self.selection, ["spacing", "fraction"])
        check_float(self.name, "spacing", self.spacing, low=0.0)
        check_float(self.name, "fraction", self.fraction, low=0.0, high=1.0, closed="right")

    def detect(self, mesh: Mesh) -> Keypoints:
        """Return the keypoints of ``mesh``, strongest first."""
        resp = harris_response(mesh, ring_fraction=self.ring_fraction, k=self.k,
                               min_rings=self.min_rings, max_rings=self.max_rings)
        rank = vertex_order(resp, mesh.vertices)
        is_max = local_maxima(rank, ring_matrix(mesh)) & np.isfinite(resp)
        cand = np.flatnonzero(is_max)
        cand = cand[np.argsort(-rank[cand], kind="stable")]
        if self.selection == "fraction":
            chosen = cand[: math.ceil(self.fraction * mesh.n_vertices)]
        else:
            pick = select_spaced(mesh.vertices[cand], self.n_points, self.spacing * math.sqrt(mesh.area))
            chosen = cand[np.sort(pick)]  # back to strongest first (fill-ups included)
            if chosen.size < self.n_points:
                log.warning("harris3d found only %d local maxima, fewer than n_points=%d",
                            chosen.size, self.n_points)
        return Keypoints(chosen.astype(np.int64), resp[chosen])


@hookimpl
def hiercorr_register_keypoint_detectors(register: Callable[[type], None]) -> None:
    register(Harris3D)
