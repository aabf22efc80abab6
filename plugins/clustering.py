"""Keypoint clusterers (plugin kind "clusterer"): one level of the decomposition tree.

Two built-ins:

``adaptive_medoid``
    The paper's medoid-based adaptive clustering (Section 3.2; docs/paper-reading.md, "clustering"), with
    thresholds that shrink with the region's area.
``kmedoids``
    Plain alternating k-medoids with farthest-point initialisation, the number of clusters
    chosen by the silhouette score. It ignores the area ratio; it is here mainly to show that
    the clusterer is swappable.

Both take the (k, k) matrix of geodesic distances among a node's keypoints, divided by
sqrt(area of the whole shape), and return disjoint clusters as sorted int64 index arrays
into that matrix. Keypoints in no cluster are dropped from the level.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hiercorr.decomposition import cluster_medoid as medoid  # Eq. 6, one implementation in the core
from hiercorr.errors import InvalidInputError
from hiercorr.hookspecs import Register, hookimpl
from hiercorr.params import check_bool, check_choice, check_float, check_int
from hiercorr.validation import check_distance_matrix

__all__ = [
    "AdaptiveMedoid",
    "KMedoids",
    "adaptive_thresholds",
    "adaptive_medoid_clustering",
    "density_order",
    "farthest_order",
    "visit_order",
    "VISIT_ORDERS",
    "medoid",
    "kmedoids_clustering",
    "silhouette_score",
    "check_distances",
]

log = logging.getLogger(__name__)


# -- shared helpers ------------------------------------------------------------------------------
def check_distances(distances: ArrayLike, owner: str = "clusterer") -> NDArray[np.float64]:
    """Validate a distance matrix and return it as a float64 array (no copy if possible).

    Parameters
    ----------
    distances : (k, k) array_like of float
        Symmetric, finite, non-negative.
    owner : str
        Who asks (named in the error message).

    Raises
    ------
    InvalidInputError
        If the matrix is not square, not finite, negative somewhere or not symmetric
        (:func:`hiercorr.validation.check_distance_matrix`).
    """
    return check_distance_matrix(distances, f"{owner}: distances")


def _check_area_ratio(owner: str, area_ratio: float) -> float:
    ok = isinstance(area_ratio, (int, float, np.floating)) and not isinstance(area_ratio, bool)
    if not ok or not np.isfinite(area_ratio) or area_ratio <= 0:
        raise InvalidInputError(f"{owner}: area_ratio must be a finite float > 0, got {area_ratio!r}")
    return float(area_ratio)


def _sort_clusters(clusters: list[NDArray[np.int64]], rank: NDArray[np.int64]) -> list[NDArray[np.int64]]:
    """Sort each cluster's indices, and the clusters by size (largest first), then by the
    ``rank`` of their best-ranked member (ranks do not depend on the caller's order)."""
    out = [np.sort(np.asarray(c, dtype=np.int64)) for c in clusters]
    out.sort(key=lambda c: (-c.size, int(rank[c].min())))
    return out


# -- adaptive medoid clustering ------------------------------------------------------------------
def adaptive_thresholds(area_ratio: float, r0: float = 0.4, width: float = 0.5,
                        s_factor: float = 2.0) -> tuple[float, float]:
    """The intra- and inter-cluster thresholds (R, S) of Section 3.2.

    ``R = r0 exp(-(area_ratio - 1)^2 / width)`` and ``S = s_factor R``, both in units of
    sqrt(area of the whole shape) (docs/paper-reading.md, "clustering").

    Parameters
    ----------
    area_ratio : float
        Area of the node's region over the area of the whole shape.
    r0, width, s_factor : float

    Returns
    -------
    (R, S) : tuple of float
    """
    r = r0 * float(np.exp(-((area_ratio - 1.0) ** 2) / width))
    return r, s_factor * r


def density_order(distances: NDArray[np.float64], radius: float) -> NDArray[np.int64]:
    """Keypoints by decreasing local density: most neighbours within ``radius`` first.

    Ties in the count go to the keypoint whose neighbours within ``radius`` are closer
    (smaller mean distance), then to the lower index. The order depends only on the
    distances, not on how the caller numbered the keypoints (except for exact ties in both).

    Parameters
    ----------
    distances : (k, k) float64
    radius : float

    Returns
    -------
    (k,) int64
        A permutation of ``range(k)``.
    """
    near = distances <= radius                                  # (k, k), diagonal included
    count = near.sum(axis=1)
    spread = np.where(near, distances, 0.0).sum(axis=1) / count  # mean distance to neighbours
    return np.lexsort((np.arange(distances.shape[0]), spread, -count)).astype(np.int64)


def farthest_order(distances: NDArray[np.float64]) -> NDArray[np.int64]:
    """Keypoints in farthest-point order, starting from the most peripheral one.

    The first keypoint is the one with the largest sum of distances to all others; each next
    one is the unvisited keypoint farthest from all visited ones (largest distance to its
    nearest visited keypoint). Ties go to the lower index, so the order depends only on the
    distances, not on the caller's numbering (except for exact ties).

    Parameters
    ----------
    distances : (k, k) float64

    Returns
    -------
    (k,) int64
        A permutation of ``range(k)``.
    """
    k = distances.shape[0]
    order = np.empty(k, dtype=np.int64)
    if k == 0:
        return order
    order[0] = int(np.argmax(distances.sum(axis=1)))
    visited = np.zeros(k, dtype=bool)
    visited[order[0]] = True
    nearest = distances[order[0]].copy()
    for t in range(1, k):
        nxt = int(np.argmax(np.where(visited, -np.inf, nearest)))
        order[t] = nxt
        visited[nxt] = True
        np.minimum(nearest, distances[nxt], out=nearest)
    return order


_ORDERS: dict[str, Callable[[NDArray[np.float64], float], NDArray[np.int64]]] = {
    "farthest": lambda d, r: farthest_order(d),
    "density": density_order,
    "index": lambda d, r: np.arange(d.shape[0], dtype=np.int64),
}

VISIT_ORDERS: tuple[str, ...] = tuple(_ORDERS)
"""Orders in which :func:`adaptive_medoid_clustering` may visit the keypoints:
``"farthest"`` (:func:`farthest_order`, the default), ``"density"`` (:func:`density_order`
with radius R) and ``"index"`` (the caller's order 0..k-1, which makes the result depend on
how the keypoints are numbered)."""


def visit_order(distances: NDArray[np.float64], kind: str, radius: float) -> NDArray[np.int64]:
    """The visiting order ``kind`` (one of :data:`VISIT_ORDERS`) of the k keypoints.

    Parameters
    ----------
    distances : (k, k) float64
    kind : str
    radius : float
        Neighbourhood radius of the ``"density"`` order (R).

    Returns
    -------
    (k,) int64
        A permutation of ``range(k)``.
    """
    return _ORDERS[kind](distances, radius)


def adaptive_medoid_clustering(distances: NDArray[np.float64], area_ratio: float, *,
                               r0: float = 0.4, width: float = 0.5, s_factor: float = 2.0,
                               n_passes: int = 10, min_cluster_size: int = 10,
                               order: str = "farthest", drop_each_pass: bool = False,
                               assign_leftovers: bool = False) -> list[NDArray[np.int64]]:
    """The paper's adaptive medoid clustering (Section 3.2, docs/paper-reading.md, "clustering").

    Each pass visits the keypoints in the given ``order``. A keypoint within R of the nearest
    medoid joins that medoid's cluster; one farther than S from every medoid starts a new
    cluster and is its medoid; one in between stays unassigned this pass. After each pass
    every cluster's medoid is recomputed by Eq. 6, and the next pass starts from these
    medoids with empty clusters. After the last pass, clusters with fewer than
    ``min_cluster_size`` keypoints are dropped (with ``drop_each_pass``, also after every
    pass, medoid and all).

    Parameters
    ----------
    distances : (k, k) float64
        Symmetric geodesic distances divided by sqrt(area of the whole shape).
    area_ratio : float
        Region area over shape area (1 at the root).
    r0, width, s_factor : float
        Threshold parameters, see :func:`adaptive_thresholds`.
    n_passes : int
        Assignment/update passes.
    min_cluster_size : int
        Clusters with fewer keypoints are dropped.
    order : str
        Visiting order, one of :data:`VISIT_ORDERS`.
    drop_each_pass : bool
        Drop small clusters after every pass instead of only after the last.
    assign_leftovers : bool
        After the last pass, a keypoint in no kept cluster joins the cluster of its nearest
        medoid if that medoid is within S (the paper leaves it out of the level; this keeps it
        matchable while still dropping isolated keypoints).

    Returns
    -------
    list of (c,) int64
        Disjoint clusters, each sorted; largest first, ties by the visiting rank of their
        first-visited member.

    Notes
    -----
    Why farthest-first and drop-at-the-end (measured on TOSCA and TOPKIDS, 100 keypoints):
    visiting the densest keypoints first puts the first medoid in the middle of the shape;
    its R-ball takes the core and most of the rest falls in the unassigned band between R
    and S, so the root often gets a single cluster (a leaf) and loses ~45% of its keypoints.
    Farthest-first seeds medoids at the extremities, mutually far apart, and the Eq. 6
    updates pull them inward. Dropping small clusters after every pass kills those seeds
    before their medoids can move (an extremity seed has fewer than 10 keypoints at first),
    and the same seeds are re-created every pass; dropping at the end lets them grow.

    The pass loop is sequential by nature (each keypoint's decision depends on the clusters
    opened before it), so it runs in Python over the k keypoints (k ~ 100), with numpy for
    the distances to the medoids.
    """
    d = distances
    k = d.shape[0]
    if k == 0:
        return []
    r, s = adaptive_thresholds(area_ratio, r0, width, s_factor)
    visit = visit_order(d, order, r)
    rank = np.empty(k, dtype=np.int64)
    rank[visit] = np.arange(k)
    keep_during = min_cluster_size if drop_each_pass else 1
    medoids: list[int] = []
    labels = np.full(k, -1, dtype=np.int64)
    for _ in range(n_passes):
        labels = np.full(k, -1, dtype=np.int64)
        # distance to, and index of, the nearest medoid so far; updated when one is opened
        if medoids:
            to_med = d[:, medoids]
            near_j = np.argmin(to_med, axis=1)
            near_d = to_med[np.arange(k), near_j]
        else:
            near_j = np.full(k, -1, dtype=np.int64)
            near_d = np.full(k, np.inf)
        for i in visit:
            nearest = near_d[i]
            if nearest <= r:
                labels[i] = near_j[i]
            elif nearest > s:
                medoids.append(int(i))
                labels[i] = len(medoids) - 1
                closer = d[i] < near_d                # ties keep the older medoid
                near_d = np.where(closer, d[i], near_d)
                near_j = np.where(closer, len(medoids) - 1, near_j)
        medoids = [medoid(d, members) for members in
                   (np.flatnonzero(labels == c) for c in range(len(medoids)))
                   if members.size >= keep_during]
    clusters = [np.flatnonzero(labels == c) for c in range(int(labels.max()) + 1)]
    clusters = [c for c in clusters if c.size >= min_cluster_size]
    if assign_leftovers and clusters:
        clusters = _assign_leftovers(d, clusters, s)
    log.debug("adaptive_medoid: R=%.4g S=%.4g, %d keypoints -> %d clusters %s, %d unclustered",
              r, s, k, len(clusters), [c.size for c in clusters],
              k - sum(c.size for c in clusters))
    return _sort_clusters(clusters, rank)


def _assign_leftovers(d: NDArray[np.float64], clusters: list[NDArray[np.int64]],
                      s: float) -> list[NDArray[np.int64]]:
    """Add each unclustered keypoint within ``s`` of a cluster medoid to the nearest one."""
    k = d.shape[0]
    labels = np.full(k, -1, dtype=np.int64)
    for c, members in enumerate(clusters):
        labels[members] = c
    meds = np.array([medoid(d, members) for members in clusters], dtype=np.int64)
    free = np.flatnonzero(labels < 0)
    if free.size:
        to_med = d[np.ix_(free, meds)]
        near = np.argmin(to_med, axis=1)
        ok = to_med[np.arange(free.size), near] <= s
        labels[free[ok]] = near[ok]
    return [np.flatnonzero(labels == c) for c in range(len(clusters))]


@dataclass(frozen=True, kw_only=True)
class AdaptiveMedoid:
    """Adaptive medoid clustering of the paper (Section 3.2), the default clusterer.

    Thresholds: ``R = r0 exp(-(area_ratio - 1)^2 / width)``, ``S = s_factor R`` in units of
    sqrt(shape area) (docs/paper-reading.md, "clustering"). See :func:`adaptive_medoid_clustering` for the passes
    and for why keypoints are visited farthest-first by default.

    Parameters
    ----------
    r0 : float
        Intra-cluster threshold R at the root (area ratio 1), in units of sqrt(shape area).
    width : float
        Width of the Gaussian that shrinks R as the region's area ratio falls below 1.
    s_factor : float
        Inter-cluster threshold S as a multiple of R (at least 1).
    n_passes : int
        Number of assignment/medoid-update passes.
    min_cluster_size : int
        Clusters with fewer keypoints are dropped.
    order : str
        Order in which each pass visits the keypoints: "farthest" (farthest-point order from
        the most peripheral keypoint; independent of the keypoints' numbering), "density"
        (most neighbours within R first) or "index" (the caller's order).
    drop_each_pass : bool
        Drop clusters smaller than min_cluster_size after every pass, not only after the last.
    assign_leftovers : bool
        After the last pass, add each keypoint left in no cluster to the cluster of its nearest
        medoid when that medoid is within S (see docs/paper-reading.md for the measurement).
    """

    name: ClassVar[str] = "adaptive_medoid"
    r0: float = 0.4
    width: float = 0.5
    s_factor: float = 2.0
    n_passes: int = 10
    min_cluster_size: int = 5
    order: str = "farthest"
    drop_each_pass: bool = False
    assign_leftovers: bool = False

    def __post_init__(self) -> None:
        check_float(self.name, "r0", self.r0, low=0.0, closed="neither")
        check_float(self.name, "width", self.width, low=0.0, closed="neither")
        check_float(self.name, "s_factor", self.s_factor, low=1.0)
        check_int(self.name, "n_passes", self.n_passes, low=1)
        check_int(self.name, "min_cluster_size", self.min_cluster_size, low=1)
        check_choice(self.name, "order", self.order, VISIT_ORDERS)
        check_bool(self.name, "drop_each_pass", self.drop_each_pass)
        check_bool(self.name, "assign_leftovers", self.assign_leftovers)

    def cluster(self, distances: NDArray[np.float64], area_ratio: float) -> list[NDArray[np.int64]]:
        """Cluster k keypoints; see :func:`adaptive_medoid_clustering`.

        Parameters
        ----------
        distances : (k, k) float64
        area_ratio : float

        Returns
        -------
        list of (c,) int64
        """
        d = check_distances(distances, self.name)
        ratio = _check_area_ratio(self.name, area_ratio)
        return adaptive_medoid_clustering(
            d, ratio, r0=self.r0, width=self.width, s_factor=self.s_factor,
            n_passes=self.n_passes, min_cluster_size=self.min_cluster_size,
            order=self.order, drop_each_pass=self.drop_each_pass,
            assign_leftovers=self.assign_leftovers)


# -- k-medoids -------------------------------------------------------------------------------------
def _farthest_point_medoids(d: NDArray[np.float64], n_clusters: int) -> NDArray[np.int64]:
    """Initial medoids: the global medoid, then repeatedly the keypoint farthest from the chosen."""
    first = int(np.argmin(d.sum(axis=1)))
    chosen = [first]
    nearest = d[first].copy()
    for _ in range(1, n_clusters):
        nxt = int(np.argmax(nearest))
        chosen.append(nxt)
        nearest = np.minimum(nearest, d[nxt])
    return np.asarray(chosen, dtype=np.int64)


def kmedoids_clustering(distances: NDArray[np.float64], n_clusters: int, *,
                        max_iter: int = 100) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Alternating k-medoids (Voronoi iteration) from a farthest-point start.

    Parameters
    ----------
    distances : (k, k) float64
    n_clusters : int
        1 <= n_clusters <= k.
    max_iter : int
        Upper bound on assignment/update rounds (it stops when the medoids stop changing).

    Returns
    -------
    labels : (k,) int64
        Cluster of each keypoint, in [0, n_clusters).
    medoids : (n_clusters,) int64
        Medoid of each cluster.
    """
    d = distances
    meds = _farthest_point_medoids(d, n_clusters)
    labels = np.argmin(d[:, meds], axis=1).astype(np.int64)
    for _ in range(max_iter):
        new = meds.copy()
        for c in range(n_clusters):
            members = np.flatnonzero(labels == c)
            if members.size:
                new[c] = medoid(d, members)
        labels = np.argmin(d[:, new], axis=1).astype(np.int64)
        if np.array_equal(new, meds):
            break
        meds = new
    return labels, meds


def silhouette_score(distances: NDArray[np.float64], labels: NDArray[np.int64]) -> float:
    """Mean silhouette coefficient of a labelling under a precomputed distance matrix.

    ``s(i) = (b - a) / max(a, b)`` with ``a`` the mean distance to the other members of i's
    cluster and ``b`` the smallest mean distance to another cluster; 0 for singletons
    (Rousseeuw 1987, as in scikit-learn).

    Parameters
    ----------
    distances : (k, k) float64
    labels : (k,) int64
        At least two distinct labels.

    Returns
    -------
    float
        In [-1, 1].
    """
    uniq, lab = np.unique(labels, return_inverse=True)
    onehot = np.zeros((labels.size, uniq.size))
    onehot[np.arange(labels.size), lab] = 1.0
    sizes = onehot.sum(axis=0)                                   # (n_c,)
    sums = distances @ onehot                                    # (k, n_c)
    own = sizes[lab]
    a = sums[np.arange(labels.size), lab] / np.maximum(own - 1, 1)
    mean_other = sums / sizes
    mean_other[np.arange(labels.size), lab] = np.inf
    b = mean_other.min(axis=1)
    denom = np.maximum(a, b)
    s = np.where((own > 1) & (denom > 0), (b - a) / np.where(denom > 0, denom, 1.0), 0.0)
    return float(s.mean())


@dataclass(frozen=True, kw_only=True)
class KMedoids:
    """k-medoids clustering (alternating, farthest-point start); ignores the area ratio.

    Parameters
    ----------
    n_clusters : int or None
        Number of clusters; None chooses it in ``2..max_clusters`` by the silhouette score.
    max_clusters : int
        Largest number of clusters tried when ``n_clusters`` is None.
    min_cluster_size : int
        Clusters with fewer keypoints are dropped after clustering.
    max_iter : int
        Upper bound on assignment/update rounds.
    """

    name: ClassVar[str] = "kmedoids"
    n_clusters: int | None = None
    max_clusters: int = 8
    min_cluster_size: int = 10
    max_iter: int = 100

    def __post_init__(self) -> None:
        if self.n_clusters is not None:
            check_int(self.name, "n_clusters", self.n_clusters, low=1)
        check_int(self.name, "max_clusters", self.max_clusters, low=2)
        check_int(self.name, "min_cluster_size", self.min_cluster_size, low=1)
        check_int(self.name, "max_iter", self.max_iter, low=1)

    def cluster(self, distances: NDArray[np.float64], area_ratio: float) -> list[NDArray[np.int64]]:
        """Cluster k keypoints.

        Parameters
        ----------
        distances : (k, k) float64
        area_ratio : float
            Checked but not used.

        Returns
        -------
        list of (c,) int64
            Largest first; ties by the smallest sum of distances of their medoid.
        """
        d = check_distances(distances, self.name)
        _check_area_ratio(self.name, area_ratio)
        k = d.shape[0]
        if k == 0:
            return []
        if self.n_clusters is not None:
            labels, _ = kmedoids_clustering(d, min(self.n_clusters, k), max_iter=self.max_iter)
        elif k < 3:
            labels = np.zeros(k, dtype=np.int64)
        else:
            best: tuple[float, NDArray[np.int64]] | None = None
            for n in range(2, min(self.max_clusters, k - 1) + 1):
                lab, _ = kmedoids_clustering(d, n, max_iter=self.max_iter)
                if np.unique(lab).size < 2:
                    continue
                score = silhouette_score(d, lab)
                log.debug("kmedoids: %d clusters, silhouette %.4f", n, score)
                if best is None or score > best[0] + 1e-12:
                    best = (score, lab)
            labels = best[1] if best is not None else np.zeros(k, dtype=np.int64)
        clusters = [np.flatnonzero(labels == c) for c in np.unique(labels)]
        clusters = [c for c in clusters if c.size >= self.min_cluster_size]
        # permutation-free tie-break: rank keypoints by centrality (sum of distances)
        rank = np.empty(k, dtype=np.int64)
        rank[np.lexsort((np.arange(k), d.sum(axis=1)))] = np.arange(k)
        return _sort_clusters(clusters, rank)


@hookimpl
def hiercorr_register_clusterers(register: Register) -> None:
    """Register the built-in clusterers."""
    register(AdaptiveMedoid)
    register(KMedoids)
