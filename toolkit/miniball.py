"""The smallest sphere enclosing a set of 3-D points (Welzl 1991), used by Algorithm 1.

The decomposition tree bounds each region's growth by the smallest sphere that encloses the
region's keypoints (``GetMin3DSphere`` in Algorithm 1, line 20). The sets are small (at most a
few hundred keypoints): the points are reduced to their convex hull's vertices (scipy's
Qhull), shuffled with a fixed seed, and fed to Welzl's algorithm in Gaertner's move-to-front
form (recursion only on the support set, so at most 4 deep), with closed-form support
spheres in plain floats. Expected linear time, exact up to floating point, deterministic.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError

from .errors import InvalidMeshError

__all__ = ["smallest_enclosing_sphere", "circumsphere"]

log = logging.getLogger(__name__)

_SEED = 20110901
"""Seed of the shuffle (fixed, so that the result never depends on a global random state)."""

_REL_TOL = 1e-10
"""A point counts as inside a ball if its distance exceeds the radius by at most this
fraction of the point set's extent (guards against round-off in the support-point loops)."""


def circumsphere(support: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """Smallest sphere with all ``support`` points on its surface.

    For 1 point it is the point itself (radius 0), for 2 the sphere on their segment as a
    diameter, for 3 the circumcircle's sphere (centre in their plane), for 4 the
    circumsphere. The centre is sought in the affine hull of the points, so the answer is the
    smallest such sphere; degenerate (collinear, coplanar) sets are solved in the least-squares
    sense.

    Parameters
    ----------
    support : (s, 3) array_like of float, 1 <= s <= 4

    Returns
    -------
    center : (3,) float64
    radius : float
    """
    p = np.asarray(support, dtype=np.float64)
    p0 = p[0]
    a = p[1:] - p0                                   # (s-1, 3)
    if a.shape[0] == 0:
        return p0.copy(), 0.0
    # centre = p0 + a.T @ lam with |c - p_i|^2 = |c - p0|^2  <=>  2 (a a^T) lam = |a_i|^2
    if a.shape[0] == 1:
        center = p0 + 0.5 * a[0]
        return center, float(0.5 * np.sqrt(a[0] @ a[0]))
    gram = 2.0 * (a @ a.T)                           # (s-1, s-1)
    rhs = np.einsum("ij,ij->i", a, a)                # (s-1,)
    scale = np.trace(gram) / gram.shape[0]
    if abs(np.linalg.det(gram)) > 1e-10 * scale ** gram.shape[0]:
        lam = np.linalg.solve(gram, rhs)
    else:                                            # collinear / coplanar support points
        lam = np.linalg.lstsq(gram, rhs, rcond=None)[0]
    center = p0 + a.T @ lam
    radius = float(np.max(np.linalg.norm(p - center, axis=1)))
    return center, radius


Vec = tuple[float, ...]  # a point (x, y, z)


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _support_ball(support: list[Vec]) -> tuple[Vec, float]:
    """Smallest ball with the 1-4 ``support`` points on its surface (closed forms in plain
    floats: the loops call this often, numpy's per-call overhead would dominate)."""
    p0 = support[0]
    if len(support) == 1:
        return p0, 0.0
    if len(support) == 2:
        q = support[1]
        c = ((p0[0] + q[0]) / 2, (p0[1] + q[1]) / 2, (p0[2] + q[2]) / 2)
        return c, 0.5 * _dot(_sub(q, p0), _sub(q, p0)) ** 0.5
    a, b = _sub(support[1], p0), _sub(support[2], p0)
    aa, bb = _dot(a, a), _dot(b, b)
    axb = _cross(a, b)
    scale = max(aa, bb, 1e-300)
    if len(support) == 3:
        den = 2.0 * _dot(axb, axb)
        if den > 1e-20 * scale * scale:
            u = _cross((bb * a[0] - aa * b[0], bb * a[1] - aa * b[1], bb * a[2] - aa * b[2]), axb)
            off = (-u[0] / den, -u[1] / den, -u[2] / den)
            return (p0[0] + off[0], p0[1] + off[1], p0[2] + off[2]), _dot(off, off) ** 0.5
    else:
        c3 = _sub(support[3], p0)
        cc = _dot(c3, c3)
        det = 2.0 * _dot(c3, axb)
        if abs(det) > 1e-10 * scale ** 1.5:
            bxc, cxa = _cross(b, c3), _cross(c3, a)
            off4 = tuple((aa * bxc[i] + bb * cxa[i] + cc * axb[i]) / det for i in range(3))
            return (p0[0] + off4[0], p0[1] + off4[1], p0[2] + off4[2]), _dot(off4, off4) ** 0.5
    # collinear or coplanar support: least squares in the affine hull
    centre, r = circumsphere(np.asarray(support))
    return (float(centre[0]), float(centre[1]), float(centre[2])), r


def _mtf_ball(pts: list[Vec], end: int, support: list[Vec], tol: float) -> tuple[Vec, float]:
    """Welzl's move-to-front recursion (Gaertner 1999): the smallest ball of ``pts[:end]``
    with ``support`` on its surface; reorders ``pts`` in place (recursion depth <= 4)."""
    if support:
        center, radius = _support_ball(support)
    else:
        center, radius = pts[0], 0.0
    if len(support) == 4:
        return center, radius
    i = 0
    while i < end:
        q = pts[i]
        d = _sub(q, center)
        if _dot(d, d) > (radius + tol) ** 2:
            center, radius = _mtf_ball(pts, i, support + [q], tol)
            pts.insert(0, pts.pop(i))                 # move to front
        i += 1
    return center, radius


def _check_points(points: ArrayLike) -> NDArray[np.float64]:
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidMeshError(f"points must be an array of numbers, got {exc}") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidMeshError(f"points must have shape (p, 3), got {p.shape}")
    if p.shape[0] == 0:
        raise InvalidMeshError("points must hold at least one point, got an empty (0, 3) array")
    if not np.all(np.isfinite(p)):
        raise InvalidMeshError("points must be finite, got NaN or infinity")
    return p


def smallest_enclosing_sphere(points: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """The smallest sphere that encloses ``points`` (Welzl's algorithm).

    Parameters
    ----------
    points : (p, 3) array_like of float
        The points; not modified. Duplicates are allowed.

    Returns
    -------
    center : (3,) float64
        Centre of the sphere.
    radius : float
        Its radius; every point lies within ``radius`` of ``center`` (up to round-off).

    Raises
    ------
    InvalidMeshError
        If ``points`` is not a non-empty, finite (p, 3) array.

    Notes
    -----
    The points are visited in a shuffled order drawn with a fixed seed, so the call is
    deterministic; the sphere itself is unique, so any order gives the same sphere up to
    floating point.

    Examples
    --------
    >>> c, r = smallest_enclosing_sphere([[0, 0, 0], [2, 0, 0]])
    >>> c.tolist(), r
    ([1.0, 0.0, 0.0], 1.0)
    """
    p = _check_points(points)
    p = np.unique(p, axis=0)                         # duplicates only slow the loops down
    if p.shape[0] > 12:
        # the enclosing ball of a set is that of its convex hull's vertices
        try:
            p = p[np.sort(ConvexHull(p).vertices)]
        except QhullError:                           # flat or degenerate set: use all points
            pass
    n = p.shape[0]
    p = p[np.random.default_rng(_SEED).permutation(n)]
    extent = float(np.ptp(p, axis=0).max()) if n > 1 else 0.0
    tol = _REL_TOL * max(extent, 1e-300)
    pts = [tuple(map(float, q)) for q in p]
    center_t, radius = _mtf_ball(pts, len(pts), [], tol)
    center = np.asarray(center_t, dtype=np.float64)
    # round-off safety: the radius covers every point exactly
    radius = float(np.max(np.linalg.norm(p - center, axis=1)))
    return center, radius
