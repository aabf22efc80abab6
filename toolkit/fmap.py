"""Functional maps seeded by landmark pairs, and ZoomOut spectral upsampling (pure numerics).

Convention: a point-to-point map ``T`` sends each source vertex ``i`` to a target vertex
``T(i)``; its functional map ``C`` (``ka x kb``) pulls target functions back to the source in
the two Laplace-Beltrami bases: ``Phi_a C ~ Pi_T Phi_b`` (Ovsjanikov et al. 2012). ``T`` is read
from ``C`` in the adjoint form of ZoomOut (Melzi et al. 2019, Eq. 2): each row of ``Phi_a`` finds
its nearest row of ``Phi_b C^T`` (exact nearest neighbours), and ZoomOut alternates the two while
the basis grows. (The direct form, rows of ``Phi_a C`` among rows of ``Phi_b``, is not the same
when ``C`` is not orthogonal, and is much worse: fitted from a many-to-one map, ``C`` has a
blurred, rank-deficient part that the direct form carries into the search; measured in
docs/paper-reading.md, "Issue 12, third session".)
Following Magnet and Ovsjanikov (2023), the iterations run on an evenly spread sample of each
shape; only the final extraction visits every source vertex, and it compares each with the
target vertices near its best target sample only. Nothing here builds an ``n x n`` matrix:
memory is O(n k) for the embeddings, O(s k) for the samples and O(1024 s) for a block of
nearest-neighbour distances.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial import cKDTree

from .errors import FunctionalMapError

__all__ = [
    "FunctionalMapError",
    "grid_sample",
    "landmark_coefficients",
    "fit_functional_map",
    "nearest_rows",
    "local_nearest_rows",
    "candidate_lists",
    "pointwise_map",
    "functional_map_from_pointwise",
    "sampled_pointwise_map",
    "zoomout",
    "sample_spacing",
    "uncovered_share",
]

log = logging.getLogger(__name__)



def _principal_frame(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """``p`` centred and expressed in its principal axes, each axis's sign fixed by the third
    moment (so rotations of the input give the same coordinates)."""
    c = p - p.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    q = c @ vecs[:, ::-1]
    signs = np.where(np.sum(q ** 3, axis=0) < 0, -1.0, 1.0)
    return q * signs


def grid_sample(points: NDArray[np.float64], size: int) -> NDArray[np.int64]:
    """An evenly spread sample of about ``size`` points: one per occupied cubic voxel.

    The voxels are laid in the points' principal-axes frame (axes by decreasing variance, each
    axis pointing where the third moment is positive), so the sample is the same under rigid
    motion, uniform scale and a permutation of the points (the pipeline's invariance, tested in
    tests/test_properties.py). The voxel edge is adjusted (a few passes) until the count is
    within 10% of ``size``; the point kept per voxel is the one closest to the voxel's centre
    (deterministic, O(n log n), unlike a farthest-point sample's O(n size)).

    Parameters
    ----------
    points : (n, 3) float64
    size : int
        Wanted sample size; ``n`` or more keeps every point.

    Returns
    -------
    (s,) int64
        Sorted distinct row indices.
    """
    p = np.asarray(points, dtype=np.float64)
    n = p.shape[0]
    if n == 0:
        raise FunctionalMapError("grid_sample needs at least one point, got 0")
    if size >= n:
        return np.arange(n, dtype=np.int64)
    p = _principal_frame(p)
    lo = p.min(axis=0)
    extent = float(np.max(p.max(axis=0) - lo)) or 1.0
    edge = extent / max(np.sqrt(size), 1.0)
    keep = np.arange(n, dtype=np.int64)
    for _ in range(12):
        cell = np.floor((p - lo) / edge)
        off = np.sum((p - lo - (cell + 0.5) * edge) ** 2, axis=1)
        order = np.lexsort((off, cell[:, 2], cell[:, 1], cell[:, 0]))
        c = cell[order]
        first = np.ones(n, dtype=bool)
        first[1:] = np.any(c[1:] != c[:-1], axis=1)
        keep = np.sort(order[first])
        if abs(keep.size - size) <= 0.1 * size:
            break
        edge *= float(np.sqrt(keep.size / size)) ** (1.0 if keep.size > size else 0.8)
    return keep.astype(np.int64)


def landmark_coefficients(eigenvalues: NDArray[np.float64], rows: NDArray[np.float64],
                          times: NDArray[np.float64]) -> NDArray[np.float64]:
    """Spectral coefficients of heat kernels centred at landmarks: no vertex-sized array.

    The heat kernel ``k_t(p, .) = sum_l exp(-t lambda_l) phi_l(p) phi_l`` has coefficients
    ``exp(-t lambda_l) phi_l(p)`` in the (M-orthonormal) basis.

    Parameters
    ----------
    eigenvalues : (k,) float64
    rows : (p, k) float64
        The basis at the p landmark vertices.
    times : (t,) float64
        Diffusion times.

    Returns
    -------
    (k, p * t) float64
        One column per (time, landmark), each scaled to unit L2 norm (zero columns stay zero).
    """
    lam = np.asarray(eigenvalues, dtype=np.float64)
    phi = np.asarray(rows, dtype=np.float64)
    cols = [(np.exp(-t * lam)[:, None] * phi.T) for t in np.asarray(times, dtype=np.float64)]
    coef = np.concatenate(cols, axis=1) if cols else np.zeros((lam.size, 0))
    norm = np.linalg.norm(coef, axis=0)
    return coef / np.where(norm > 0, norm, 1.0)


def fit_functional_map(desc_a: NDArray[np.float64], desc_b: NDArray[np.float64],
                       evals_a: NDArray[np.float64], evals_b: NDArray[np.float64],
                       w_lap: float) -> NDArray[np.float64]:
    """The functional map minimising ``|C B - A|^2 + w_lap |C Lb - La C|^2`` (closed form).

    With diagonal eigenvalue matrices the problem separates by rows of ``C``: row ``r`` solves
    ``c (B B^T + w_lap diag((lb - la_r)^2)) = a_r B^T``. Eigenvalues are divided by the
    largest of both so that ``w_lap`` does not depend on the shapes' scale or basis size.
    Stacked descriptors (a leading axis of ``R`` problems with the same eigenvalues) give ``R``
    maps at once, each the one its own 2-D call gives (up to the rounding of the stacked
    products).

    Parameters
    ----------
    desc_a : (ka, d) or (R, ka, d) float64
        Descriptor coefficients on the source.
    desc_b : (kb, d) or (R, kb, d) float64
        The corresponding descriptors' coefficients on the target.
    evals_a : (ka,) float64
    evals_b : (kb,) float64
    w_lap : float
        Weight of Laplacian commutativity (>= 0).

    Returns
    -------
    (ka, kb) or (R, ka, kb) float64
    """
    a = np.asarray(desc_a, dtype=np.float64)
    b = np.asarray(desc_b, dtype=np.float64)
    la, lb = np.asarray(evals_a, dtype=np.float64), np.asarray(evals_b, dtype=np.float64)
    if (a.ndim not in (2, 3) or a.ndim != b.ndim or a.shape[:-2] != b.shape[:-2] or a.shape[-1] != b.shape[-1]
            or a.shape[-2] != la.size or b.shape[-2] != lb.size):
        raise FunctionalMapError(
            f"descriptors (ka, d) {a.shape} and (kb, d) {b.shape} (or both stacked) must share d and "
            f"match the eigenvalues ({la.size}, {lb.size})"
        )
    scale = max(float(np.max(np.abs(la), initial=0.0)), float(np.max(np.abs(lb), initial=0.0)), 1e-12)
    la, lb = la / scale, lb / scale
    bt = np.swapaxes(b, -1, -2)
    gram = b @ bt                                    # (..., kb, kb)
    rhs = a @ bt                                     # (..., ka, kb)
    trace = np.trace(gram, axis1=-2, axis2=-1)  # (...,): a scalar for one problem
    ridge = 1e-9 * np.maximum(trace / max(lb.size, 1), 1e-12)
    diag = w_lap * (lb[None, :] - la[:, None]) ** 2 + np.asarray(ridge)[..., None, None]  # one system per row
    mats = gram[..., None, :, :] + diag[..., :, :, None] * np.eye(lb.size)
    sol = np.linalg.solve(mats, rhs[..., None])[..., 0]  # symmetric: c mat = rhs <=> mat c^T = rhs^T
    return np.asarray(sol, dtype=np.float64)


NN_CHUNK = 1024
"""Query rows per block of the brute-force nearest-neighbour search (memory: NN_CHUNK x base
floats)."""


def nearest_rows(query: NDArray[np.floating[Any]], base: NDArray[np.floating[Any]]) -> NDArray[np.int64]:
    """Index of the nearest row of ``base`` for every row of ``query`` (exact, Euclidean).

    Brute force in blocks of :data:`NN_CHUNK` queries through one matrix product each, in
    float32: the nearest row maximises ``q.b - |b|^2 / 2``, read as the product of ``[q, 1]``
    with ``[b, -|b|^2 / 2]`` (exact up to the float32 rounding of near-ties). In the 30-100
    dimensions of a spectral embedding this is 2-5x faster than scipy's cKDTree (cat1 -> cat0 at
    10k vertices, same run: docs/paper-reading.md, "Issue 12"); float32 makes the refiner 1.65x
    faster than float64 with the same dense error on tosca horse5 and centaur2 (third session),
    and folding ``|b|^2`` into the product 1.5-2.2x faster than subtracting it afterwards (2000
    x 2000 rows, k = 20-80; "Issue 12, seventh session").

    Parameters
    ----------
    query : (q, k) float32 or float64
    base : (b, k) float32 or float64

    Returns
    -------
    (q,) int64
    """
    query, base = np.asarray(query), np.asarray(base)
    if query.ndim != 2 or base.ndim != 2 or query.shape[1] != base.shape[1] or base.shape[0] == 0:
        raise FunctionalMapError(f"query (q, k) and base (b, k) with b >= 1 expected, got {query.shape} and {base.shape}")
    k = query.shape[1]
    b = np.empty((base.shape[0], k + 1), dtype=np.float32)
    b[:, :k] = base
    b[:, k] = -0.5 * np.einsum("ij,ij->i", b[:, :k], b[:, :k])
    q = np.empty((query.shape[0], k + 1), dtype=np.float32)
    q[:, :k] = query
    q[:, k] = 1.0
    out = np.empty(q.shape[0], dtype=np.int64)
    for s in range(0, q.shape[0], NN_CHUNK):
        out[s:s + NN_CHUNK] = np.argmax(q[s:s + NN_CHUNK] @ b.T, axis=1)
    return out


def local_nearest_rows(query: NDArray[np.floating[Any]], base: NDArray[np.floating[Any]],
                       candidates: NDArray[np.int64], start: NDArray[np.int64]) -> NDArray[np.int64]:
    """For every query row, the nearest base row among a short candidate list.

    The queries that share a candidate list are searched together, one small matrix product
    per list (``|q - b|^2 = |q|^2 - 2 q.b + |b|^2``, in float64), so each list's base rows are
    gathered once rather than once per query.

    Parameters
    ----------
    query : (q, k) float32 or float64
    base : (b, k) float32 or float64
    candidates : (c, w) int64
        Candidate lists (rows of ``base``), padded with -1.
    start : (q,) int64
        Which candidate list each query uses.

    Returns
    -------
    (q,) int64
        Rows of ``base``.
    """
    out = np.empty(query.shape[0], dtype=np.int64)
    order = np.argsort(start, kind="stable")
    lists, first = np.unique(start[order], return_index=True)
    bounds = np.append(first, order.size)
    for j, s in enumerate(lists):
        rows = order[bounds[j]:bounds[j + 1]]
        cand = candidates[s]
        cand = cand[cand >= 0]
        b = np.asarray(base[cand], dtype=np.float64)
        q = np.asarray(query[rows], dtype=np.float64)
        d = np.einsum("ij,ij->i", b, b)[None, :] - 2.0 * (q @ b.T)
        out[rows] = cand[np.argmin(d, axis=1)]
    return out


def candidate_lists(points: NDArray[np.float64], samples: NDArray[np.int64],
                    n_cells: int) -> NDArray[np.int64]:
    """Per sample, the points whose nearest sample (3-D) is one of its ``n_cells`` nearest samples.

    Parameters
    ----------
    points : (n, 3) float64
    samples : (s,) int64
        Rows of ``points``.
    n_cells : int
        Neighbouring samples whose cells are joined (the sample's own included).

    Returns
    -------
    (s, w) int64
        Padded with -1.
    """
    tree = cKDTree(points[samples])
    _, owner = tree.query(points, k=1)
    m = int(min(max(n_cells, 1), samples.size))
    _, neigh = tree.query(points[samples], k=m)
    neigh = np.asarray(neigh).reshape(samples.size, m)
    order = np.argsort(owner, kind="stable")
    counts = np.bincount(owner, minlength=samples.size)
    starts = np.concatenate([[0], np.cumsum(counts)])
    sizes = counts[neigh].sum(axis=1)
    width = int(min(sizes.max(), max(np.percentile(sizes, 98), 1)))  # rare huge lists are cut
    out = np.full((samples.size, width), -1, dtype=np.int64)
    for i in range(samples.size):
        members = np.concatenate([order[starts[j]:starts[j + 1]] for j in neigh[i]])
        if members.size > width:  # keep the nearest to the sample
            d = np.sum((points[members] - points[samples[i]]) ** 2, axis=1)
            members = members[np.argsort(d, kind="stable")[:width]]
        out[i, :members.size] = members
    return out


def pointwise_map(fmap: NDArray[np.float64], phi_a: NDArray[np.float64],
                  phi_b: NDArray[np.float64], adjoint: bool = True) -> NDArray[np.int64]:
    """The point-to-point map of a functional map: row i of ``phi_a`` to its nearest row of
    ``phi_b @ C.T`` (the adjoint form, see the module docstring).

    Parameters
    ----------
    fmap : (ka, kb) float64
    phi_a : (q, >=ka) float64
        Source basis at the query vertices (only the first ka columns are read).
    phi_b : (b, >=kb) float64
        Target basis at the candidate vertices.
    adjoint : bool
        False: the direct form, rows of ``phi_a @ C`` against the rows of ``phi_b`` (the two
        agree when ``C`` is orthogonal).

    Returns
    -------
    (q,) int64
        Indices into the rows of ``phi_b``.
    """
    return nearest_rows(*_embeddings(fmap, phi_a, phi_b, adjoint))


def _embeddings(fmap: NDArray[np.float64], phi_a: NDArray[np.float64], phi_b: NDArray[np.float64],
                adjoint: bool) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The rows compared to read a point-to-point map from ``C``, in float32 as
    :func:`nearest_rows` compares them: ``(phi_a, phi_b C^T)`` (adjoint) or ``(phi_a C, phi_b)``."""
    ka, kb = fmap.shape
    if adjoint:
        return np.asarray(phi_a[:, :ka], dtype=np.float32), np.asarray(phi_b[:, :kb] @ fmap.T, dtype=np.float32)
    return np.asarray(phi_a[:, :ka] @ fmap, dtype=np.float32), np.asarray(phi_b[:, :kb], dtype=np.float32)


def functional_map_from_pointwise(phi_a: NDArray[np.float64], phi_b_mapped: NDArray[np.float64],
                                  weights: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """The functional map of a point-to-point map known at sample vertices (least squares).

    Parameters
    ----------
    phi_a : (s, ka) float64
        Source basis at the samples.
    phi_b_mapped : (s, kb) float64
        Target basis at the samples' images.
    weights : (s,) float64, optional
        Area weights of the samples (uniform if None).

    Returns
    -------
    (ka, kb) float64
    """
    if weights is not None:
        w = np.sqrt(np.asarray(weights, dtype=np.float64))[:, None]
        phi_a, phi_b_mapped = phi_a * w, phi_b_mapped * w
    a = np.asarray(phi_a, dtype=np.float64)
    b = np.asarray(phi_b_mapped, dtype=np.float64)
    try:  # normal equations: 4-6x faster than an SVD at these sizes, the same C to ~1e-16
        factor = cho_factor(a.T @ a, check_finite=False)
        diag = np.abs(np.diag(factor[0]))
        if diag.min() > 1e-6 * diag.max():  # condition number of a below ~1e6: accurate
            return np.asarray(cho_solve(factor, a.T @ b, check_finite=False))
    except np.linalg.LinAlgError:
        pass
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)  # rank-deficient or ill-conditioned: the SVD
    return sol  # type: ignore[return-value]  # numpy/matplotlib stubs are stricter than the code needs


def sampled_pointwise_map(fmap: NDArray[np.float64], phi_a: NDArray[np.float64], phi_b: NDArray[np.float64],
                          samples_b: NDArray[np.int64], candidates: NDArray[np.int64],
                          adjoint: bool = True, start: NDArray[np.int64] | None = None) -> NDArray[np.int64]:
    """Point-to-point map of a functional map, searched coarse to fine: each query row of
    ``phi_a`` finds its nearest target sample in the embedding ``phi_b @ C.T``, then its nearest
    target vertex among that sample's candidate list (:func:`candidate_lists`).

    Parameters
    ----------
    fmap : (ka, kb) float64
    phi_a : (q, >=ka) float64
        Source basis at the query vertices.
    phi_b : (nb, >=kb) float64
        Target basis at every target vertex.
    samples_b : (s,) int64
        Target samples (rows of ``phi_b``).
    candidates : (s, w) int64
        Per sample, target vertices to compare (-1 padded).
    adjoint : bool
        As for :func:`pointwise_map`.
    start : (q,) int64, optional
        Each query's sample (an index into ``samples_b``) to search around, for instance the
        sample nearest its image under a previous map: the coarse search is skipped.

    Returns
    -------
    (q,) int64
        Target vertices.
    """
    emb, base = _embeddings(fmap, phi_a, phi_b, adjoint)
    best = nearest_rows(emb, base[samples_b]) if start is None else np.asarray(start, dtype=np.int64)
    return local_nearest_rows(emb, base, candidates, best)


def zoomout(fmap: NDArray[np.float64], phi_a: NDArray[np.float64], phi_b: NDArray[np.float64],
            k_final: int, step: int, weights: NDArray[np.float64] | None = None,
            adjoint: bool = True, source_size: Callable[[int], int] | None = None) -> NDArray[np.float64]:
    """ZoomOut: grow a square functional map from its size to ``k_final`` by ``step``.

    Each iteration reads the point-to-point map of the current ``C`` between the two samples
    (:func:`pointwise_map`, the adjoint form) and fits a ``step``-larger ``C`` to it by least
    squares. With ``source_size`` the map is rectangular (slanted, for a partial source:
    :func:`hiercorr.partial_fmap.slanted_zoomout`): the target basis grows to ``k_final`` and
    the source basis to ``source_size(kb)`` at each size ``kb``.

    Parameters
    ----------
    fmap : (k0, k0) float64
    phi_a : (sa, >=k_final) float64
        Source basis at the source samples.
    phi_b : (sb, >=k_final) float64
        Target basis at the target samples.
    k_final : int
    step : int
        >= 1.
    weights : (sa,) float64, optional
        Area weights of the source samples.
    adjoint : bool
        As for :func:`pointwise_map`.
    source_size : callable, optional
        The source basis size for a target basis size; None: square maps.

    Returns
    -------
    (k_final, k_final) float64, or (source_size(k_final), k_final) with ``source_size``
    """
    c = np.asarray(fmap, dtype=np.float64)
    if source_size is None:
        if c.shape[0] != c.shape[1]:
            raise FunctionalMapError(f"zoomout starts from a square functional map, got {c.shape}")
        if k_final > min(phi_a.shape[1], phi_b.shape[1]):
            raise FunctionalMapError(
                f"k_final={k_final} exceeds the bases ({phi_a.shape[1]}, {phi_b.shape[1]} columns)"
            )
    elif k_final > phi_b.shape[1]:
        raise FunctionalMapError(f"k_final={k_final} exceeds the target basis ({phi_b.shape[1]} columns)")
    k = c.shape[1]
    while k < k_final:
        k = min(k + max(int(step), 1), k_final)
        ka = k if source_size is None else source_size(k)
        t = pointwise_map(c, phi_a, phi_b, adjoint)
        c = functional_map_from_pointwise(phi_a[:, :ka], phi_b[t, :k], weights)
    return c


def sample_spacing(points: NDArray[np.float64], samples: NDArray[np.int64]) -> float:
    """The spacing of evenly spread samples: the median distance (3-D) from each to its nearest
    other sample, about ``sqrt(area / s)`` for ``s`` samples (no area needed).

    Parameters
    ----------
    points : (n, 3) float64
    samples : (s,) int64
        s >= 2.

    Returns
    -------
    float
    """
    pts = np.asarray(points, dtype=np.float64)[np.asarray(samples, dtype=np.int64)]
    if pts.shape[0] < 2:
        raise FunctionalMapError(f"a sample spacing needs >= 2 samples, got {pts.shape[0]}")
    return float(np.median(cKDTree(pts).query(pts, k=2)[0][:, 1]))


def uncovered_share(target_points: NDArray[np.float64], target_samples: NDArray[np.int64],
                    images: NDArray[np.int64], spacing: float | None = None) -> float:
    """Share of the target samples that no image of the map comes near: how far a map is from
    onto. A region sent onto its twin leaves the twin's own image region uncovered.

    A target sample is covered when an image lies within one sample spacing of it (3-D,
    :func:`sample_spacing`).

    Parameters
    ----------
    target_points : (nb, 3) float64
    target_samples : (s,) int64
        Evenly spread target vertices (:func:`grid_sample`), s >= 2.
    images : (q,) int64
        Target vertices the map reaches (for instance the images of the source samples).
    spacing : float, optional
        :func:`sample_spacing` of the target samples, to judge several maps without
        recomputing it.

    Returns
    -------
    float
        In [0, 1].
    """
    pts = np.asarray(target_points, dtype=np.float64)
    smp = np.asarray(target_samples, dtype=np.int64)
    img = np.asarray(images, dtype=np.int64)
    if smp.size < 2 or img.size == 0:
        raise FunctionalMapError(f"uncovered_share needs >= 2 target samples and >= 1 image, got {smp.size} and {img.size}")
    if spacing is None:
        spacing = sample_spacing(pts, smp)
    dist, _ = cKDTree(pts[np.unique(img)]).query(pts[smp])
    return float(np.mean(dist > spacing))
