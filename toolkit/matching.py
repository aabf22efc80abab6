"""Hierarchical matching (Algorithm 2): the IQPs of Eq. 10 and Eq. 13 and the recursion.

Everything here is a pure function on arrays and tree nodes; the matcher plugins in
:mod:`hiercorr.plugins.matchers` only hold parameters and call :func:`match_trees` or
:func:`match_flat`.

Conventions
-----------
* "source" is the transformed shape (y in Eq. 14), "target" the null shape (x). Pairs are
  returned as indices into each shape's keypoints.
* In every IQP the side with fewer elements is the row side (``n <= m``, docs/paper-reading.md's reading of
  Eq. 12); the answer is swapped back so that pairs always read (source, target).
* Distances are in unit-area units (the working meshes are scaled to unit area), areas are
  fractions of the shape's area.
* Descriptor distances are divided by a *descriptor scale* (by default the median of all
  source-to-target keypoint descriptor distances of the pair of shapes, see
  :func:`descriptor_scale`), so that ``beta`` is unit-free.
* The quadratic weight handed to the solver is ``alpha / (n - 1)`` for an IQP with ``n`` rows:
  the quadratic sum of Eq. 10/13 has ``n (n - 1)`` terms against ``n`` linear ones, so this
  makes ``alpha`` weigh each assignment's *mean* distortion against the others, the same for
  a 3-child node and a 30-keypoint leaf. See :func:`quadratic_weight`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.distance import cdist

from . import consistency_compiled as compiled
from .consistency import ConsistencyParams, Tables, refine_pairs, triple_tables
from .errors import SolverError
from .iqp import IQPProblem, IQPSolution, candidate_mask
from .orientation import triple_orientation
from .results import Correspondences, KeypointMatches
from .tree import DecompositionTree, TreeNode

__all__ = [
    "MatchWeights",
    "descriptor_distances",
    "descriptor_scale",
    "quadratic_weight",
    "candidate_mask",
    "internal_problem",
    "leaf_problem",
    "anchor_costs",
    "Frames",
    "reference_pairs",
    "orientation_costs",
    "pair_distortion",
    "match_trees",
    "match_flat",
]

log = logging.getLogger(__name__)

SolveFn = Callable[[IQPProblem], IQPSolution]
Frames = tuple[NDArray[np.float64], NDArray[np.float64]]
"""A shape's orientation frames: directions (k, k, 3) and normals (k, 3) of its keypoints
(:func:`hiercorr.orientation.keypoint_frames`)."""


# -- the numerics -------------------------------------------------------------------------------
def descriptor_distances(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Euclidean distances between descriptor rows.

    Parameters
    ----------
    a : (n, d) array_like of float
    b : (m, d) array_like of float

    Returns
    -------
    (n, m) float64
        ``||a[i] - b[j]||_2``.

    Raises
    ------
    SolverError
        If the arrays are not 2-d with the same number of columns.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise SolverError(
            f"descriptors must be (n, d) and (m, d) with the same d, got {a.shape} and {b.shape}"
        )
    return cdist(a, b)


def descriptor_scale(a: ArrayLike, b: ArrayLike) -> float:
    """The median source-to-target descriptor distance: the unit that makes ``beta`` unit-free.

    Parameters
    ----------
    a : (n, d) array_like of float
        Descriptors of one shape's keypoints.
    b : (m, d) array_like of float
        Descriptors of the other shape's keypoints.

    Returns
    -------
    float
        ``median(||a[i] - b[j]||)`` over all pairs; 1.0 when that is 0 or there are no pairs
        (then nothing is rescaled).
    """
    d = descriptor_distances(a, b)
    if d.size == 0:
        return 1.0
    med = float(np.median(d))
    return med if med > 0 and np.isfinite(med) else 1.0


def quadratic_weight(alpha: float, n_rows: int) -> float:
    """The weight given to the solver for the quadratic term of an IQP with ``n_rows`` rows.

    Returns ``alpha / (n_rows - 1)`` (``alpha`` when ``n_rows <= 1``): each assignment then pays
    ``alpha`` times its mean distortion against the other assignments (module docstring).
    """
    return float(alpha) / max(int(n_rows) - 1, 1)


def internal_problem(region_rows: ArrayLike, region_cols: ArrayLike, area_rows: ArrayLike,
                     area_cols: ArrayLike, dreg_rows: ArrayLike, dreg_cols: ArrayLike, *,
                     alpha: float, beta: float, gamma: float,
                     scale: float = 1.0, extra: ArrayLike | None = None,
                     orientation: dict | None = None) -> IQPProblem:
    """The IQP of Eq. 10 between the children of two internal nodes.

    Parameters
    ----------
    region_rows : (n, d) array_like of float
        Region descriptors (mean HKS, Eq. 7) of the row children ``t_i``.
    region_cols : (m, d) array_like of float
        Region descriptors of the column children ``s_j``, ``n <= m``.
    area_rows : (n,) array_like of float
        Areas of the row children (fractions of their shape's area).
    area_cols : (m,) array_like of float
        Areas of the column children.
    dreg_rows : (n, n) array_like of float
        Region distances d_reg (Eq. 8) among the row children.
    dreg_cols : (m, m) array_like of float
        Region distances among the column children.
    alpha : float
        Weight handed to the solver for the quadratic term (already divided as the caller
        wishes, see :func:`quadratic_weight`).
    beta : float
        Weight of the descriptor term.
    gamma : float
        Weight of the area term.
    scale : float
        Descriptor distances are divided by it (:func:`descriptor_scale`).
    extra : (n, m) array_like of float, optional
        Further linear costs (the anchor term of :func:`anchor_costs`).
    orientation : dict, optional
        ``orient_a``, ``orient_b``, ``orient_weight`` of :class:`IQPProblem` (orientation
        channels, issue 11); none by default (the paper's IQP).

    Returns
    -------
    IQPProblem
        ``linear = beta * ||f(t_i) - f(s_j)|| / scale + gamma * |area(t_i) - area(s_j)|``
        (+ ``extra``),
        ``dist_a = dreg_rows``, ``dist_b = dreg_cols``.
    """
    feat = descriptor_distances(region_rows, region_cols) / float(scale)
    ar = np.asarray(area_rows, dtype=np.float64).reshape(-1)
    ac = np.asarray(area_cols, dtype=np.float64).reshape(-1)
    linear = beta * feat + gamma * np.abs(ar[:, None] - ac[None, :])
    if extra is not None:
        linear = linear + np.asarray(extra, dtype=np.float64)
    return IQPProblem(linear=linear, dist_a=np.asarray(dreg_rows, dtype=np.float64),
                      dist_b=np.asarray(dreg_cols, dtype=np.float64), alpha=alpha, **(orientation or {}))


def leaf_problem(point_rows: ArrayLike, point_cols: ArrayLike, geo_rows: ArrayLike,
                 geo_cols: ArrayLike, *, alpha: float, beta: float, scale: float = 1.0,
                 n_candidates: int | None = None, extra: ArrayLike | None = None,
                 orientation: dict | None = None) -> IQPProblem:
    """The IQP of Eq. 13 between the keypoints of two leaves.

    Parameters
    ----------
    point_rows : (n, d) array_like of float
        Point descriptors (WKS) of the row keypoints.
    point_cols : (m, d) array_like of float
        Point descriptors of the column keypoints, ``n <= m``.
    geo_rows : (n, n) array_like of float
        Geodesic distances among the row keypoints.
    geo_cols : (m, m) array_like of float
        Geodesic distances among the column keypoints.
    alpha : float
        Weight handed to the solver for the quadratic term.
    beta : float
        Weight of the descriptor term.
    scale : float
        Descriptor distances are divided by it.
    n_candidates : int or None
        Keep only this many cheapest columns per row (:func:`candidate_mask`).
    extra : (n, m) array_like of float, optional
        Further linear costs (the anchor term of :func:`anchor_costs`), added before pruning.
    orientation : dict, optional
        Orientation channels, as for :func:`internal_problem`.

    Returns
    -------
    IQPProblem
        ``linear = beta * ||WKS(t_i) - WKS(s_j)|| / scale`` (+ ``extra``), ``dist_a = geo_rows``,
        ``dist_b = geo_cols``, ``allowed`` from the pruning.
    """
    linear = beta * descriptor_distances(point_rows, point_cols) / float(scale)
    if extra is not None:
        linear = linear + np.asarray(extra, dtype=np.float64)
    allowed = candidate_mask(linear, n_candidates)
    return IQPProblem(linear=linear, dist_a=np.asarray(geo_rows, dtype=np.float64),
                      dist_b=np.asarray(geo_cols, dtype=np.float64), alpha=alpha, allowed=allowed,
                      **(orientation or {}))


def anchor_costs(geo_rows: ArrayLike, geo_cols: ArrayLike, rows: ArrayLike, cols: ArrayLike,
                 anchors_rows: ArrayLike, anchors_cols: ArrayLike, weight: float) -> NDArray[np.float64] | None:
    """Consistency of candidate pairs with the regions matched higher in the trees.

    The medoids of the regions matched at the levels above are *anchors*: a correct pair
    (t_i, s_j) lies at about the same geodesic distance from each anchor on its shape. The cost
    of a candidate pair is ``weight`` times its mean anchor distortion,
    ``mean_a |d_g(t_i, a_t) - d_g(s_j, a_s)|``. It fixes, within a region, the choices the
    region's own descriptors and distances leave open (left/right, front/back), consistently
    with the choices made above. An extension of the paper (hiercorr's reading of "the matching
    process is guided by the similarity between regions in high levels of the tree").

    Parameters
    ----------
    geo_rows, geo_cols : (k_r, k_r), (k_c, k_c) array_like of float
        Geodesics among all keypoints of the row shape and of the column shape.
    rows, cols : (n,), (m,) array_like of int
        The keypoints (or medoids) being matched.
    anchors_rows, anchors_cols : (a,), (a,) array_like of int
        Matched anchor pairs.
    weight : float

    Returns
    -------
    (n, m) float64 or None
        None when there are no anchors or the weight is 0.
    """
    ar = np.asarray(anchors_rows, dtype=np.int64)
    ac = np.asarray(anchors_cols, dtype=np.int64)
    if weight <= 0 or ar.size == 0:
        return None
    dr = np.asarray(geo_rows, dtype=np.float64)[np.ix_(np.asarray(rows, dtype=np.int64), ar)]
    dc = np.asarray(geo_cols, dtype=np.float64)[np.ix_(np.asarray(cols, dtype=np.int64), ac)]
    return weight * _mean_abs_diff(dr, dc)


def _mean_abs_diff(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.abs(x[:, None, :] - y[None, :, :]).mean(axis=2)``: (n, m) of (n, p) and (m, p), p >= 1;
    compiled when numba is there (the same bits, without the (n, m, p) temporary; issue 13,
    seventh part)."""
    if compiled.available() and 0 < x.shape[1] <= compiled.PAIRWISE_BLOCK:
        return compiled.mean_abs_diff(x, y)
    return np.abs(x[:, None, :] - y[None, :, :]).mean(axis=2)


def reference_pairs(geo_rows: ArrayLike, center: int, anchors_rows: ArrayLike, anchors_cols: ArrayLike,
                    n_references: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The ``n_references`` anchor pairs nearest (on the row shape) to keypoint ``center``.

    Orientation seen from a nearby reference is the best conditioned (far references all lie
    in about the same direction), and a bounded number keeps the IQP's channels small.

    Parameters
    ----------
    geo_rows : (k_r, k_r) array_like of float
        Geodesics among the row shape's keypoints.
    center : int
        Row-shape keypoint the references should be near (the medoid of the node matched).
    anchors_rows, anchors_cols : (a,), (a,) array_like of int
        Matched anchor pairs (duplicates are dropped, first kept).
    n_references : int

    Returns
    -------
    (r,), (r,) int64
        ``r = min(n_references, distinct anchors)`` pairs, nearest first (ties by index).
    """
    ar = np.asarray(anchors_rows, dtype=np.int64).reshape(-1)
    ac = np.asarray(anchors_cols, dtype=np.int64).reshape(-1)
    _, first = np.unique(ar, return_index=True)
    first = np.sort(first)
    ar, ac = ar[first], ac[first]
    d = np.asarray(geo_rows, dtype=np.float64)[int(center), ar]
    order = np.lexsort((ar, np.round(d, 9)))[: max(int(n_references), 0)]
    return ar[order], ac[order]


def orientation_costs(frames_rows: Frames, frames_cols: Frames, rows: ArrayLike, cols: ArrayLike,
                      refs_rows: ArrayLike, refs_cols: ArrayLike, weight: float, *,
                      triples: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
                      ) -> NDArray[np.float64] | None:
    """Linear orientation consistency of candidate pairs against pairs of matched anchors.

    A candidate (t_i, s_j) and two anchor pairs (a, b), (a', b') form a triangle on each shape;
    a correct candidate keeps its triple orientation, ``T(t_i, a, a') ~ T(s_j, b, b')``
    (:func:`hiercorr.orientation.triple_orientation`), the mirror-image candidate (the left
    leg for the right one) flips it. The cost is ``weight * mean_{a < a'} |T_r - T_c|``.

    Parameters
    ----------
    frames_rows, frames_cols : Frames
        Orientation frames of the row and column shapes.
    rows, cols : (n,), (m,) array_like of int
        The keypoints being matched.
    refs_rows, refs_cols : (r,), (r,) array_like of int
        Matched reference pairs (:func:`reference_pairs`).
    weight : float
    triples : (k_r, k_r, k_r), (k_c, k_c, k_c) float64, optional
        :func:`hiercorr.orientation.triple_table` of the row and the column frames, if
        already computed.

    Returns
    -------
    (n, m) float64 or None
        None when fewer than two references or the weight is 0.
    """
    rr = np.asarray(refs_rows, dtype=np.int64).reshape(-1)
    rc = np.asarray(refs_cols, dtype=np.int64).reshape(-1)
    if weight <= 0 or rr.size < 2:
        return None
    r = np.asarray(rows, dtype=np.int64).reshape(-1)
    c = np.asarray(cols, dtype=np.int64).reshape(-1)
    if triples is not None:
        return _orientation_costs(triples, r, c, rr, rc, weight)
    i1, i2 = np.triu_indices(rr.size, k=1)
    tr = triple_orientation(*frames_rows, r[:, None], rr[i1][None, :], rr[i2][None, :])  # (n, p)
    tc = triple_orientation(*frames_cols, c[:, None], rc[i1][None, :], rc[i2][None, :])  # (m, p)
    return weight * np.abs(tr[:, None, :] - tc[None, :, :]).mean(axis=2)


def _orientation_costs(tables: tuple[NDArray[np.float64], NDArray[np.float64]], rows: NDArray[np.int64],
                       cols: NDArray[np.int64], refs_rows: NDArray[np.int64], refs_cols: NDArray[np.int64],
                       weight: float) -> NDArray[np.float64] | None:
    """:func:`orientation_costs` on the row and column triple tables."""
    rr = np.asarray(refs_rows, dtype=np.int64).reshape(-1)
    rc = np.asarray(refs_cols, dtype=np.int64).reshape(-1)
    if weight <= 0 or rr.size < 2:
        return None
    i1, i2 = np.triu_indices(rr.size, k=1)
    r = np.asarray(rows, dtype=np.int64).reshape(-1)
    c = np.asarray(cols, dtype=np.int64).reshape(-1)
    tr = tables[0][r[:, None], rr[i1][None, :], rr[i2][None, :]]  # (n, p)
    tc = tables[1][c[:, None], rc[i1][None, :], rc[i2][None, :]]  # (m, p)
    return weight * _mean_abs_diff(tr, tc)


def _orientation_terms(tables: tuple[NDArray[np.float64], NDArray[np.float64]] | None, rows: NDArray[np.int64],
                       cols: NDArray[np.int64], refs: tuple[NDArray[np.int64], NDArray[np.int64]],
                       weight: float, n_rows: int) -> dict:
    """IQP keyword arguments of the orientation channels (empty when orientation is off):
    :func:`hiercorr.orientation.orientation_channels` read from the triple tables."""
    if tables is None or weight <= 0 or refs[0].size == 0:
        return {}
    ra, ca = refs[0][:, None, None], refs[1][:, None, None]
    return {"orient_a": tables[0][ra, rows[None, :, None], rows[None, None, :]],
            "orient_b": tables[1][ca, cols[None, :, None], cols[None, None, :]],
            "orient_weight": quadratic_weight(weight, n_rows)}


def _add(a: NDArray[np.float64] | None, b: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
    if a is None:
        return b
    return a if b is None else a + b


def pair_distortion(geo_source: ArrayLike, geo_target: ArrayLike, source: ArrayLike,
                    target: ArrayLike) -> NDArray[np.float64]:
    """Median geodesic distortion of each matched pair against all the other matched pairs.

    Parameters
    ----------
    geo_source : (k_s, k_s) array_like of float
        Geodesics among the source keypoints.
    geo_target : (k_t, k_t) array_like of float
        Geodesics among the target keypoints.
    source, target : (M,) array_like of int
        The matched keypoint pairs.

    Returns
    -------
    (M,) float64
        ``median_{l != k} |g_s[source_k, source_l] - g_t[target_k, target_l]|``; 0 when M < 2.
    """
    s = np.asarray(source, dtype=np.int64)
    t = np.asarray(target, dtype=np.int64)
    if s.size < 2:
        return np.zeros(s.size)
    gs = np.asarray(geo_source, dtype=np.float64)[np.ix_(s, s)]
    gt = np.asarray(geo_target, dtype=np.float64)[np.ix_(t, t)]
    diff = np.abs(gs - gt)
    np.fill_diagonal(diff, np.nan)
    return np.nanmedian(diff, axis=1)


# -- the recursion ------------------------------------------------------------------------------
@dataclass(frozen=True)
class MatchWeights:
    """The weights of Eq. 10 (internal nodes) and Eq. 13 (leaves), and the pruning.

    Attributes
    ----------
    alpha, beta, gamma : float
        Eq. 10: quadratic (region distances), descriptor (HKS) and area weights.
    leaf_alpha, leaf_beta : float
        Eq. 13: quadratic (geodesics) and descriptor (WKS) weights.
    n_candidates : int or None
        Columns kept per row of a leaf IQP.
    normalize_descriptors : bool
        Divide descriptor distances by :func:`descriptor_scale` of the two shapes.
    max_distortion : float
        Drop matched pairs whose :func:`pair_distortion` exceeds it (unit-area units);
        0 keeps all.
    anchor_weight : float
        Weight of the consistency with the regions matched above (:func:`anchor_costs`);
        0 is the paper's method.
    leaf_scope : int
        A leaf match looks for the target's keypoints in the region this many levels above
        the matched target node (0: the node itself, the paper's method; 1: its parent, so a
        source region that spans two target regions still finds its keypoints).
    leaf_margin : float
        With ``leaf_scope > 0``, keep of the scope only the target keypoints within this
        geodesic distance of the matched target node's own keypoints (unit-area units): the
        node and its neighbourhood, not a whole half of the shape. 0 keeps the whole scope.
    orientation_weight : float
        Weight of the orientation terms (issue 11): the IQP channels of Eq. 10/13 (divided by
        ``n - 1`` like ``alpha``) and the linear :func:`orientation_costs` against the anchors.
        0 is the paper's method (blind to reflections).
    n_references : int
        Anchor pairs (nearest to the node matched) that orientation is measured against.
    consistency : ConsistencyParams or None
        After the matching, drop the pairs that disagree with the consensus of the others and
        re-match the rest of the keypoints against the trusted pairs
        (:func:`hiercorr.consistency.refine_pairs`); new pairs get level -1. None is the
        paper's method.
    """

    alpha: float
    beta: float
    gamma: float
    leaf_alpha: float
    leaf_beta: float
    n_candidates: int | None = 8
    normalize_descriptors: bool = True
    max_distortion: float = 0.0
    anchor_weight: float = 0.0
    leaf_scope: int = 0
    leaf_margin: float = 0.0
    orientation_weight: float = 0.0
    n_references: int = 8
    consistency: ConsistencyParams | None = None


@dataclass
class _SolveLog:
    """Counts solves, time and warnings while a matcher runs (internal, mutable)."""

    solve: SolveFn
    n_solves: int = 0
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)

    def __call__(self, problem: IQPProblem, what: str) -> NDArray[np.int64]:
        t0 = time.perf_counter()
        sol = self.solve(problem)
        self.seconds += time.perf_counter() - t0
        self.n_solves += 1
        x = np.asarray(sol.assignment, dtype=np.int64)
        if not problem.is_feasible(x):
            raise SolverError(
                f"solver {sol.solver!r} returned an infeasible assignment for the {what} "
                f"(shape {problem.shape}): {x.tolist()}"
            )
        if sol.status == "feasible":
            msg = (f"IQP for the {what} ({problem.shape[0]}x{problem.shape[1]}) was not solved to "
                   f"optimality by {sol.solver!r}: {sol.message or 'stopped early'}")
            log.warning(msg)
            self.warnings.append(msg)
        return x


def _oriented_solve(log_: _SolveLog, build: Callable[[bool], IQPProblem], n_source: int,
                    n_target: int, what: str) -> tuple[NDArray[np.int64], NDArray[np.int64], IQPProblem]:
    """Solve with the smaller side as rows; return (source idx, target idx, problem)."""
    source_rows = n_source <= n_target
    problem = build(source_rows)
    x = log_(problem, what)
    rows = np.arange(x.size, dtype=np.int64)
    return (rows, x, problem) if source_rows else (x, rows, problem)


def _scales(region_s: NDArray[np.float64], region_t: NDArray[np.float64], point_s: NDArray[np.float64],
            point_t: NDArray[np.float64], normalize: bool) -> tuple[float, float]:
    if not normalize:
        return 1.0, 1.0
    return descriptor_scale(region_s, region_t), descriptor_scale(point_s, point_t)


def _leaf_pairs(kp_s: NDArray[np.int64], kp_t: NDArray[np.int64], geo_s: NDArray[np.float64],
                geo_t: NDArray[np.float64], point_s: NDArray[np.float64], point_t: NDArray[np.float64],
                w: MatchWeights, scale: float, log_: _SolveLog, what: str,
                anchors: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
                tables: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None, center: int = -1,
                ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Eq. 13 between keypoint sets ``kp_s``/``kp_t``; returns matched keypoint ids and costs.
    ``tables``: the source's and the target's triple tables (None: no orientation terms)."""
    a_s, a_t = anchors if anchors is not None else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    ref_s, ref_t = (reference_pairs(geo_s, center, a_s, a_t, w.n_references) if center >= 0 and a_s.size
                    else (np.zeros(0, np.int64), np.zeros(0, np.int64)))

    def build(source_rows: bool) -> IQPProblem:
        r, c = (kp_s, kp_t) if source_rows else (kp_t, kp_s)
        pr, pc = (point_s, point_t) if source_rows else (point_t, point_s)
        gr, gc = (geo_s, geo_t) if source_rows else (geo_t, geo_s)
        ar, ac = (a_s, a_t) if source_rows else (a_t, a_s)
        tab = None if tables is None else (tables if source_rows else (tables[1], tables[0]))
        rr, rc = (ref_s, ref_t) if source_rows else (ref_t, ref_s)
        extra = anchor_costs(gr, gc, r, c, ar, ac, w.anchor_weight)
        if tab is not None:
            extra = _add(extra, _orientation_costs(tab, r, c, rr, rc, w.orientation_weight))
        return leaf_problem(pr[r], pc[c], gr[np.ix_(r, r)], gc[np.ix_(c, c)],
                            alpha=quadratic_weight(w.leaf_alpha, min(r.size, c.size)),
                            beta=w.leaf_beta, scale=scale, n_candidates=w.n_candidates, extra=extra,
                            orientation=_orientation_terms(tab, r, c, (rr, rc), w.orientation_weight,
                                                           min(r.size, c.size)))

    si, ti, problem = _oriented_solve(log_, build, kp_s.size, kp_t.size, what)
    rows, cols = (si, ti) if kp_s.size <= kp_t.size else (ti, si)
    return kp_s[si], kp_t[ti], problem.linear[rows, cols]


def _drop_outliers(src: NDArray[np.int64], tgt: NDArray[np.int64], geo_s: NDArray[np.float64],
                   geo_t: NDArray[np.float64], max_distortion: float) -> NDArray[np.bool_]:
    if max_distortion <= 0 or src.size < 3:
        return np.ones(src.size, dtype=bool)
    return pair_distortion(geo_s, geo_t, src, tgt) <= max_distortion


def _result(parts: list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], int]],
            geo_s: NDArray[np.float64], geo_t: NDArray[np.float64], w: MatchWeights,
            log_: _SolveLog, frames: tuple[Frames | None, Frames | None] = (None, None),
            tables: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            points: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
            point_scale: float = 1.0) -> KeypointMatches:
    if parts:
        src = np.concatenate([p[0] for p in parts])
        tgt = np.concatenate([p[1] for p in parts])
        cost = np.concatenate([p[2] for p in parts])
        lvl = np.concatenate([np.full(p[0].size, p[3], dtype=np.int64) for p in parts])
    else:
        src = tgt = lvl = np.zeros(0, dtype=np.int64)
        cost = np.zeros(0)
    # union: a keypoint used twice (only possible with overlapping nodes) keeps its first pair
    _, first_s = np.unique(src, return_index=True)
    keep = np.zeros(src.size, dtype=bool)
    keep[first_s] = True
    _, first_t = np.unique(tgt, return_index=True)
    keep_t = np.zeros(src.size, dtype=bool)
    keep_t[first_t] = True
    keep &= keep_t
    src, tgt, cost, lvl = src[keep], tgt[keep], cost[keep], lvl[keep]
    good = _drop_outliers(src, tgt, geo_s, geo_t, w.max_distortion)
    if not good.all():
        log.debug("outlier rule dropped %d of %d pairs", int((~good).sum()), good.size)
    src, tgt, lvl, cost = src[good], tgt[good], lvl[good], cost[good]
    if w.consistency is not None and points is not None:
        s2, t2, kept, c2 = refine_pairs(geo_s, geo_t, frames[0], frames[1], points[0], points[1], src, tgt,
                                        w.consistency, scale=point_scale, triples=tables)
        trusted = np.isin(src, s2[kept])
        lvl = np.concatenate([lvl[trusted], np.full(int((~kept).sum()), -1, dtype=np.int64)])
        cost = np.concatenate([cost[trusted], c2[~kept]])
        src, tgt = s2, t2
    pairs = Correspondences(src, tgt, lvl, cost)
    return KeypointMatches(pairs=pairs, warnings=tuple(log_.warnings), n_solves=log_.n_solves,
                           solver_seconds=log_.seconds)


def _check_inputs(geo: NDArray[np.float64], point: NDArray[np.float64], region: NDArray[np.float64],
                  side: str) -> None:
    k = geo.shape[0]
    if geo.shape != (k, k) or point.shape[0] != k or region.shape[0] != k:
        raise SolverError(
            f"the {side} shape's geodesics, point and region descriptors must describe the same "
            f"k keypoints; got {geo.shape}, {point.shape}, {region.shape}"
        )


def match_trees(tree_s: DecompositionTree, tree_t: DecompositionTree, geo_s: ArrayLike,
                geo_t: ArrayLike, point_s: ArrayLike, point_t: ArrayLike, region_s: ArrayLike,
                region_t: ArrayLike, solve: SolveFn, weights: MatchWeights, *,
                frames_s: Frames | None = None, frames_t: Frames | None = None,
                triples: Tables | None = None) -> KeypointMatches:
    """Algorithm 2: match two decomposition trees from the roots down.

    Two internal nodes: the IQP of Eq. 10 over their children, then recurse into each matched
    child pair. A leaf facing a leaf or an internal node: the IQP of Eq. 13 over all keypoints
    of both nodes. The result is the union over the leaf matches.

    Parameters
    ----------
    tree_s, tree_t : DecompositionTree
        The source's and the target's trees (node keypoints index the shape's keypoints).
    geo_s : (k_s, k_s) array_like of float
        Geodesics among the source keypoints (unit-area units).
    geo_t : (k_t, k_t) array_like of float
        Geodesics among the target keypoints.
    point_s, point_t : (k_s, d2), (k_t, d2) array_like of float
        Point descriptors (WKS) of the keypoints.
    region_s, region_t : (k_s, d1), (k_t, d1) array_like of float
        Region descriptors (HKS) of the keypoints; only used for the descriptor scale, the
        nodes carry their own mean descriptors.
    solve : callable
        ``solve(IQPProblem) -> IQPSolution`` (an IQP solver plugin's ``solve``).
    weights : MatchWeights
    frames_s, frames_t : Frames, optional
        Orientation frames of the source's and the target's keypoints; the orientation terms
        (``weights.orientation_weight``) need both.
    triples : (table_s, table_t), optional
        The two shapes' triple tables (:attr:`hiercorr.prepared.PreparedShape.triples`), when
        already computed; else computed from the frames.

    Returns
    -------
    KeypointMatches
        Pairs as (source keypoint, target keypoint) with the tree level of the leaf match
        and its linear cost; ``n_solves`` IQPs, ``solver_seconds`` inside the solver.

    Raises
    ------
    SolverError
        If the inputs disagree in size or a solver fails or answers infeasibly.
    """
    gs, gt = np.asarray(geo_s, dtype=np.float64), np.asarray(geo_t, dtype=np.float64)
    ps, pt = np.asarray(point_s, dtype=np.float64), np.asarray(point_t, dtype=np.float64)
    rs, rt = np.asarray(region_s, dtype=np.float64), np.asarray(region_t, dtype=np.float64)
    _check_inputs(gs, ps, rs, "source")
    _check_inputs(gt, pt, rt, "target")
    region_scale, point_scale = _scales(rs, rt, ps, pt, weights.normalize_descriptors)
    log_ = _SolveLog(solve)
    # every triple orientation of each shape, once: the IQPs' orientation terms and the
    # consistency step read them (issue 13)
    tables = (triple_tables(frames_s, frames_t, triples)
              if weights.orientation_weight > 0 or weights.consistency is not None else None)
    parts: list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], int]] = []
    none = np.zeros(0, dtype=np.int64)
    stack: list[tuple[TreeNode, TreeNode, NDArray[np.int64], NDArray[np.int64]]] = [
        (tree_s.root, tree_t.root, none, none)]
    while stack:
        ns, nt, a_s, a_t = stack.pop()
        if ns.keypoints.size == 0 or nt.keypoints.size == 0:
            continue
        if ns.is_leaf or nt.is_leaf:
            scope = nt
            for _ in range(weights.leaf_scope):
                scope = tree_t.nodes[scope.parent] if scope.parent >= 0 else scope
            kp_t = scope.keypoints
            if weights.leaf_margin > 0 and scope is not nt:
                kp_t = kp_t[gt[np.ix_(kp_t, nt.keypoints)].min(axis=1) <= weights.leaf_margin]
            s, t, c = _leaf_pairs(ns.keypoints, kp_t, gs, gt, ps, pt, weights, point_scale,
                                  log_, f"leaves {ns.id}/{nt.id}", anchors=(a_s, a_t),
                                  tables=tables if weights.orientation_weight > 0 else None, center=ns.medoid)
            parts.append((s, t, c, ns.level))
            continue
        cs, ct = tree_s.children(ns), tree_t.children(nt)

        def build(source_rows: bool, cs: list[TreeNode] = cs, ct: list[TreeNode] = ct,
                  ns: TreeNode = ns, nt: TreeNode = nt, a_s: NDArray[np.int64] = a_s,
                  a_t: NDArray[np.int64] = a_t) -> IQPProblem:
            (r, c), (dr, dc) = ((cs, ct), (ns.child_distances, nt.child_distances)) if source_rows \
                else ((ct, cs), (nt.child_distances, ns.child_distances))
            (gr, gc), (ar, ac) = ((gs, gt), (a_s, a_t)) if source_rows else ((gt, gs), (a_t, a_s))
            mr = np.array([x.medoid for x in r], dtype=np.int64)
            mc = np.array([x.medoid for x in c], dtype=np.int64)
            extra = anchor_costs(gr, gc, mr, mc, ar, ac, weights.anchor_weight)
            # orientation references: the two nodes matched here are an anchor pair themselves
            tab = None if tables is None else (tables if source_rows else (tables[1], tables[0]))
            orient: dict = {}
            if tab is not None and weights.orientation_weight > 0:
                cr, cc = (ns.medoid, nt.medoid) if source_rows else (nt.medoid, ns.medoid)
                refs = reference_pairs(gr, cr, np.concatenate([[cr], ar]), np.concatenate([[cc], ac]),
                                       weights.n_references)
                extra = _add(extra, _orientation_costs(tab, mr, mc, *refs, weights.orientation_weight))
                orient = _orientation_terms(tab, mr, mc, refs, weights.orientation_weight, min(len(r), len(c)))
            return internal_problem(
                np.stack([x.descriptor for x in r]), np.stack([x.descriptor for x in c]),
                np.array([x.area for x in r]), np.array([x.area for x in c]), dr, dc,
                alpha=quadratic_weight(weights.alpha, min(len(r), len(c))), beta=weights.beta,
                gamma=weights.gamma, scale=region_scale, extra=extra, orientation=orient)

        si, ti, _ = _oriented_solve(log_, build, len(cs), len(ct), f"internal nodes {ns.id}/{nt.id}")
        # the medoids of the regions matched here guide everything below them
        new_s = np.concatenate([a_s, [cs[a].medoid for a in si]]).astype(np.int64)
        new_t = np.concatenate([a_t, [ct[b].medoid for b in ti]]).astype(np.int64)
        # push in reverse so that pairs come out in child order
        for a, b in reversed(list(zip(si.tolist(), ti.tolist()))):
            stack.append((cs[a], ct[b], new_s, new_t))
    return _result(parts, gs, gt, weights, log_, (frames_s, frames_t), tables, (ps, pt), point_scale)


def match_flat(geo_s: ArrayLike, geo_t: ArrayLike, point_s: ArrayLike, point_t: ArrayLike,
               solve: SolveFn, weights: MatchWeights, *, frames_s: Frames | None = None,
               frames_t: Frames | None = None, triples: Tables | None = None) -> KeypointMatches:
    """The flat baseline: one IQP of Eq. 13 over all keypoints of both shapes.

    Parameters
    ----------
    geo_s, geo_t : (k_s, k_s), (k_t, k_t) array_like of float
        Geodesics among each shape's keypoints.
    point_s, point_t : (k_s, d), (k_t, d) array_like of float
        Point descriptors (WKS).
    solve : callable
        ``solve(IQPProblem) -> IQPSolution``.
    weights : MatchWeights
        Only ``leaf_alpha``, ``leaf_beta``, ``n_candidates``, ``normalize_descriptors``,
        ``max_distortion`` and ``consistency`` are used.
    frames_s, frames_t : Frames, optional
        Orientation frames, used by the consistency step.
    triples : (table_s, table_t), optional
        Their triple tables when already computed, as for :func:`match_trees`.

    Returns
    -------
    KeypointMatches
        ``min(k_s, k_t)`` pairs (fewer after the outlier rule), all at level 0.
    """
    gs, gt = np.asarray(geo_s, dtype=np.float64), np.asarray(geo_t, dtype=np.float64)
    ps, pt = np.asarray(point_s, dtype=np.float64), np.asarray(point_t, dtype=np.float64)
    _check_inputs(gs, ps, ps, "source")
    _check_inputs(gt, pt, pt, "target")
    scale = descriptor_scale(ps, pt) if weights.normalize_descriptors else 1.0
    log_ = _SolveLog(solve)
    if gs.shape[0] == 0 or gt.shape[0] == 0:
        return _result([], gs, gt, weights, log_)
    s, t, c = _leaf_pairs(np.arange(gs.shape[0]), np.arange(gt.shape[0]), gs, gt, ps, pt, weights,
                          scale, log_, "whole shapes")
    tables = triple_tables(frames_s, frames_t, triples) if weights.consistency is not None else None
    return _result([(s, t, c, 0)], gs, gt, weights, log_, (frames_s, frames_t), tables, (ps, pt), scale)
