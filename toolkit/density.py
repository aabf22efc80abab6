"""The keypoint density filter of the paper (Eq. 1) and the cut-off rule the project uses.

``density(v) = mean(D_n^v) / mean(D_3^v)``: the mean geodesic distance from keypoint ``v`` to
all other keypoints over the mean distance to its 3 nearest. Grouped keypoints score high,
isolated ones score near 1.

The paper drops keypoints with density below 30. That value cannot hold for 100 keypoints
on a unit-area shape: if ``k`` points are spread evenly, the 3 nearest lie about
``sqrt(1 / k)`` apart while the mean distance is a fixed fraction of the shape's size, so the
density of an even spread grows like ``sqrt(k)`` (medians 9.3-11.4 measured on TOSCA at k = 100) and a cut-off of 30
removes nearly every keypoint. :func:`density_cutoff` replaces it with a rule relative to the
keypoints' own median density (0.5 x median by default); see its docstring for the
measurements that chose it. The absolute cut-off stays available (``cutoff=30``).
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError, TooFewKeypointsError
from .validation import check_distance_matrix

__all__ = [
    "keypoint_density",
    "density_filter",
    "density_cutoff",
    "PAPER_CUTOFF",
    "RELATIVE_CUTOFF",
    "DENSITY_PER_SQRT_K",
]

log = logging.getLogger(__name__)

PAPER_CUTOFF = 30.0
"""The paper's absolute cut-off (Section 3.1); keeps almost nothing at k = 100, see module doc."""

RELATIVE_CUTOFF = 0.5
"""Default of :func:`density_cutoff`: a keypoint is dropped below this share of the median density."""

DENSITY_PER_SQRT_K = 1.06
"""Median density / sqrt(k) of Harris 3D keypoints, measured on TOSCA at k = 100 (see
:func:`density_cutoff`)."""

N_NEAREST = 3
"""The ``p`` of ``D_p`` in the denominator of Eq. 1."""


def _check_distances(distances: ArrayLike) -> NDArray[np.float64]:
    d = check_distance_matrix(distances, "the keypoint distances of Eq. 1", allow_inf=True, symmetric=False)
    if d.shape[0] < N_NEAREST + 1:
        raise TooFewKeypointsError(
            f"the density of Eq. 1 needs at least {N_NEAREST + 1} keypoints, got {d.shape[0]}"
        )
    return d


def keypoint_density(distances: ArrayLike) -> NDArray[np.float64]:
    """Density of each keypoint (Eq. 1).

    Parameters
    ----------
    distances : (k, k) array_like of float
        Geodesic distances among the keypoints; the diagonal is ignored; ``inf`` (another
        component) is allowed. Symmetrised as ``(D + D.T) / 2`` first. Not modified.

    Returns
    -------
    (k,) float64
        Mean distance to the other keypoints over the mean distance to the 3 nearest; 1 is
        the lowest value when all distances are finite. Infinite distances (keypoints in
        another component) are left out of the numerator; a keypoint that reaches fewer
        than 3 others gets 0 (it is isolated), one that coincides with its 3 nearest
        (zero denominator) gets ``inf``.

    Raises
    ------
    TooFewKeypointsError
        With fewer than 4 keypoints.
    HiercorrError
        If ``distances`` is not square or holds NaN or negative values.
    """
    d = _check_distances(distances)
    k = d.shape[0]
    d = 0.5 * (d + d.T)
    off = ~np.eye(k, dtype=bool)
    others = d[off].reshape(k, k - 1)
    finite = np.isfinite(others)
    n_finite = finite.sum(axis=1)
    mean_all = np.where(finite, others, 0.0).sum(axis=1) / np.maximum(n_finite, 1)
    nearest = np.partition(others, N_NEAREST - 1, axis=1)[:, :N_NEAREST]
    mean_near = nearest.mean(axis=1)  # inf when fewer than 3 others are reachable
    out = np.full(k, np.inf)
    pos = mean_near > 0
    out[pos] = mean_all[pos] / mean_near[pos]  # x / inf = 0: cut off from the others
    return out


def density_cutoff(k: int, densities: ArrayLike | None = None,
                   relative: float = RELATIVE_CUTOFF) -> float:
    """The density cut-off for ``k`` keypoints: ``relative`` x their typical density.

    The typical density is the median of ``densities`` when they are given, else the model
    ``DENSITY_PER_SQRT_K x sqrt(k)``. The density of ``k`` keypoints grows like ``sqrt(k)``
    (their 3 nearest lie about ``1 / sqrt(k)`` apart on a unit-area shape while the mean
    distance is a property of the shape), so an absolute number such as the paper's 30 only
    suits one keypoint count; a share of the typical density scales with it.

    Measured (``benchmarks/bench_keypoints.py --density``; 23 TOSCA shapes simplified to about
    10,000 vertices, unit area, 100 Harris 3D keypoints with the default spacing 0.03,
    heat-method geodesics): median densities 9.3-11.4 (mean 10.55, so
    ``DENSITY_PER_SQRT_K = 1.06``), the largest single density 31.8; the paper's 30 keeps
    **0.2 %** of the keypoints (nothing on 20 of 23 shapes). The cut-off 0.5 x median keeps
    89-98 % (mean 95.2 %), dropping the keypoints whose 3-nearest distance is about twice the
    typical one; 1/3 x median keeps 97-100 % (mean 99.0 %). With the earlier spacing 0.05
    the medians were 5.5-7.2 and 0.5 x median kept 98.7 %; on 6 shapes with k = 25, 50, 100,
    200 the median grew from about 4 to about 10 (median / sqrt(k) between 0.57 and 1.2),
    and 0.5 x median kept 75-100 %.

    Parameters
    ----------
    k : int
        Number of keypoints, ``k >= 4``.
    densities : (k,) array_like of float, optional
        Densities from :func:`keypoint_density`; non-finite values are ignored.
    relative : float
        Share of the typical density, in (0, 1].

    Returns
    -------
    float
        The cut-off.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < N_NEAREST + 1:
        raise InvalidInputError(f"k must be an int >= {N_NEAREST + 1}, got {k!r}")
    if isinstance(relative, bool) or not isinstance(relative, (int, float)) or not 0.0 < relative <= 1.0:
        raise InvalidInputError(f"relative must be a float in (0, 1], got {relative!r}")
    if densities is None:
        return float(relative * DENSITY_PER_SQRT_K * np.sqrt(k))
    dens = np.asarray(densities, dtype=np.float64)
    if dens.shape != (k,):
        raise InvalidInputError(f"densities must have shape ({k},), got {dens.shape}")
    finite = dens[np.isfinite(dens)]
    if finite.size == 0:
        return 0.0
    return float(relative * np.median(finite))


def density_filter(distances: ArrayLike, cutoff: float | None = None,
                   relative: float = RELATIVE_CUTOFF) -> NDArray[np.bool_]:
    """Keep mask of the density filter: keypoints whose density is at least the cut-off.

    Parameters
    ----------
    distances : (k, k) array_like of float
        Geodesic distances among the keypoints (see :func:`keypoint_density`).
    cutoff : float, optional
        An absolute cut-off (the paper's is :data:`PAPER_CUTOFF` = 30). When omitted, the
        cut-off is :func:`density_cutoff` with ``relative``.
    relative : float
        Share of the median density used when ``cutoff`` is omitted.

    Returns
    -------
    (k,) bool
        True for keypoints that are kept.
    """
    dens = keypoint_density(distances)
    if cutoff is None:
        cut = density_cutoff(dens.size, dens, relative)
    else:
        if not (isinstance(cutoff, (int, float)) and not isinstance(cutoff, bool) and np.isfinite(cutoff)):
            raise InvalidInputError(f"cutoff must be a finite number, got {cutoff!r}")
        cut = float(cutoff)
    keep = dens >= cut
    log.debug("density filter: cut-off %.3g keeps %d of %d keypoints", cut, int(keep.sum()), keep.size)
    return keep
