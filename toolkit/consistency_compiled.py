"""Compiled kernels of the consistency step (numba): the reads of the triple tables and the
per-pair quantiles that :mod:`hiercorr.consistency` spent most of its time in (issue 13, fifth
part).

Each kernel gives the numbers of the numpy expression it stands for to the last bit (the same
table entries, the same differences, the same order where an order matters), so the step's
answers do not depend on whether numba is there: :mod:`hiercorr.consistency` calls them when
:func:`available` is True and keeps its numpy expressions otherwise
(``tests/test_consistency_compiled.py`` pins both on real and random inputs).

* :func:`consensus` is ``pair_consensus``'s two quantiles: of ``|g_s[s_k, s_l] - g_t[t_k, t_l]|``
  over ``l != k`` and of ``|T_s(s_k, s_l, s_l') - T_t(t_k, t_l, t_l')|`` over ``l < l'`` both
  ``!= k``, with numpy's default (``"linear"``) quantile rule written out (a selection per row
  instead of ``np.quantile``'s partition along a strided axis); each triple's distortion is read
  once and given to its three pairs, which the tables' exact antisymmetry makes the same numbers
  (eighth session: a third of the reads);
* :func:`agreement_products` is :func:`hiercorr.consistency.orientation_agreement`'s ``T_s T_t`` over the triples
  ``i < j < k`` in lexicographic order (numpy takes their mean, so the sum's order is numpy's);
* :func:`cyclic_mean` is :func:`hiercorr.orientation.triple_table`'s mean of the three views,
  ``(o[x, y, z] + o[y, z, x] + o[z, x, y]) / 3`` summed left to right as numpy does, at
  ``x < y < z``, and written to the five other orderings with their signs
  (:func:`hiercorr.orientation.symmetric_mean`), without numpy's temporaries;
* :func:`seed_matrices` is ``consistent_seeds``' compatibility matrix and its pairwise test;
* :func:`rematch_orientation` is ``rematch_costs``'s ``(n, m, p)`` distortions against pairs of
  the nearest anchors (numpy takes the mean over ``p``);
* :func:`mean_abs_diff` is ``np.abs(x[:, None, :] - y[None, :, :]).mean(axis=2)`` without the
  ``(n, m, p)`` temporary, its sums in numpy's pairwise order (:func:`_pairwise_sum`), and
  :func:`rematch_mean` is :func:`rematch_orientation`'s mean the same way (issue 13, seventh
  part): the anchor and orientation costs of the leaf IQPs and the re-matching's distortions;
* :func:`row_distances` is ``np.linalg.norm(x[:, None, :] - y[None, :, :], axis=2)`` (numpy's
  ``sqrt`` of the pairwise sum of squares) without the temporary: the step's descriptor distances;
* :func:`greedy` is ``consistent_seeds``' greedy discretisation (its mean orientation
  distortions summed in numpy's order), without a Python loop over the candidates.

numba is imported and the kernels wrapped on the first :func:`available` (as in
:mod:`hiercorr.qap_compiled`); a first compile takes a few seconds once per installation
(numba's on-disk cache).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numpy.typing import NDArray

from ._pairwise import PAIRWISE_BLOCK
from ._pairwise import pairwise_sum as _pairwise_sum

__all__ = ["available", "disable", "consensus", "agreement_products", "rematch_orientation", "seed_matrices",
           "cyclic_mean", "mean_abs_diff", "rematch_mean", "greedy", "row_distances", "PAIRWISE_BLOCK", "ONCE_UP_TO"]

log = logging.getLogger(__name__)

_KERNELS = ("_select", "_pair_in", "_order_pair", "_quantile_of", "_consensus", "_agreement", "_rematch", "_seed_matrices",
            "_cyclic_mean", "_pairwise_sum", "_mean_abs_diff", "_rematch_mean", "_greedy", "_row_distances")
_ready: list[bool] = []  # [] until the first available(); then [True] or [False]


def available() -> bool:
    """Whether the compiled kernels can be used (imports numba and wraps them on the first call)."""
    if not _ready:
        try:
            import numba

            for name in _KERNELS:  # callees first: a kernel's callees are wrapped when it compiles
                globals()[name] = numba.njit(cache=True, nogil=True)(globals()[name])
            _warm()  # compile (or load) every kernel now, where a failure can still fall back
            _ready.append(True)
        except Exception as exc:  # noqa: BLE001 - any failure means "no compiled path"
            log.info("numba unavailable (%s): the consistency step uses numpy", exc)
            _ready.append(False)
    return _ready[0]


def _warm() -> None:
    """Call every kernel once on tiny inputs of the types the step passes."""
    g = np.zeros((4, 4))
    tab = np.zeros((4, 4, 4))
    idx = np.arange(4, dtype=np.int64)
    pick = np.zeros((4, 1), dtype=np.int64)
    _consensus(g, g, tab, tab, idx, idx, 0.5, True, ONCE_UP_TO)
    _agreement(tab, tab, idx, idx)
    _rematch(tab, tab, idx, idx, pick, pick, pick, pick)
    _seed_matrices(g, g, idx, idx, np.ones(4), 0.05)
    _cyclic_mean(tab, np.empty_like(tab))
    _mean_abs_diff(g, g)
    _rematch_mean(tab, tab, idx, idx, pick, pick, pick, pick)
    _pairwise_sum(np.linspace(0.0, 1.0, 100), 0, 100)
    _greedy(idx, idx, idx, np.ones(4, dtype=np.bool_), np.ones((4, 4), dtype=np.bool_), tab, tab, True, 0.3, 12)
    _row_distances(g, g)
    _order_pair(np.linspace(0.0, 1.0, 300), 300, 150)


def disable(reason: str) -> None:
    """Stop using the compiled kernels in this process."""
    log.warning("compiled consistency kernels disabled (%s): using numpy", reason)
    _ready[:] = [False]


def _select(buf: NDArray[np.float64], n: int, k: int) -> None:
    """Reorder ``buf[:n]`` (no NaN) so that ``buf[k]`` is its k-th smallest value, with nothing
    larger before it and nothing smaller after it (Hoare's quickselect, median-of-three pivot;
    the values found are the order statistics whatever the pivots)."""
    lo, hi = 0, n - 1
    while hi > lo:
        mid = (lo + hi) // 2
        if buf[mid] < buf[lo]:
            buf[mid], buf[lo] = buf[lo], buf[mid]
        if buf[hi] < buf[lo]:
            buf[hi], buf[lo] = buf[lo], buf[hi]
        if buf[hi] < buf[mid]:
            buf[hi], buf[mid] = buf[mid], buf[hi]
        pivot = buf[mid]
        i, j = lo, hi
        while i <= j:
            while buf[i] < pivot:
                i += 1
            while buf[j] > pivot:
                j -= 1
            if i <= j:
                buf[i], buf[j] = buf[j], buf[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return


def _order_pair(buf: NDArray[np.float64], n: int, k: int) -> tuple[float, float]:
    """The k-th and (k+1)-th smallest of ``buf[:n]`` (no NaN, ``k + 1 < n``; reordered).

    Above 256 values, first within a bracket: 64 evenly spaced values, sorted, give ``lo`` and
    ``hi`` around the rank; one pass counts the values below ``lo`` and gathers those within
    ``[lo, hi]``; when both ranks fall among the gathered ones they are selected there (a few
    percent of the values), otherwise in the whole buffer. Exact either way."""
    if n > 256:
        sample = np.empty(64)
        for i in range(64):
            sample[i] = buf[(i * n) // 64]
        sample.sort()
        j = (k * 64) // n
        lo = sample[j - 6] if j >= 6 else -np.inf
        hi = sample[j + 6] if j + 6 < 64 else np.inf
        below = 0
        c = 0
        inside = np.empty(n)
        for i in range(n):  # without branches: the comparisons are coin flips to a predictor
            v = buf[i]
            below += v < lo
            inside[c] = v
            c += (v >= lo) & (v <= hi)
        if below <= k and k + 1 < below + c:
            return _pair_in(inside, c, k - below)
    return _pair_in(buf, n, k)


def _pair_in(buf: NDArray[np.float64], n: int, k: int) -> tuple[float, float]:
    """The k-th and (k+1)-th smallest of ``buf[:n]`` by quickselect (``buf`` reordered)."""
    _select(buf, n, k)
    a = buf[k]
    b = buf[k + 1]
    for i in range(k + 2, n):  # the next order statistic: the least value above position k
        if buf[i] < b:
            b = buf[i]
    return a, b


def _quantile_of(buf: NDArray[np.float64], n: int, q: float) -> float:
    """``np.quantile(buf[:n], q)`` (method "linear", finite values): ``virtual = (n - 1) q``,
    the order statistics ``a`` at ``floor(virtual)`` and ``b`` just above it, then numpy's
    ``_lerp``: ``a + (b - a) g``, or ``b - (b - a) (1 - g)`` when ``g >= 0.5``. ``buf[:n]`` is
    reordered."""
    virtual = (n - 1) * q
    prev = math.floor(virtual)
    if virtual >= n - 1:  # numpy takes the last value (the maximum) for both
        big = buf[0]
        for i in range(1, n):
            if buf[i] > big:
                big = buf[i]
        return big
    k = int(prev)
    a, b = _order_pair(buf, n, k)
    gamma = virtual - prev
    diff = b - a
    if gamma >= 0.5:
        return b - diff * (1 - gamma)
    return a + diff * gamma


def _consensus(gs: NDArray[np.float64], gt: NDArray[np.float64], tab_s: NDArray[np.float64],
               tab_t: NDArray[np.float64], s: NDArray[np.int64], t: NDArray[np.int64], q: float,
               with_orientation: bool, once_up_to: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    m = s.size
    geo = np.zeros(m)
    ori = np.zeros(m)
    buf = np.empty(max(m * m, 1))
    if m >= 2:
        for k in range(m):
            c = 0
            nan = False
            for l in range(m):
                if l != k:
                    v = abs(gs[s[k], s[l]] - gt[t[k], t[l]])
                    nan |= v != v
                    buf[c] = v
                    c += 1
            geo[k] = np.nan if nan else _quantile_of(buf, c, q)  # numpy: NaN for a row with one
    if m >= 3 and with_orientation and m > once_up_to:  # row by row (no (m, per) buffer)
        for k in range(m):
            sk, tk = s[k], t[k]
            c = 0
            nan = False
            for l in range(m):
                if l == k:
                    continue
                for l2 in range(l + 1, m):
                    if l2 != k:
                        v = abs(tab_s[sk, s[l], s[l2]] - tab_t[tk, t[l], t[l2]])
                        nan |= v != v
                        buf[c] = v
                        c += 1
            ori[k] = np.nan if nan else _quantile_of(buf, c, q)
    elif m >= 3 and with_orientation:
        # each triple of pairs once (the tables are exactly antisymmetric, so a triple's
        # distortion is the same from each of its three pairs): a third of the table reads
        per = (m - 1) * (m - 2) // 2
        vals = np.empty((m, per))
        cnt = np.zeros(m, np.int64)
        bad = np.zeros(m, np.bool_)
        for a in range(m):
            sa, ta = s[a], t[a]
            for b in range(a + 1, m):
                sb, tb = s[b], t[b]
                for c in range(b + 1, m):
                    v = abs(tab_s[sa, sb, s[c]] - tab_t[ta, tb, t[c]])
                    vals[a, cnt[a]] = v
                    cnt[a] += 1
                    vals[b, cnt[b]] = v
                    cnt[b] += 1
                    vals[c, cnt[c]] = v
                    cnt[c] += 1
                    if v != v:
                        bad[a] = bad[b] = bad[c] = True
        for k in range(m):
            ori[k] = np.nan if bad[k] else _quantile_of(vals[k], per, q)
    return geo, ori


ONCE_UP_TO = 160
"""Most pairs for which :func:`consensus` reads each triple once into an (M, (M-1)(M-2)/2)
buffer (16 MB at 160 pairs); more pairs (a flat match of hundreds of keypoints) go row by row,
each triple read from each of its pairs (the same numbers, three times the reads). Not an answer's
constant: chosen by memory alone."""


def consensus(gs: NDArray[np.float64], gt: NDArray[np.float64], tab_s: NDArray[np.float64] | None,
              tab_t: NDArray[np.float64] | None, s: NDArray[np.int64], t: NDArray[np.int64],
              q: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``pair_consensus``'s (M,) geodesic and orientation quantiles (orientation 0 without tables);
    a row with a NaN distortion is NaN, as in ``np.quantile``."""
    with_orientation = tab_s is not None and tab_t is not None
    if tab_s is None or tab_t is None:
        tab_s = tab_t = np.zeros((1, 1, 1))  # not read
    return _consensus(gs, gt, tab_s, tab_t, np.ascontiguousarray(s, dtype=np.int64),
                      np.ascontiguousarray(t, dtype=np.int64), float(q), with_orientation, ONCE_UP_TO)


def _agreement(tab_s: NDArray[np.float64], tab_t: NDArray[np.float64], s: NDArray[np.int64],
               t: NDArray[np.int64]) -> NDArray[np.float64]:
    m = s.size
    out = np.empty(m * (m - 1) * (m - 2) // 6)
    c = 0
    for i in range(m):
        for j in range(i + 1, m):
            for k in range(j + 1, m):
                out[c] = tab_s[s[i], s[j], s[k]] * tab_t[t[i], t[j], t[k]]
                c += 1
    return out


def agreement_products(tab_s: NDArray[np.float64], tab_t: NDArray[np.float64], s: NDArray[np.int64],
                       t: NDArray[np.int64]) -> NDArray[np.float64]:
    """``T_s(s_i, s_j, s_k) T_t(t_i, t_j, t_k)`` for ``i < j < k`` in lexicographic order: (C(M, 3),)."""
    return _agreement(tab_s, tab_t, np.ascontiguousarray(s, dtype=np.int64), np.ascontiguousarray(t, dtype=np.int64))


def _rematch(tab_s: NDArray[np.float64], tab_t: NDArray[np.float64], rows: NDArray[np.int64],
             cols: NDArray[np.int64], p1: NDArray[np.int64], p2: NDArray[np.int64], q1: NDArray[np.int64],
             q2: NDArray[np.int64]) -> NDArray[np.float64]:
    n, p = p1.shape
    m = cols.size
    out = np.empty((n, m, p))
    for a in range(n):
        i = rows[a]
        for b in range(m):
            j = cols[b]
            for e in range(p):
                out[a, b, e] = abs(tab_t[j, q1[a, e], q2[a, e]] - tab_s[i, p1[a, e], p2[a, e]])
    return out


def rematch_orientation(tab_s: NDArray[np.float64], tab_t: NDArray[np.float64], rows: NDArray[np.int64],
                        cols: NDArray[np.int64], p1: NDArray[np.int64], p2: NDArray[np.int64],
                        q1: NDArray[np.int64], q2: NDArray[np.int64]) -> NDArray[np.float64]:
    """``|T_t(cols[b], q1[a, e], q2[a, e]) - T_s(rows[a], p1[a, e], p2[a, e])|``: (n, m, p), C order."""
    def c(x: NDArray[np.int64]) -> NDArray[np.int64]:
        return np.ascontiguousarray(x, dtype=np.int64)
    return _rematch(tab_s, tab_t, c(rows), c(cols), c(p1), c(p2), c(q1), c(q2))



def _seed_matrices(gs: NDArray[np.float64], gt: NDArray[np.float64], cs: NDArray[np.int64],
                   ct: NDArray[np.int64], prior: NDArray[np.float64],
                   sigma: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    p = cs.size
    compat = np.empty((p, p))
    ok = np.empty((p, p), dtype=np.bool_)
    two = 2.0 * sigma
    for a in range(p):
        for b in range(p):
            d = abs(gs[cs[a], cs[b]] - gt[ct[a], ct[b]])
            clash = cs[a] == cs[b] or ct[a] == ct[b]
            v = 1.0 - d / two
            compat[a, b] = 0.0 if clash else (v if (v != v or v > 0.0) else 0.0)  # np.maximum(0, v)
            ok[a, b] = d <= two and not clash
        compat[a, a] = prior[a]
    return compat, ok


def seed_matrices(gs: NDArray[np.float64], gt: NDArray[np.float64], cs: NDArray[np.int64], ct: NDArray[np.int64],
                  prior: NDArray[np.float64], sigma: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``consistent_seeds``' (P, P) ``compat`` (``max(0, 1 - d / (2 sigma))``, 0 on a clash,
    ``prior`` on the diagonal; NaN where ``d`` is, as ``np.maximum``) and ``dist_ok``
    (``d <= 2 sigma`` and no clash), with ``d = |g_s[cs_a, cs_b] - g_t[ct_a, ct_b]|``."""
    return _seed_matrices(gs, gt, np.ascontiguousarray(cs, dtype=np.int64), np.ascontiguousarray(ct, dtype=np.int64),
                          np.ascontiguousarray(prior, dtype=np.float64), float(sigma))


def _cyclic_mean(o: NDArray[np.float64], t: NDArray[np.float64]) -> None:
    k = o.shape[0]
    for x in range(k):
        for y in range(x + 1, k):
            for z in range(y + 1, k):
                v = ((o[x, y, z] + o[y, z, x]) + o[z, x, y]) / 3.0
                t[x, y, z] = v
                t[y, z, x] = v
                t[z, x, y] = v
                t[x, z, y] = -v
                t[z, y, x] = -v
                t[y, x, z] = -v


def cyclic_mean(o: NDArray[np.float64]) -> NDArray[np.float64]:
    """The triple table of ``o`` (k, k, k): at ``x < y < z`` the mean of the three views summed
    left to right, ``((o[x, y, z] + o[y, z, x]) + o[z, x, y]) / 3``; its cyclic shifts the same
    value and its transpositions the negation, exactly; 0 where an index repeats
    (:func:`hiercorr.orientation.symmetric_mean` in numpy, the same bits)."""
    o = np.ascontiguousarray(o, dtype=np.float64)
    t = np.zeros_like(o)  # numpy's allocation (numba's own is slower to page in at 7 MB)
    _cyclic_mean(o, t)
    return t


def _mean_abs_diff(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    n, p = x.shape
    m = y.shape[0]
    out = np.empty((n, m))
    buf = np.empty(p)
    for i in range(n):
        for j in range(m):
            for e in range(p):
                buf[e] = abs(x[i, e] - y[j, e])
            out[i, j] = _pairwise_sum(buf, 0, p) / p
    return out


def mean_abs_diff(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.abs(x[:, None, :] - y[None, :, :]).mean(axis=2)`` of ``(n, p)`` and ``(m, p)`` arrays,
    ``1 <= p <=`` :data:`PAIRWISE_BLOCK`: (n, m), the same bits."""
    return _mean_abs_diff(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(y, dtype=np.float64))


def _rematch_mean(tab_s: NDArray[np.float64], tab_t: NDArray[np.float64], rows: NDArray[np.int64],
                  cols: NDArray[np.int64], p1: NDArray[np.int64], p2: NDArray[np.int64], q1: NDArray[np.int64],
                  q2: NDArray[np.int64]) -> NDArray[np.float64]:
    n, p = p1.shape
    m = cols.size
    out = np.empty((n, m))
    ts = np.empty(p)
    buf = np.empty(p)
    for a in range(n):
        i = rows[a]
        for e in range(p):
            ts[e] = tab_s[i, p1[a, e], p2[a, e]]
        for b in range(m):
            j = cols[b]
            for e in range(p):
                buf[e] = abs(tab_t[j, q1[a, e], q2[a, e]] - ts[e])
            out[a, b] = _pairwise_sum(buf, 0, p) / p
    return out


def rematch_mean(tab_s: NDArray[np.float64], tab_t: NDArray[np.float64], rows: NDArray[np.int64],
                 cols: NDArray[np.int64], p1: NDArray[np.int64], p2: NDArray[np.int64],
                 q1: NDArray[np.int64], q2: NDArray[np.int64]) -> NDArray[np.float64]:
    """``rematch_orientation(...).mean(axis=2)`` (``1 <= p <=`` :data:`PAIRWISE_BLOCK`) without
    the ``(n, m, p)`` array: (n, m), the same bits."""
    def c(x: NDArray[np.int64]) -> NDArray[np.int64]:
        return np.ascontiguousarray(x, dtype=np.int64)
    return _rematch_mean(tab_s, tab_t, c(rows), c(cols), c(p1), c(p2), c(q1), c(q2))


def _greedy(cand_s: NDArray[np.int64], cand_t: NDArray[np.int64], order: NDArray[np.int64],
            alive: NDArray[np.bool_], dist_ok: NDArray[np.bool_], tab_s: NDArray[np.float64],
            tab_t: NDArray[np.float64], with_tables: bool, max_orientation: float,
            n_check: int) -> NDArray[np.int64]:
    p = cand_s.size
    chosen = np.empty(p, dtype=np.int64)
    buf = np.empty(max(n_check * (n_check - 1) // 2, 1))
    nc = 0
    for a in order:
        if not alive[a]:
            continue
        if with_tables and nc >= 2:
            c = min(nc, n_check)
            cnt = 0
            sa, ta = cand_s[a], cand_t[a]
            for i in range(c):  # the triangles (i < j) of the first chosen, as np.triu_indices
                for j in range(i + 1, c):
                    ci, cj = chosen[i], chosen[j]
                    buf[cnt] = abs(tab_s[sa, cand_s[ci], cand_s[cj]] - tab_t[ta, cand_t[ci], cand_t[cj]])
                    cnt += 1
            if _pairwise_sum(buf, 0, cnt) / cnt > max_orientation:
                alive[a] = False
                continue
        chosen[nc] = a
        nc += 1
        sa, ta = cand_s[a], cand_t[a]
        for b in range(p):
            alive[b] = alive[b] and cand_s[b] != sa and cand_t[b] != ta and dist_ok[a, b]
    return chosen[:nc].copy()


def greedy(cand_s: NDArray[np.int64], cand_t: NDArray[np.int64], order: NDArray[np.int64], alive: NDArray[np.bool_],
           dist_ok: NDArray[np.bool_], tab_s: NDArray[np.float64] | None, tab_t: NDArray[np.float64] | None,
           max_orientation: float, n_check: int) -> NDArray[np.int64]:
    """``consistency._greedy``'s choice, candidates visited in ``order`` (``alive`` is updated);
    ``n_check (n_check - 1) / 2 <=`` :data:`PAIRWISE_BLOCK`."""
    with_tables = tab_s is not None and tab_t is not None
    if tab_s is None or tab_t is None:
        tab_s = tab_t = np.zeros((1, 1, 1))  # not read
    def c(x: NDArray[np.int64]) -> NDArray[np.int64]:
        return np.ascontiguousarray(x, dtype=np.int64)
    return _greedy(c(cand_s), c(cand_t), c(order), np.ascontiguousarray(alive, dtype=np.bool_),
                   np.ascontiguousarray(dist_ok, dtype=np.bool_), tab_s, tab_t, with_tables,
                   float(max_orientation), int(n_check))


def _row_distances(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    n, d = x.shape
    m = y.shape[0]
    out = np.empty((n, m))
    buf = np.empty(max(d, 1))
    for i in range(n):
        for j in range(m):
            for e in range(d):
                v = x[i, e] - y[j, e]
                buf[e] = v * v
            out[i, j] = math.sqrt(_pairwise_sum(buf, 0, d))
    return out


def row_distances(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.linalg.norm(x[:, None, :] - y[None, :, :], axis=2)`` of ``(n, d)`` and ``(m, d)``
    arrays, ``d <=`` :data:`PAIRWISE_BLOCK`: (n, m), the same bits."""
    return _row_distances(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(y, dtype=np.float64))
