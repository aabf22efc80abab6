"""The consistency step as main had it before issue 13's fifth part (commit b131dd6), kept verbatim
(docstrings dropped) as the reference that ``tests/test_consistency_compiled.py`` pins the
rewritten step to, bit for bit, and that ``benchmarks/bench_matching.py --consistency-ab`` times
the rewritten step against. Not part of the library: do not import it from ``hiercorr``.
One change since: its triple table is made exactly antisymmetric from main's entries at
``x < y < z`` (:func:`hiercorr.orientation.symmetric_mean`), as the library's has been since the
eighth session (the step reads a triple's value from one ordering of it); and the twenty-first
session's third hypothesis, a seed set searched around the descriptors' optimal linear assignment
(``ConsistencyParams.assignment_seeds``), written here the plain way."""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment
from scipy.sparse.linalg import ArpackNoConvergence, eigsh

from hiercorr.consistency import ConsistencyParams, _choose
from hiercorr.errors import SolverError
from hiercorr.orientation import symmetric_mean

log = logging.getLogger(__name__)

Frames = tuple[NDArray[np.float64], NDArray[np.float64]]
Tables = tuple[NDArray[np.float64], NDArray[np.float64]]
DENSE_EIGEN_BELOW = 64


def triple_table(directions: ArrayLike, normals: ArrayLike) -> NDArray[np.float64]:
    g = np.asarray(directions, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    o = np.matmul(g, np.cross(g, n[:, None, :]).transpose(0, 2, 1))  # (k, k, k): o[p, q, q']
    t = o + o.transpose(2, 0, 1)  # o_x(y, z) + o_y(z, x)
    t += o.transpose(1, 2, 0)  # + o_z(x, y)
    t /= 3.0
    return symmetric_mean(t)  # the eighth session's table: exactly antisymmetric (main's entries at x < y < z)


def triple_tables(frames_s: Frames | None, frames_t: Frames | None, triples: Tables | None = None) -> Tables | None:
    if frames_s is None or frames_t is None:
        return None
    return triples if triples is not None else (triple_table(*frames_s), triple_table(*frames_t))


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
    gs, gt = np.asarray(geo_s, dtype=np.float64), np.asarray(geo_t, dtype=np.float64)
    s, t = np.asarray(src, dtype=np.int64).reshape(-1), np.asarray(tgt, dtype=np.int64).reshape(-1)
    _check(gs, gt, s, t)
    m = s.size
    geo = np.zeros(m)
    ori = np.zeros(m)
    if m >= 2:
        diff = np.abs(gs[np.ix_(s, s)] - gt[np.ix_(t, t)])
        geo = np.quantile(diff[~np.eye(m, dtype=bool)].reshape(m, m - 1), quantile, axis=1)  # l != k
    tab = triple_tables(frames_s, frames_t, triples)
    if m >= 3 and tab is not None:
        i1, i2 = np.triu_indices(m, k=1)
        d = np.abs(tab[0][s[:, None], s[i1], s[i2]] - tab[1][t[:, None], t[i1], t[i2]])  # (m, P)
        k = np.arange(m)[:, None]
        sel = (i1[None, :] != k) & (i2[None, :] != k)  # (m, P): triangles without pair k
        ori = np.quantile(d[sel].reshape(m, -1), quantile, axis=1)
    return geo, ori


def _greedy(cand_s: NDArray[np.int64], cand_t: NDArray[np.int64], vec: NDArray[np.float64],
            dist_ok: NDArray[np.bool_], tab: Tables | None, max_orientation: float,
            n_check: int = 12) -> NDArray[np.int64]:
    alive = vec > 1e-9
    chosen: list[int] = []
    order = np.lexsort((np.arange(vec.size), -np.round(vec, 12)))
    for a in order:
        if not alive[a]:
            continue
        if tab is not None and len(chosen) >= 2:
            c = np.asarray(chosen[:n_check])
            i1, i2 = np.triu_indices(c.size, k=1)
            ts = tab[0][cand_s[a], cand_s[c[i1]], cand_s[c[i2]]]
            tt = tab[1][cand_t[a], cand_t[c[i1]], cand_t[c[i2]]]
            if float(np.abs(ts - tt).mean()) > max_orientation:
                alive[a] = False
                continue
        chosen.append(int(a))
        alive &= (cand_s != cand_s[a]) & (cand_t != cand_t[a]) & dist_ok[a]
    return np.asarray(chosen, dtype=np.int64)


def _orientation_agreement(tab: Tables, s: NDArray[np.int64], t: NDArray[np.int64]) -> float:
    if s.size < 3:
        return 0.0
    ts = tab[0].take(s, axis=0).take(s, axis=1).take(s, axis=2)
    tt = tab[1].take(t, axis=0).take(t, axis=1).take(t, axis=2)
    i, j = np.triu_indices(s.size, k=1)
    upper = np.arange(s.size)[None, :] > j[:, None]  # (C(m, 2), m): the triples i < j < k
    return float(np.mean((ts[i, j] * tt[i, j])[upper]))


def leading_eigenvector(a: NDArray[np.float64]) -> NDArray[np.float64]:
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
    gs, gt = np.asarray(geo_s, dtype=np.float64), np.asarray(geo_t, dtype=np.float64)
    cs, ct = np.asarray(cand_s, dtype=np.int64), np.asarray(cand_t, dtype=np.int64)
    _check(gs, gt, cs, ct)
    if cs.size == 0:
        return cs, ct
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
        if tab is None or _orientation_agreement(tab, cs[pick], ct[pick]) >= 0:
            return cs[pick], ct[pick]
        log.debug("seed set of %d pairs is a mirror image; searching again without it", pick.size)
        active[pick] = False
    return cs[:0], ct[:0]


def trusted_mask(geodesic: ArrayLike, orientation: ArrayLike, params: ConsistencyParams) -> NDArray[np.bool_]:
    return (np.asarray(geodesic) <= params.max_geodesic) & (np.asarray(orientation) <= params.max_orientation)


def rematch_costs(geo_s: NDArray[np.float64], geo_t: NDArray[np.float64], frames_s: Frames | None,
                  frames_t: Frames | None, rows: NDArray[np.int64], cols: NDArray[np.int64],
                  anchors_s: NDArray[np.int64], anchors_t: NDArray[np.int64], n_near: int, *,
                  triples: Tables | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    geo = np.abs(geo_s[np.ix_(rows, anchors_s)][:, None, :] - geo_t[np.ix_(cols, anchors_t)][None, :, :]).mean(axis=2)
    ori = np.zeros_like(geo)
    tab = triple_tables(frames_s, frames_t, triples)
    if tab is None or anchors_s.size < 2:
        return geo, ori
    for a, i in enumerate(rows):
        d = geo_s[i, anchors_s]
        near = np.lexsort((anchors_s, np.round(d, 9)))[: max(n_near, 2)]
        i1, i2 = np.triu_indices(near.size, k=1)
        p1, p2 = near[i1], near[i2]
        ts = tab[0][i, anchors_s[p1], anchors_s[p2]]  # (p,)
        tt = tab[1][cols[:, None], anchors_t[p1][None, :], anchors_t[p2][None, :]]  # (m, p)
        ori[a] = np.abs(tt - ts[None, :]).mean(axis=1)
    return geo, ori


def _candidates(ds: NDArray[np.float64], dt: NDArray[np.float64], s: NDArray[np.int64], t: NDArray[np.int64],
                n_descriptor: int, scale: float) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    pairs = {(int(a), int(b)): 1.0 for a, b in zip(s, t)}
    if n_descriptor > 0 and ds.shape[0] and dt.shape[0]:
        d = np.linalg.norm(ds[:, None, :] - dt[None, :, :], axis=2) / float(scale)
        k = min(int(n_descriptor), dt.shape[0])
        near = np.argsort(d, axis=1, kind="stable")[:, :k]
        for i in range(ds.shape[0]):
            for j in near[i]:
                pairs.setdefault((i, int(j)), 0.5 * float(np.exp(-d[i, j])))
    keys = sorted(pairs)
    cs = np.array([a for a, _ in keys], dtype=np.int64)
    ct = np.array([b for _, b in keys], dtype=np.int64)
    return cs, ct, np.array([pairs[k] for k in keys])


def refine_pairs(geo_s: ArrayLike, geo_t: ArrayLike, frames_s: Frames | None, frames_t: Frames | None,
                 desc_s: ArrayLike, desc_t: ArrayLike, src: ArrayLike, tgt: ArrayLike,
                 params: ConsistencyParams, scale: float = 1.0, *, triples: Tables | None = None,
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64]]:
    gs, gt = np.asarray(geo_s, dtype=np.float64), np.asarray(geo_t, dtype=np.float64)
    ds, dt = np.asarray(desc_s, dtype=np.float64), np.asarray(desc_t, dtype=np.float64)
    s, t = np.asarray(src, dtype=np.int64).reshape(-1), np.asarray(tgt, dtype=np.int64).reshape(-1)
    _check(gs, gt, s, t)
    tab = triple_tables(frames_s, frames_t, triples)  # every triple orientation, once
    hypotheses = [(s, t)]  # the matcher's own pairs ...
    if params.seeds:  # ... and the seed set of the spectral search
        cand_s, cand_t, prior = _candidates(ds, dt, s, t, params.n_descriptor, scale)
        hypotheses.append(consistent_seeds(gs, gt, frames_s, frames_t, cand_s, cand_t, prior,
                                           params.max_geodesic, params.max_orientation, triples=tab))
        if params.assignment_seeds and ds.shape[0] and dt.shape[0]:  # ... and the one around the assignment
            d = np.linalg.norm(ds[:, None, :] - dt[None, :, :], axis=2) / float(scale)
            rows, cols = linear_sum_assignment(d)
            cand_s, cand_t, prior = _candidates(ds, dt, rows.astype(np.int64), cols.astype(np.int64),
                                                params.n_descriptor, scale)
            hypotheses.append(consistent_seeds(gs, gt, frames_s, frames_t, cand_s, cand_t, prior,
                                               params.max_geodesic, params.max_orientation, triples=tab))
    outs = [out for out in (_grow(gs, gt, frames_s, frames_t, ds, dt, s, t, seed_s, seed_t, params, scale, tab)
                            for seed_s, seed_t in hypotheses) if out is not None]
    if not outs:  # too few pairs to form a consensus: leave the matcher's answer alone
        return s, t, np.ones(s.size, dtype=bool), np.zeros(s.size)
    # which answer is kept is main's rule (no compiled kernel of its own; the tie of sizes reads
    # main's consensus, checked against this module's on its own)
    best = _choose(gs, gt, frames_s, frames_t, outs, params, tab)
    log.debug("consistency: kept %d of %d pairs, %d in all", int(best[2].sum()), s.size, best[0].size)
    return best[0], best[1], best[2], best[3]


def _grow(gs: NDArray[np.float64], gt: NDArray[np.float64], frames_s: Frames | None, frames_t: Frames | None,
          ds: NDArray[np.float64], dt: NDArray[np.float64], s: NDArray[np.int64], t: NDArray[np.int64],
          seed_s: NDArray[np.int64], seed_t: NDArray[np.int64], params: ConsistencyParams, scale: float,
          tab: Tables | None = None
          ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], NDArray[np.float64], float] | None:
    if seed_s.size == 0:
        return None
    geo, ori = pair_consensus(gs, gt, frames_s, frames_t, seed_s, seed_t, params.quantile, triples=tab)
    trust = trusted_mask(geo, ori, params)
    if trust.sum() < 3:
        return None
    if tab is not None and _orientation_agreement(tab, seed_s[trust], seed_t[trust]) < 0:
        return None  # a mirror image as a whole: consistent in geodesics, flipped in orientation
    margin = [(1.0 - geo[trust] / params.max_geodesic).clip(0.0) + (1.0 - ori[trust] / params.max_orientation).clip(0.0)]
    # the matcher's trusted pairs first (in their order), then the seeds it did not find
    seed_s, seed_t = seed_s[trust], seed_t[trust]
    seeds = {(int(a), int(b)) for a, b in zip(seed_s, seed_t)}
    found = {(int(a), int(b)) for a, b in zip(s, t)}
    in_order = np.array([(int(a), int(b)) in seeds for a, b in zip(s, t)], dtype=bool)
    extra = np.array([(int(a), int(b)) not in found for a, b in zip(seed_s, seed_t)], dtype=bool)
    out_s = np.concatenate([s[in_order], seed_s[extra]])
    out_t = np.concatenate([t[in_order], seed_t[extra]])
    n_kept = int(in_order.sum())
    cost = np.zeros(out_s.size)
    for _ in range(params.rounds):
        rows = np.setdiff1d(np.arange(gs.shape[0]), out_s)
        cols = np.setdiff1d(np.arange(gt.shape[0]), out_t)
        if rows.size == 0 or cols.size == 0:
            break
        g, o = rematch_costs(gs, gt, frames_s, frames_t, rows, cols, out_s, out_t, params.n_near, triples=tab)
        desc = np.linalg.norm(ds[rows][:, None, :] - dt[cols][None, :, :], axis=2) / float(scale)
        c = g + params.orientation_weight * o + params.descriptor_weight * desc
        r, k = linear_sum_assignment(c)
        ok = (g[r, k] <= params.max_geodesic) & (o[r, k] <= params.max_orientation)
        if not ok.any():
            break
        out_s = np.concatenate([out_s, rows[r[ok]]])
        out_t = np.concatenate([out_t, cols[k[ok]]])
        cost = np.concatenate([cost, c[r[ok], k[ok]]])
        margin.append((1.0 - g[r[ok], k[ok]] / params.max_geodesic).clip(0.0)
                      + (1.0 - o[r[ok], k[ok]] / params.max_orientation).clip(0.0))
    kept = np.zeros(out_s.size, dtype=bool)
    kept[:n_kept] = True
    return out_s, out_t, kept, cost, float(np.concatenate(margin).sum())
