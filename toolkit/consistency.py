"""After the matching: drop the pairs that disagree with the others, re-match, and cover.

A matcher's pairs are mostly right with a few gross errors (a leg matched to the leg on the
other side, a tail to a leg), and the tree leaves some keypoints without a leaf region (issue
11). This module

1. scores every pair against the consensus of the others (:func:`pair_consensus`): its median
   geodesic distortion and its mean orientation distortion over triangles with other pairs;
2. keeps the pairs within both tolerances as *trusted* (:func:`trusted_mask`);
3. matches every other source keypoint against every target keypoint not used by a trusted
   pair, by one linear assignment on the distortion against the trusted pairs, the orientation
   distortion against pairs of them and the descriptor distance (:func:`rematch_costs`), and
   accepts the new pairs that meet the same tolerances (:func:`refine_pairs`).

Pure functions on arrays; the matchers call :func:`refine_pairs`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from .errors import SolverError
from .orientation import triple_orientation

__all__ = ["ConsistencyParams", "pair_consensus", "trusted_mask", "rematch_costs", "refine_pairs"]

log = logging.getLogger(__name__)

Frames = tuple[NDArray[np.float64], NDArray[np.float64]]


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
    """

    max_geodesic: float = 0.05
    max_orientation: float = 0.3
    orientation_weight: float = 0.5
    descriptor_weight: float = 0.05
    n_near: int = 8
    rounds: int = 2


def _check(geo_s: NDArray[np.float64], geo_t: NDArray[np.float64], src: NDArray[np.int64],
           tgt: NDArray[np.int64]) -> None:
    if src.shape != tgt.shape:
        raise SolverError(f"source and target pairs must have the same length, got {src.shape} and {tgt.shape}")
    if src.size and (src.max() >= geo_s.shape[0] or tgt.max() >= geo_t.shape[0] or min(src.min(), tgt.min()) < 0):
        raise SolverError(
            f"pair indices must lie within the keypoints ({geo_s.shape[0]} source, {geo_t.shape[0]} target)"
        )


def pair_consensus(geo_s: ArrayLike, geo_t: ArrayLike, frames_s: Frames | None, frames_t: Frames | None,
                   src: ArrayLike, tgt: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """How much each matched pair disagrees with all the others.

    Parameters
    ----------
    geo_s, geo_t : (k_s, k_s), (k_t, k_t) array_like of float
        Geodesics among each shape's keypoints.
    frames_s, frames_t : Frames or None
        Orientation frames; without them the orientation distortion is 0.
    src, tgt : (M,) array_like of int
        Matched pairs.

    Returns
    -------
    geodesic : (M,) float64
        ``median_{l != k} |g_s[s_k, s_l] - g_t[t_k, t_l]|`` (0 when M < 2).
    orientation : (M,) float64
        ``mean_{l < l', both != k} |T_s(s_k, s_l, s_l') - T_t(t_k, t_l, t_l')|`` (0 when M < 3
        or without frames).
    """
    gs, gt = np.asarray(geo_s, dtype=np.float64), np.asarray(geo_t, dtype=np.float64)
    s, t = np.asarray(src, dtype=np.int64).reshape(-1), np.asarray(tgt, dtype=np.int64).reshape(-1)
    _check(gs, gt, s, t)
    m = s.size
    geo = np.zeros(m)
    ori = np.zeros(m)
    if m >= 2:
        diff = np.abs(gs[np.ix_(s, s)] - gt[np.ix_(t, t)])
        np.fill_diagonal(diff, np.nan)
        geo = np.nanmedian(diff, axis=1)
    if m >= 3 and frames_s is not None and frames_t is not None:
        i1, i2 = np.triu_indices(m, k=1)
        for k in range(m):
            sel = (i1 != k) & (i2 != k)
            ts = triple_orientation(*frames_s, s[k], s[i1[sel]], s[i2[sel]])
            tt = triple_orientation(*frames_t, t[k], t[i1[sel]], t[i2[sel]])
            ori[k] = float(np.abs(ts - tt).mean())
    return geo, ori


def trusted_mask(geodesic: ArrayLike, orientation: ArrayLike, params: ConsistencyParams) -> NDArray[np.bool_]:
    """Pairs within both tolerances of ``params``: (M,) bool."""
    return (np.asarray(geodesic) <= params.max_geodesic) & (np.asarray(orientation) <= params.max_orientation)


def rematch_costs(geo_s: NDArray[np.float64], geo_t: NDArray[np.float64], frames_s: Frames | None,
                  frames_t: Frames | None, rows: NDArray[np.int64], cols: NDArray[np.int64],
                  anchors_s: NDArray[np.int64], anchors_t: NDArray[np.int64], n_near: int,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Distortion of every candidate pair (rows x cols) against the trusted anchor pairs.

    Returns
    -------
    geodesic : (n, m) float64
        ``mean_a |g_s[i, a] - g_t[j, b]|`` over all anchor pairs (a, b).
    orientation : (n, m) float64
        ``mean |T_s(i, a, a') - T_t(j, b, b')|`` over the pairs of the ``n_near`` anchors
        nearest ``i``; 0 without frames or with fewer than two anchors.
    """
    geo = np.abs(geo_s[np.ix_(rows, anchors_s)][:, None, :] - geo_t[np.ix_(cols, anchors_t)][None, :, :]).mean(axis=2)
    ori = np.zeros_like(geo)
    if frames_s is None or frames_t is None or anchors_s.size < 2:
        return geo, ori
    for a, i in enumerate(rows):
        d = geo_s[i, anchors_s]
        near = np.lexsort((anchors_s, np.round(d, 9)))[: max(n_near, 2)]
        i1, i2 = np.triu_indices(near.size, k=1)
        p1, p2 = near[i1], near[i2]
        ts = triple_orientation(*frames_s, i, anchors_s[p1], anchors_s[p2])  # (p,)
        tt = triple_orientation(*frames_t, cols[:, None], anchors_t[p1][None, :], anchors_t[p2][None, :])
        ori[a] = np.abs(tt - ts[None, :]).mean(axis=1)
    return geo, ori


def refine_pairs(geo_s: ArrayLike, geo_t: ArrayLike, frames_s: Frames | None, frames_t: Frames | None,
                 desc_s: ArrayLike, desc_t: ArrayLike, src: ArrayLike, tgt: ArrayLike,
                 params: ConsistencyParams, scale: float = 1.0,
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64]]:
    """Drop the pairs that disagree with the consensus, re-match the rest, cover the shape.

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
    geo, ori = pair_consensus(gs, gt, frames_s, frames_t, s, t)
    trust = trusted_mask(geo, ori, params)
    if trust.sum() < 3:  # too few to form a consensus: leave the matcher's answer alone
        return s, t, np.ones(s.size, dtype=bool), np.zeros(s.size)
    out_s, out_t = s[trust], t[trust]
    n_kept = out_s.size
    cost = np.zeros(n_kept)
    for _ in range(params.rounds):
        rows = np.setdiff1d(np.arange(gs.shape[0]), out_s)
        cols = np.setdiff1d(np.arange(gt.shape[0]), out_t)
        if rows.size == 0 or cols.size == 0:
            break
        g, o = rematch_costs(gs, gt, frames_s, frames_t, rows, cols, out_s, out_t, params.n_near)
        desc = np.linalg.norm(ds[rows][:, None, :] - dt[cols][None, :, :], axis=2) / float(scale)
        c = g + params.orientation_weight * o + params.descriptor_weight * desc
        r, k = linear_sum_assignment(c)
        ok = (g[r, k] <= params.max_geodesic) & (o[r, k] <= params.max_orientation)
        if not ok.any():
            break
        out_s = np.concatenate([out_s, rows[r[ok]]])
        out_t = np.concatenate([out_t, cols[k[ok]]])
        cost = np.concatenate([cost, c[r[ok], k[ok]]])
    kept = np.zeros(out_s.size, dtype=bool)
    kept[:n_kept] = True
    log.debug("consistency: kept %d of %d pairs, added %d", n_kept, s.size, out_s.size - n_kept)
    return out_s, out_t, kept, cost
