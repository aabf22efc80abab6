"""After the matching: drop the pairs that disagree with the others, re-match, and cover.

A matcher's pairs are mostly right with a few gross errors (a leg matched to the leg on the
other side, a tail to a leg), and the tree leaves some keypoints without a leaf region (issue
11). This module

1. finds a large geodesically consistent set of *seed* pairs (:func:`consistent_seeds`) among
   the matcher's pairs and each source keypoint's nearest targets by descriptor, by spectral
   matching (Leordeanu and Hebert 2005: the leading eigenvector of the pairwise-compatibility
   matrix, discretised greedily), so that a matcher that went wrong high in the tree (unstable
   trees of two poses) can still be recovered; the set is checked for orientation, and a mirror
   image set (consistent in geodesics, flipped in orientation) is replaced by the next one;
2. scores every seed against the consensus of the others (:func:`pair_consensus`): its median
   geodesic distortion and its median orientation distortion over triangles with other pairs, and
   keeps those within both tolerances as *trusted* (:func:`trusted_mask`);
3. matches every other source keypoint against every target keypoint not used by a trusted
   pair, by one linear assignment on the distortion against the trusted pairs, the orientation
   distortion against pairs of them and the descriptor distance (:func:`rematch_costs`), and
   accepts the new pairs that meet the same tolerances (:func:`refine_pairs`).

Pure functions on arrays; the matchers call :func:`refine_pairs`.
"""

from __future__ import annotations

import hashlib
import logging
import threading
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment
from scipy.sparse.linalg import ArpackNoConvergence, eigsh

from . import consistency_compiled as compiled
from .errors import SolverError
from .orientation import triple_table

__all__ = ["ConsistencyParams", "Tables", "CHOICES", "DENSE_EIGEN_BELOW", "leading_eigenvector", "consistent_seeds", "pair_consensus",
           "orientation_agreement", "trusted_mask", "rematch_costs", "refine_pairs", "triple_tables"]

log = logging.getLogger(__name__)

Frames = tuple[NDArray[np.float64], NDArray[np.float64]]
Tables = tuple[NDArray[np.float64], NDArray[np.float64]]
"""The triple orientations of each shape's keypoints, :func:`hiercorr.orientation.triple_table`
of the source's and of the target's frames."""


TABLE_CACHE_SIZE = 2
"""Triple tables kept (8 MB each at 100 keypoints) for frames seen again, when a caller of the
functions here passes frames without tables: a shape matched against several others in a row
pays its table once (issue 13, sixth part). The built-in matchers pass the prepared shapes' own
tables (:attr:`hiercorr.prepared.PreparedShape.triples`, computed by the preparation) instead."""

_tables: OrderedDict[bytes, NDArray[np.float64]] = OrderedDict()
_tables_lock = threading.Lock()


def _frames_key(frames: Frames) -> bytes:
    """A digest of the frames' exact contents (shapes, dtypes and bytes)."""
    h = hashlib.blake2b(digest_size=20)
    for a in frames:
        arr = np.ascontiguousarray(a)
        h.update(f"{arr.dtype.str}{arr.shape}".encode())
        h.update(arr.tobytes())
    return h.digest()


def _table(frames: Frames) -> NDArray[np.float64]:
    """:func:`hiercorr.orientation.triple_table` of ``frames``, from the cache when the same
    frames (to the bit) were seen lately; read-only."""
    key = _frames_key(frames)
    with _tables_lock:
        hit = _tables.get(key)
        if hit is not None:
            _tables.move_to_end(key)
            return hit
    table = triple_table(*frames)
    table.flags.writeable = False
    with _tables_lock:
        _tables[key] = table
        while len(_tables) > TABLE_CACHE_SIZE:
            _tables.popitem(last=False)
    return table


def triple_tables(frames_s: Frames | None, frames_t: Frames | None, triples: Tables | None = None) -> Tables | None:
    """The triple tables of both shapes (None without both frames): ``triples`` when given (a
    prepared shape's :attr:`~hiercorr.prepared.PreparedShape.triples`, or any tables as
    :func:`hiercorr.orientation.triple_table` makes them, exactly antisymmetric), else computed
    once a match and kept for the last :data:`TABLE_CACHE_SIZE` frames seen (read-only).

    Raises
    ------
    SolverError
        If a given table is not (k, k, k) for its shape's k keypoints.
    """
    if frames_s is None or frames_t is None:
        return None
    if triples is None:
        return _table(frames_s), _table(frames_t)
    for table, frames, side in zip(triples, (frames_s, frames_t), ("source", "target")):
        k = frames[1].shape[0]
        if np.shape(table) != (k, k, k):
            raise SolverError(f"the {side}'s triple table must be ({k}, {k}, {k}) for its {k} keypoints, "
                              f"got {np.shape(table)}")
    return triples


Grown = tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64], float]
"""A grown hypothesis: source and target pairs, kept (a pair of the matcher's), re-matching cost,
and its margin score (:attr:`ConsistencyParams.choice`)."""


CHOICES = ("size", "margin")
"""How :func:`refine_pairs` compares its grown hypotheses (:attr:`ConsistencyParams.choice`)."""


@dataclass(frozen=True)
class ConsistencyParams:
    """Tolerances and weights of the consistency step (calibrated in docs/calibration.md).

    Attributes
    ----------
    max_geodesic : float
        A pair is trusted when its median geodesic distortion against the other pairs is at most
        this (unit-area units).
    max_orientation : float
        ... and its mean orientation distortion at most this (triple orientations, in [0, 2]).
    orientation_weight : float
        Weight of the orientation distortion in the re-matching cost.
    descriptor_weight : float
        Weight of the (scaled) point descriptor distance in the re-matching cost.
    n_near : int
        Trusted pairs nearest a candidate (on the source) that its orientation triangles use.
    rounds : int
        Passes of trust / re-match (the accepted pairs join the trusted ones).
    n_descriptor : int
        Nearest targets by descriptor added per source keypoint to the seed candidates
        (0: only the matcher's pairs).
    seeds : bool
        Look for the seed set by spectral matching (False: trust the matcher's pairs that
        agree with the consensus of the others).
    assignment_seeds : bool
        With ``seeds``, run the spectral search a second time with the optimal linear
        assignment of the point descriptors in the place of the matcher's pairs (prior 1), and
        grow that seed set as a third hypothesis: a seed set that a matcher's coherent mistake
        (a region matched to the other side) cannot pull towards itself. False is the step
        before the twenty-first session (docs/calibration.md, "Twenty-first session").
    quantile : float
        Quantile of a pair's distortions against the others that is compared with the
        tolerances (0.5, the median; higher is stricter against blocks of wrong pairs).
    choice : {"size", "margin"}
        Which grown hypothesis :func:`refine_pairs` returns. "size": the one with more pairs,
        of two as large the one with the lower mean distortion. "margin": the one with the
        larger sum, over its pairs, of their margins within both tolerances, ``(1 - geodesic /
        max_geodesic) + (1 - orientation / max_orientation)``, each pair's distortions as the
        step measured them when it trusted it (its consensus against the seeds) or accepted it
        (its re-matching distortions against the pairs before it): an MSAC score (Torr and
        Zisserman 2000), which counts the pairs and how well each fits: the default since the
        eighteenth session, which found the dense maps refined from its pairs as good or better
        on every set (docs/calibration.md, "Issue 11, ninth part" and "Eighteenth session";
        the ninth session, with the refiner of its day, had found one shared pair's much worse).
        "size" was the rule before.

    Raises
    ------
    SolverError
        If ``choice`` is not one of :data:`CHOICES`.
    """

    max_geodesic: float = 0.05
    max_orientation: float = 0.3
    orientation_weight: float = 0.5
    descriptor_weight: float = 0.05
    n_near: int = 8
    rounds: int = 2
    n_descriptor: int = 3
    seeds: bool = True
    assignment_seeds: bool = True
    quantile: float = 0.5
    choice: str = "margin"

    def __post_init__(self) -> None:
        if self.choice not in CHOICES:
            raise SolverError(f"the consistency step's choice must be one of {', '.join(CHOICES)}, "
                              f"got {self.choice!r}")


def _check(geo_s: NDArray[np.float64], geo_t: NDArray[np.float64], src: NDArray[np.int64],
           tgt: NDArray[np.int64]) -> None:
    if src.shape != tgt.shape:
        raise SolverError(f"source and target pairs must have the same length, got {src.shape} and {tgt.shape}")
    if src.size and (src.max() >= geo_s.shape[0] or tgt.max() >= geo_t.shape[0] or min(src.min(), tgt.min()) < 0):
        raise SolverError(
            f"pair indices must lie within the keypoints ({geo_s.shape[0]} source, {geo_t.shape[0]} target)"
        )


def pair_consensus(geo_s: ArrayLike, geo_t: ArrayLike, frames_s: Frames | None, frames_t: Frames | None,
                   src: ArrayLike, tgt: ArrayLike, quantile: float = 0.5, *,
                   triples: Tables | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """How much each matched pair disagrees with all the others.

    Parameters
    ----------
    geo_s, geo_t : (k_s, k_s), (k_t, k_t) array_like of float
        Geodesics among each shape's keypoints.
    frames_s, frames_t : Frames or None
        Orientation frames; without them the orientation distortion is 0.
    src, tgt : (M,) array_like of int
        Matched pairs.
    quantile : float
        The quantile of the distortions taken (0.5: the median).
    triples : Tables, optional
        The frames' triple tables, if already computed (:func:`hiercorr.orientation.triple_table`:
        exactly antisymmetric, which the compiled path relies on to read each triple once).

    Returns
    -------
    geodesic : (M,) float64
        ``median_{l != k} |g_s[s_k, s_l] - g_t[t_k, t_l]|`` (0 when M < 2).
    orientation : (M,) float64
        ``median_{l < l', both != k} |T_s(s_k, s_l, s_l') - T_t(t_k, t_l, t_l')|`` (0 when M < 3
        or without frames).
    """
    gs, gt = np.asarray(geo_s, dtype=np.float64), np.asarray(geo_t, dtype=np.float64)
    s, t = np.asarray(src, dtype=np.int64).reshape(-1), np.asarray(tgt, dtype=np.int64).reshape(-1)
    _check(gs, gt, s, t)
    m = s.size
    tab = triple_tables(frames_s, frames_t, triples)
    if _compiled():  # the same numbers, one selection per pair (issue 13, fifth part)
        ts, tt = tab if tab is not None else (None, None)
        return compiled.consensus(gs, gt, ts, tt, s, t, quantile)
    geo = np.zeros(m)
    ori = np.zeros(m)
    if m >= 2:
        diff = np.abs(gs[np.ix_(s, s)] - gt[np.ix_(t, t)])
        geo = np.quantile(diff[~np.eye(m, dtype=bool)].reshape(m, m - 1), quantile, axis=1)  # l != k
    if m >= 3 and tab is not None:
        i1, i2 = _upper(m)
        d = np.abs(tab[0][s[:, None], s[i1], s[i2]] - tab[1][t[:, None], t[i1], t[i2]])  # (m, P)
        ori = np.quantile(d[_without_own(m)].reshape(m, -1), quantile, axis=1)
    return geo, ori


def _compiled() -> bool:
    """Whether the compiled kernels of :mod:`hiercorr.consistency_compiled` are used."""
    return compiled.available()


@lru_cache(maxsize=256)
def _upper_cached(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    i1, i2 = np.triu_indices(n, k=1)
    i1.setflags(write=False)
    i2.setflags(write=False)
    return i1, i2


def _upper(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``np.triu_indices(n, k=1)``, read-only and computed once per ``n`` (the greedy step and
    the re-matching asked for the same few sizes thousands of times a match, issue 13)."""
    return _upper_cached(int(n))


@lru_cache(maxsize=64)
def _without_own_cached(m: int) -> NDArray[np.bool_]:
    i1, i2 = _upper(m)
    k = np.arange(m)[:, None]
    sel = (i1[None, :] != k) & (i2[None, :] != k)
    sel.setflags(write=False)
    return sel


def _without_own(m: int) -> NDArray[np.bool_]:
    """(m, C(m, 2)) bool: for each pair k, the triangles (l < l') of :func:`_upper` without it."""
    return _without_own_cached(int(m))


def _greedy(cand_s: NDArray[np.int64], cand_t: NDArray[np.int64], vec: NDArray[np.float64],
            dist_ok: NDArray[np.bool_], tab: Tables | None, max_orientation: float,
            n_check: int = 12) -> NDArray[np.int64]:
    """Greedy discretisation of a spectral-matching vector: one-to-one, pairwise consistent in
    geodesics, and (with frames) each new pair's mean orientation distortion over triangles
    with the first ``n_check`` chosen pairs at most ``max_orientation``."""
    alive = vec > 1e-9
    chosen: list[int] = []
    order = np.lexsort((np.arange(vec.size), -np.round(vec, 12)))
    if _compiled() and 1 <= n_check * (n_check - 1) // 2 <= compiled.PAIRWISE_BLOCK:  # the same choice, compiled
        tab_s, tab_t = tab if tab is not None else (None, None)
        return compiled.greedy(cand_s, cand_t, order, alive, dist_ok, tab_s, tab_t, max_orientation, n_check)
    for a in order:
        if not alive[a]:
            continue
        if tab is not None and len(chosen) >= 2:
            c = np.asarray(chosen[:n_check])
            i1, i2 = _upper(c.size)
            ts = tab[0][cand_s[a], cand_s[c[i1]], cand_s[c[i2]]]
            tt = tab[1][cand_t[a], cand_t[c[i1]], cand_t[c[i2]]]
            if float(np.abs(ts - tt).mean()) > max_orientation:
                alive[a] = False
                continue
        chosen.append(int(a))
        alive &= (cand_s != cand_s[a]) & (cand_t != cand_t[a]) & dist_ok[a]
    return np.asarray(chosen, dtype=np.int64)


def orientation_agreement(tab: Tables, s: NDArray[np.int64], t: NDArray[np.int64]) -> float:
    """Mean of ``T_s * T_t`` over all triples of the pairs ``(s[i], t[i])``: > 0 direct, < 0 a
    mirror image (every triple's orientation flipped); 0 for fewer than 3 pairs.

    Parameters
    ----------
    tab : Tables
        The two shapes' triple tables (:func:`triple_tables`).
    s, t : (m,) int64
        Source and target keypoints of the pairs.

    Returns
    -------
    float
        In [-1, 1].
    """
    if s.size < 3:
        return 0.0
    if _compiled():  # the same products in the same order
        return float(np.mean(compiled.agreement_products(tab[0], tab[1], s, t)))
    ts = tab[0][np.ix_(s, s, s)]
    tt = tab[1][np.ix_(t, t, t)]
    i, j = _upper(s.size)
    upper = np.arange(s.size)[None, :] > j[:, None]  # (C(m, 2), m): the triples i < j < k
    return float(np.mean((ts[i, j] * tt[i, j])[upper]))


DENSE_EIGEN_BELOW = 64
"""Spectral matching takes the leading eigenvector by a full ``eigh`` below this many
candidates, by ARPACK (Lanczos from the all-ones vector, to machine precision) from there: one
vector of a ~400 x 400 matrix in ~2 ms instead of every vector in ~40-600 ms (issue 13)."""


def leading_eigenvector(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """The unit eigenvector of the largest eigenvalue of a symmetric matrix, deterministically.

    Parameters
    ----------
    a : (P, P) float64
        Symmetric.

    Returns
    -------
    (P,) float64
        Up to sign (callers of a nonnegative matrix take ``abs``, the Perron vector).
    """
    p = a.shape[0]
    if p >= DENSE_EIGEN_BELOW:
        try:
            _, vec = eigsh(a, k=1, which="LA", v0=np.ones(p), tol=0.0)
            return np.asarray(vec[:, 0], dtype=np.float64)
        except ArpackNoConvergence:  # pragma: no cover (a near-degenerate top eigenvalue)
            log.debug("ARPACK did not converge on a %d x %d spectral-matching matrix; using eigh", p, p)
    return np.linalg.eigh(a)[1][:, -1]


def consistent_seeds(geo_s: ArrayLike, geo_t: ArrayLike, frames_s: Frames | None, frames_t: Frames | None,
                     cand_s: ArrayLike, cand_t: ArrayLike, prior: ArrayLike, sigma: float,
                     max_orientation: float = 0.3, *, triples: Tables | None = None,
                     ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """A large set of candidate pairs that agree with each other in geodesics and orientation.

    Spectral matching: ``W[a, b] = max(0, 1 - |g_s[i_a, i_b] - g_t[j_a, j_b]| / (2 sigma))``
    for candidates ``a = (i_a, j_a)``, ``b`` that share no keypoint, ``W[a, a] = prior[a]``;
    the leading eigenvector of W is discretised greedily (largest first, one-to-one, every new
    pair within ``2 sigma`` of those chosen). With frames, a set whose triples flip orientation
    (a mirror image) is set aside and the search repeated once without its pairs.

    Parameters
    ----------
    geo_s, geo_t : (k_s, k_s), (k_t, k_t) array_like of float
    frames_s, frames_t : Frames or None
    cand_s, cand_t : (P,) array_like of int
        Candidate pairs (distinct).
    prior : (P,) array_like of float
        Unary affinity of each candidate (e.g. 1 for the matcher's pairs, less for the others).
    sigma : float
        Geodesic tolerance (unit-area units).
    max_orientation : float
        Orientation tolerance of the greedy step.
    triples : Tables, optional
        The frames' triple tables, if already computed.

    Returns
    -------
    (S,), (S,) int64
        The seed pairs, most confident first (empty when no orientation-keeping set is found).
    """
    gs, gt = np.asarray(geo_s, dtype=np.float64), np.asarray(geo_t, dtype=np.float64)
    cs, ct = np.asarray(cand_s, dtype=np.int64), np.asarray(cand_t, dtype=np.int64)
    _check(gs, gt, cs, ct)
    if cs.size == 0:
        return cs, ct
    if _compiled():  # the same two matrices in one pass
        compat, dist_ok = compiled.seed_matrices(gs, gt, cs, ct, np.broadcast_to(np.asarray(prior, dtype=np.float64),
                                                                                  cs.shape), sigma)
    else:
        dist = np.abs(gs[np.ix_(cs, cs)] - gt[np.ix_(ct, ct)])
        clash = (cs[:, None] == cs[None, :]) | (ct[:, None] == ct[None, :])
        compat = np.where(clash, 0.0, np.maximum(0.0, 1.0 - dist / (2.0 * sigma)))
        dist_ok = (dist <= 2.0 * sigma) & ~clash
        np.fill_diagonal(compat, np.asarray(prior, dtype=np.float64))
    tab = triple_tables(frames_s, frames_t, triples)
    active = np.ones(cs.size, dtype=bool)
    for _ in range(2 if tab is not None else 1):
        idx = np.flatnonzero(active)
        if idx.size < 3:
            break
        vec = np.abs(leading_eigenvector(compat[np.ix_(idx, idx)]))  # the Perron vector has one sign
        pick = idx[_greedy(cs[idx], ct[idx], vec, dist_ok[np.ix_(idx, idx)], tab, max_orientation)]
        if tab is None or orientation_agreement(tab, cs[pick], ct[pick]) >= 0:
            return cs[pick], ct[pick]
        log.debug("seed set of %d pairs is a mirror image; searching again without it", pick.size)
        active[pick] = False
    return cs[:0], ct[:0]


def trusted_mask(geodesic: ArrayLike, orientation: ArrayLike, params: ConsistencyParams) -> NDArray[np.bool_]:
    """Pairs within both tolerances of ``params``: (M,) bool."""
    return (np.asarray(geodesic) <= params.max_geodesic) & (np.asarray(orientation) <= params.max_orientation)


def rematch_costs(geo_s: NDArray[np.float64], geo_t: NDArray[np.float64], frames_s: Frames | None,
                  frames_t: Frames | None, rows: NDArray[np.int64], cols: NDArray[np.int64],
                  anchors_s: NDArray[np.int64], anchors_t: NDArray[np.int64], n_near: int, *,
                  triples: Tables | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Distortion of every candidate pair (rows x cols) against the trusted anchor pairs.

    ``triples``: the frames' triple tables, if already computed.

    Returns
    -------
    geodesic : (n, m) float64
        ``mean_a |g_s[i, a] - g_t[j, b]|`` over all anchor pairs (a, b).
    orientation : (n, m) float64
        ``mean |T_s(i, a, a') - T_t(j, b, b')|`` over the pairs of the ``n_near`` anchors
        nearest ``i``; 0 without frames or with fewer than two anchors.
    """
    ga, gb = geo_s[np.ix_(rows, anchors_s)], geo_t[np.ix_(cols, anchors_t)]  # (n, a), (m, a)
    if _compiled() and 0 < anchors_s.size <= compiled.PAIRWISE_BLOCK:  # the same means, no (n, m, a) temporary
        geo = compiled.mean_abs_diff(ga, gb)
    else:
        geo = np.abs(ga[:, None, :] - gb[None, :, :]).mean(axis=2)
    ori = np.zeros_like(geo)
    tab = triple_tables(frames_s, frames_t, triples)
    if tab is None or anchors_s.size < 2:
        return geo, ori
    # every row at once: its n_near anchors nearest on the source (ties by anchor index), the
    # pairs of them, and the (n, m, p) distortions, reduced along p as row by row before
    d = np.round(ga, 9)  # (n, a)
    near = np.lexsort((np.broadcast_to(anchors_s, d.shape), d), axis=-1)[:, : max(n_near, 2)]
    i1, i2 = _upper(near.shape[1])
    p1, p2 = anchors_s[near[:, i1]], anchors_s[near[:, i2]]  # (n, p) source anchors
    q1, q2 = anchors_t[near[:, i1]], anchors_t[near[:, i2]]  # (n, p) their target partners
    if _compiled():
        if p1.shape[1] <= compiled.PAIRWISE_BLOCK:  # the distortions and their mean in one pass
            return geo, compiled.rematch_mean(tab[0], tab[1], rows, cols, p1, p2, q1, q2)
        dist = compiled.rematch_orientation(tab[0], tab[1], rows, cols, p1, p2, q1, q2)
    else:
        ts = tab[0][rows[:, None], p1, p2]  # (n, p)
        tt = tab[1][cols[None, :, None], q1[:, None, :], q2[:, None, :]]  # (n, m, p)
        # C order before the reduction: numpy's gather lays (n, m, p) out with n fastest, and
        # a mean over a strided axis sums in another order than the contiguous rows of before
        dist = np.ascontiguousarray(np.abs(tt - ts[:, None, :]))
    return geo, dist.mean(axis=2)


def _descriptor_distances(ds: NDArray[np.float64], dt: NDArray[np.float64], scale: float) -> NDArray[np.float64]:
    """(k_s, k_t): ``||ds[i] - dt[j]|| / scale``, once a match: the seed candidates and every
    re-matching round read it (the rounds' rows x cols blocks of it are, to the bit, what they
    computed for themselves before issue 13's fifth part)."""
    if _compiled() and ds.shape[1] <= compiled.PAIRWISE_BLOCK:  # the same norms without temporaries
        return compiled.row_distances(ds, dt) / float(scale)
    out = np.empty((ds.shape[0], dt.shape[0]))
    rows = max(1, 32768 // max(dt.size, 1))  # blocks of <= 256 kB: a (k_s, k_t, d) temporary is ~7 MB
    for i in range(0, ds.shape[0], rows):  # each entry is reduced along d exactly as in one block
        out[i:i + rows] = np.linalg.norm(ds[i:i + rows, None, :] - dt[None, :, :], axis=2)
    return out / float(scale)


def _candidates(d: NDArray[np.float64], s: NDArray[np.int64], t: NDArray[np.int64],
                n_descriptor: int) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """The matcher's pairs (prior 1) and each source keypoint's nearest targets by descriptor
    (prior ``exp(-distance / scale) / 2``; ``d`` from :func:`_descriptor_distances`), in the
    order of (source, target); a pair that is both keeps the matcher's prior."""
    n_t = max(d.shape[1], int(t.max()) + 1 if t.size else 0)
    cs, ct, prior = s, t, np.ones(s.size)
    if n_descriptor > 0 and d.shape[0] and d.shape[1]:
        k = min(int(n_descriptor), d.shape[1])
        near = np.argsort(d, axis=1, kind="stable")[:, :k]
        rows = np.repeat(np.arange(d.shape[0], dtype=np.int64), k)
        cols = near.ravel().astype(np.int64)
        cs, ct = np.concatenate([s, rows]), np.concatenate([t, cols])
        prior = np.concatenate([prior, 0.5 * np.exp(-d[rows, cols])])
    code, first = np.unique(cs * n_t + ct, return_index=True)  # sorted pairs, each one's first entry
    return code // n_t, code % n_t, prior[first]


def refine_pairs(geo_s: ArrayLike, geo_t: ArrayLike, frames_s: Frames | None, frames_t: Frames | None,
                 desc_s: ArrayLike, desc_t: ArrayLike, src: ArrayLike, tgt: ArrayLike,
                 params: ConsistencyParams, scale: float = 1.0, *, triples: Tables | None = None,
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64]]:
    """Drop the pairs that disagree with the consensus, re-match the rest, cover the shape.

    Up to three hypotheses are grown (trusted pairs, then re-matching): from the matcher's own
    pairs, (``params.seeds``) from the spectral seed set around them and
    (``params.assignment_seeds``) from the one around the descriptors' optimal linear
    assignment; a hypothesis whose trusted pairs are a mirror image as a whole (mean ``T_s T_t``
    over their triples < 0) is refused, and of the others the one ``params.choice`` prefers is
    returned: by default the one with the larger sum of margins (:func:`_choose`).

    Parameters
    ----------
    geo_s, geo_t : (k_s, k_s), (k_t, k_t) array_like of float
        Geodesics among each shape's keypoints.
    frames_s, frames_t : Frames or None
        Orientation frames (without them only geodesics are used).
    desc_s, desc_t : (k_s, d), (k_t, d) array_like of float
        Point descriptors.
    src, tgt : (M,) array_like of int
        The matcher's pairs.
    params : ConsistencyParams
    scale : float
        Descriptor distances are divided by it.
    triples : Tables, optional
        The frames' triple tables (:func:`hiercorr.orientation.triple_table`), if already
        computed; every orientation the step reads comes from them.

    Returns
    -------
    src, tgt : (M',) int64
        The trusted pairs of the input (in input order), then the accepted new pairs.
    kept : (M',) bool
        True for a pair of the input, False for a new one.
    cost : (M',) float64
        The re-matching cost of each new pair, 0 for a kept one.
    """
    gs, gt = np.asarray(geo_s, dtype=np.float64), np.asarray(geo_t, dtype=np.float64)
    ds, dt = np.asarray(desc_s, dtype=np.float64), np.asarray(desc_t, dtype=np.float64)
    s, t = np.asarray(src, dtype=np.int64).reshape(-1), np.asarray(tgt, dtype=np.int64).reshape(-1)
    _check(gs, gt, s, t)
    tab = triple_tables(frames_s, frames_t, triples)  # every triple orientation, once
    if ds.ndim != 2 or dt.ndim != 2 or ds.shape[0] != gs.shape[0] or dt.shape[0] != gt.shape[0] \
            or ds.shape[1] != dt.shape[1]:
        raise SolverError(f"descriptors must be (k_s, d) and (k_t, d) rows of the keypoints "
                          f"({gs.shape[0]}, {gt.shape[0]}), got {ds.shape} and {dt.shape}")
    dd = _descriptor_distances(ds, dt, scale)  # every descriptor distance, once
    hypotheses = [(s, t)]  # the matcher's own pairs ...
    if params.seeds:  # ... the seed set of the spectral search around them ...
        priors = [(s, t)]
        if params.assignment_seeds and dd.size:  # ... and around the descriptors' own assignment
            rows, cols = linear_sum_assignment(dd)
            priors.append((rows.astype(np.int64), cols.astype(np.int64)))
        for prior_s, prior_t in priors:
            cand_s, cand_t, prior = _candidates(dd, prior_s, prior_t, params.n_descriptor)
            hypotheses.append(consistent_seeds(gs, gt, frames_s, frames_t, cand_s, cand_t, prior,
                                               params.max_geodesic, params.max_orientation, triples=tab))
    outs = [out for out in (_grow(gs, gt, frames_s, frames_t, dd, s, t, seed_s, seed_t, params, tab)
                            for seed_s, seed_t in hypotheses) if out is not None]
    if not outs:  # too few pairs to form a consensus: leave the matcher's answer alone
        return s, t, np.ones(s.size, dtype=bool), np.zeros(s.size)
    best = _choose(gs, gt, frames_s, frames_t, outs, params, tab)
    log.debug("consistency: kept %d of %d pairs, %d in all", int(best[2].sum()), s.size, best[0].size)
    return best[0], best[1], best[2], best[3]


def _choose(gs: NDArray[np.float64], gt: NDArray[np.float64], frames_s: Frames | None, frames_t: Frames | None,
            outs: list[Grown], params: ConsistencyParams, tab: Tables | None) -> Grown:
    """The grown hypothesis ``params.choice`` prefers. "margin": the larger sum of margins (an
    MSAC score from the grows' own distortions, no new measurement), the first on a tie.
    "size": the larger consistent answer (a consensus count, as in RANSAC); of two as large, the
    one with the lower mean distortion (in units of the tolerances), the first on a tie; the
    distortion is only computed where it decides (issue 13)."""
    if params.choice == "margin":
        return max(outs, key=lambda out: out[4])  # max keeps the first of equal scores
    size = max(out[0].size for out in outs)
    tied = [out for out in outs if out[0].size == size]
    best = tied[0]
    if any(not (np.array_equal(o[0], best[0]) and np.array_equal(o[1], best[1])) for o in tied[1:]):
        spread = []
        for out in tied:
            g, o = pair_consensus(gs, gt, frames_s, frames_t, out[0], out[1], params.quantile, triples=tab)
            spread.append(float(np.mean(g) / params.max_geodesic + np.mean(o) / params.max_orientation))
        best = tied[int(np.argmin(spread))]
    return best


def _margins(geo: NDArray[np.float64], ori: NDArray[np.float64], params: ConsistencyParams) -> float:
    """Sum of the pairs' margins within both tolerances (0 for a pair at or past one)."""
    return float(np.sum(np.maximum(0.0, 1.0 - geo / params.max_geodesic)
                        + np.maximum(0.0, 1.0 - ori / params.max_orientation)))


def _grow(gs: NDArray[np.float64], gt: NDArray[np.float64], frames_s: Frames | None, frames_t: Frames | None,
          dd: NDArray[np.float64], s: NDArray[np.int64], t: NDArray[np.int64],
          seed_s: NDArray[np.int64], seed_t: NDArray[np.int64], params: ConsistencyParams,
          tab: Tables | None = None) -> Grown | None:
    """Trust the seeds that agree with the others, then re-match the rest against them (``dd``:
    the scaled descriptor distances of :func:`_descriptor_distances`); with the margins of the
    pairs trusted and accepted, as measured here."""
    if seed_s.size == 0:
        return None
    geo, ori = pair_consensus(gs, gt, frames_s, frames_t, seed_s, seed_t, params.quantile, triples=tab)
    trust = trusted_mask(geo, ori, params)
    if trust.sum() < 3:
        return None
    if tab is not None and orientation_agreement(tab, seed_s[trust], seed_t[trust]) < 0:
        return None  # a mirror image as a whole: consistent in geodesics, flipped in orientation
    score = _margins(geo[trust], ori[trust], params)
    # the matcher's trusted pairs first (in their order), then the seeds it did not find
    seed_s, seed_t = seed_s[trust], seed_t[trust]
    n_t = gt.shape[0]  # a pair as one integer code, to compare the two lists of pairs
    seed_codes, found_codes = seed_s * n_t + seed_t, s * n_t + t
    in_order = np.isin(found_codes, seed_codes)
    extra = ~np.isin(seed_codes, found_codes)
    out_s = np.concatenate([s[in_order], seed_s[extra]])
    out_t = np.concatenate([t[in_order], seed_t[extra]])
    n_kept = int(in_order.sum())
    cost = np.zeros(out_s.size)
    free_s, free_t = np.ones(gs.shape[0], dtype=bool), np.ones(n_t, dtype=bool)
    for _ in range(params.rounds):
        free_s[out_s], free_t[out_t] = False, False
        rows, cols = np.flatnonzero(free_s), np.flatnonzero(free_t)  # the unmatched keypoints, ascending
        if rows.size == 0 or cols.size == 0:
            break
        g, o = rematch_costs(gs, gt, frames_s, frames_t, rows, cols, out_s, out_t, params.n_near, triples=tab)
        desc = dd[np.ix_(rows, cols)]
        c = g + params.orientation_weight * o + params.descriptor_weight * desc
        r, k = linear_sum_assignment(c)
        ok = (g[r, k] <= params.max_geodesic) & (o[r, k] <= params.max_orientation)
        if not ok.any():
            break
        out_s = np.concatenate([out_s, rows[r[ok]]])
        out_t = np.concatenate([out_t, cols[k[ok]]])
        cost = np.concatenate([cost, c[r[ok], k[ok]]])
        score += _margins(g[r[ok], k[ok]], o[r[ok], k[ok]], params)
    kept = np.zeros(out_s.size, dtype=bool)
    kept[:n_kept] = True
    return out_s, out_t, kept, cost, score
