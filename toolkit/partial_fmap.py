"""Functional maps from a part to a whole: the slanted map (Rodola et al. 2017), pure numerics.

When the source is a part of the target keeping a share ``f = area_a / area_b`` of its area
(both in one unit), Weyl's law (``lambda_i ~ 4 pi i / area``) says the first ``kb`` target
eigenfunctions span the frequencies of only the first ``ka ~ f kb`` source ones: the
functional map ``C`` (``ka x kb``, pulling target functions back to the source,
``Phi_a C ~ Pi_T Phi_b``) is *slanted*, its non-zero band running from ``(0, 0)`` to
``(f kb, kb)``, of rank about ``f kb`` (Rodola et al., "Partial functional correspondence",
2017, Sec. 4). A square ``k x k`` map, as ZoomOut grows it for whole shapes, forces ``k``
source functions onto ``k`` target ones and so spreads the part over the whole target.

Here the map stays rectangular: the landmark fit and every ZoomOut step use ``kb`` target and
``ka = round(f kb)`` source eigenfunctions (:func:`slanted_size`); diffusion times and
eigenvalues of the source are carried to the target's unit-area units (the pipeline scales
each working mesh to unit area, so a part's eigenvalues are ``f`` times the whole's at one
physical frequency). Points are read in the adjoint form of :mod:`hiercorr.fmap`: a target
vertex on the missing part has ``C phi_b`` near zero (its functions pull back to almost
nothing on the part), so it is not a near neighbour of any source row.

:func:`landmark_distance_map` is the alternative the measurements chose for partial mode
(docs/paper-reading.md, "Issue 15, partial shapes (fourth session)"): each source vertex goes
to the target vertex whose distances to the seed's target landmarks best match its own
distances to the source landmarks. A part keeps the distances of the whole wherever shortest
paths do not cross the missing region, so the map cannot wander onto the missing part the way
a spectral map (whose basis a cut changes globally) does. Far from a compact set of landmarks
the distance profiles of a ring of vertices look alike; :func:`round_trip_landmarks` picks
more landmarks where the map is sure of itself (a vertex sent there and back comes home),
spread as far from the others as it can, for a second map.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from .errors import FunctionalMapError
from .fmap import fit_functional_map, landmark_coefficients, nearest_rows, zoomout

__all__ = ["slanted_size", "slanted_landmark_map", "slanted_zoomout", "landmark_distance_map", "round_trip_landmarks",
           "GROW_SPACING"]

log = logging.getLogger(__name__)


def slanted_size(kb: int, ratio: float, ka_max: int) -> int:
    """Source basis size for ``kb`` target functions: ``round(ratio kb)``, in [2, ka_max].

    Parameters
    ----------
    kb : int
        Target basis size.
    ratio : float
        ``area_a / area_b`` in (0, 1].
    ka_max : int
        Eigenpairs available on the source.

    Returns
    -------
    int
    """
    if not 0.0 < ratio <= 1.0:
        raise FunctionalMapError(f"the area ratio must be in (0, 1], got {ratio!r}")
    return int(min(max(2, round(ratio * kb)), ka_max))


def slanted_landmark_map(eval_a: NDArray[np.float64], rows_a: NDArray[np.float64],
                         eval_b: NDArray[np.float64], rows_b: NDArray[np.float64], *, ratio: float,
                         times: NDArray[np.float64], w_lap: float) -> NDArray[np.float64]:
    """A ``ka x kb`` functional map fitted to landmark heat kernels (ka, kb from the inputs).

    Parameters
    ----------
    eval_a : (ka,) float64
        Source eigenvalues (unit-area units of the source).
    rows_a : (p, ka) float64
        Source basis at the p source landmarks.
    eval_b : (kb,) float64
    rows_b : (p, kb) float64
        Target basis at the corresponding target landmarks.
    ratio : float
        ``area_a / area_b``: source times are ``times / ratio``, source eigenvalues are
        divided by ``ratio`` for Laplacian commutativity (the target's units).
    times : (t,) float64
        Diffusion times in the target's units.
    w_lap : float
        Weight of Laplacian commutativity (:func:`hiercorr.fmap.fit_functional_map`).

    Returns
    -------
    (ka, kb) float64
    """
    if rows_a.shape[0] != rows_b.shape[0] or rows_a.shape[0] == 0:
        raise FunctionalMapError(f"landmark rows must pair up and be non-empty, got {rows_a.shape} and {rows_b.shape}")
    lam_a = np.asarray(eval_a, dtype=np.float64) / ratio
    t = np.asarray(times, dtype=np.float64)
    desc_a = landmark_coefficients(lam_a, rows_a, t)   # exp(-t (lam_a / f)) = exp(-(t / f) lam_a)
    desc_b = landmark_coefficients(eval_b, rows_b, t)
    return fit_functional_map(desc_a, desc_b, lam_a, eval_b, w_lap)


def slanted_zoomout(fmap: NDArray[np.float64], phi_a: NDArray[np.float64], phi_b: NDArray[np.float64], *,
                    ratio: float, kb_final: int, step: int) -> NDArray[np.float64]:
    """ZoomOut with a slanted map: ``kb`` grows by ``step`` to ``kb_final``, ``ka`` follows as
    :func:`slanted_size`.

    Parameters
    ----------
    fmap : (ka0, kb0) float64
    phi_a : (sa, >=ka_final) float64
        Source basis at the source samples.
    phi_b : (sb, >=kb_final) float64
        Target basis at the target samples.
    ratio : float
    kb_final : int
    step : int

    Returns
    -------
    (ka_final, kb_final) float64
    """
    if kb_final > phi_b.shape[1]:
        raise FunctionalMapError(f"kb_final={kb_final} exceeds the target basis ({phi_b.shape[1]} columns)")
    ka_max = phi_a.shape[1]
    c = zoomout(fmap, phi_a, phi_b, kb_final, step, source_size=lambda kb: slanted_size(kb, ratio, ka_max))
    log.debug("slanted ZoomOut: %d x %d (area ratio %.3f)", c.shape[0], c.shape[1], ratio)
    return c


def landmark_distance_map(dist_a: NDArray[np.float64], dist_b: NDArray[np.float64]) -> NDArray[np.int64]:
    """Each source vertex to the target vertex of the nearest landmark-distance profile (L2).

    Parameters
    ----------
    dist_a : (m, na) float64
        Distances from the m source landmarks to every source vertex, in the target's units.
    dist_b : (m, nb) float64
        Distances from the m corresponding target landmarks to every target vertex.

    Returns
    -------
    (na,) int64
        Target vertices.

    Raises
    ------
    FunctionalMapError
        If the landmark counts differ, there are none, or a distance is not finite.
    """
    a = np.asarray(dist_a, dtype=np.float64)
    b = np.asarray(dist_b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[0] != b.shape[0] or a.shape[0] == 0:
        raise FunctionalMapError(f"landmark distances must be (m, na) and (m, nb) with m >= 1, got {a.shape} and {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise FunctionalMapError("landmark distances must be finite (is each mesh connected?)")
    return nearest_rows(a.T.astype(np.float32), b.T.astype(np.float32))


GROW_SPACING = 0.05
"""The least distance (unit-area units) a landmark added by :func:`round_trip_landmarks` keeps
from the landmarks before it: closer ones add no new direction to the profiles. Not varied."""


def round_trip_landmarks(dist_a: NDArray[np.float64], dist_b: NDArray[np.float64], vertices_a: NDArray[np.float64],
                         n_new: int, tolerance: float, scale: float = 1.0) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """New landmark pairs from a landmark-distance map that is sure of itself.

    The map of :func:`landmark_distance_map` is run both ways; a source vertex whose image is
    sent back within ``tolerance`` of it (Euclidean, the source's units) is a candidate, and up
    to ``n_new`` candidates are taken by farthest-point sampling from the landmarks (their
    distance read from ``dist_a``), none closer than :data:`GROW_SPACING` to one before.

    Parameters
    ----------
    dist_a : (m, na) float64
        Distances from the source landmarks to every source vertex, in the target's units.
    dist_b : (m, nb) float64
        Distances from the corresponding target landmarks to every target vertex.
    vertices_a : (na, 3) float64
        Source vertex positions (the units of ``tolerance`` and of ``dist_a / scale``).
    n_new : int
        At most this many new pairs.
    tolerance : float
        Largest round-trip distance of a candidate.
    scale : float
        ``dist_a`` is in the source's units times this (the area ratio's square root).

    Returns
    -------
    source, target : (k,) int64
        The new pairs, k <= n_new (source vertex, its image), in the order they were picked.
    """
    a, b = np.asarray(dist_a, dtype=np.float32), np.asarray(dist_b, dtype=np.float32)
    va = np.asarray(vertices_a, dtype=np.float64)
    fwd = nearest_rows(a.T, b.T)
    back = nearest_rows(b.T, a.T)
    ok = np.flatnonzero(np.linalg.norm(va - va[back[fwd]], axis=1) < tolerance)
    picks: list[int] = []
    if ok.size:
        gap = np.asarray(dist_a, dtype=np.float64)[:, ok].min(axis=0) / scale
        for _ in range(max(int(n_new), 0)):
            i = int(np.argmax(gap))  # the first of equal gaps: deterministic
            if gap[i] <= GROW_SPACING:
                break
            picks.append(int(ok[i]))
            gap = np.minimum(gap, np.linalg.norm(va[ok] - va[ok[i]], axis=1))
    src = np.asarray(picks, dtype=np.int64)
    return src, fwd[src].astype(np.int64)

