"""The compiled presolve kernels as main had them before issue 13's sixth part (commit a6655f5),
kept verbatim below this docstring as the reference that ``tests/test_qap_speed.py`` pins the
rewritten search to (bounds, nodes, answers) and that ``benchmarks/bench_matching.py --iqp-ab``
times it against. Not part of the library: do not import it from ``hiercorr``."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["available", "disable", "HahnGrant", "lap_duals", "hahn_grant", "search"]

log = logging.getLogger(__name__)

_KERNELS = ("_lap_sparse", "_hahn_grant", "_node_bound", "_value", "_search")
_ready: list[bool] = []  # [] until the first available(); then [True] or [False]


def available() -> bool:
    """Whether the compiled kernels can be used (imports numba and wraps them on the first call)."""
    if not _ready:
        try:
            import numba

            for name in _KERNELS:  # in call order: a kernel's callees are wrapped when it compiles
                globals()[name] = numba.njit(cache=True, nogil=True)(globals()[name])
            _ready.append(True)
        except Exception as exc:  # noqa: BLE001 - any failure means "no compiled path"
            log.info("numba unavailable (%s): the IQP presolve uses its numpy bound", exc)
            _ready.append(False)
    return _ready[0]


def disable(reason: str) -> None:
    """Stop using the compiled kernels in this process (e.g. a kernel failed to compile)."""
    log.warning("compiled IQP presolve disabled (%s): using the numpy bound", reason)
    _ready[:] = [False]


@dataclass(frozen=True, eq=False)
class HahnGrant:
    """The reformulated objective of :func:`hahn_grant`.

    For every feasible ``x`` (pairs ``sel``, one a row, using the compressed columns ``used``)

        F(x) = const + sum lin[sel] + sum_{p != p' in sel} c[p, p']
               + sum_{p in sel} col_slack[p, ~used].sum() + lead_slack[~used].sum()

    exactly: the inner and leader assignments' column duals are <= 0 and were moved into the
    constant for every column, so what they over-moved on the columns a solution leaves unused
    comes back as the (nonnegative) slacks. Without them the form is a lower bound of F.

    Attributes
    ----------
    const : float
    lin : (P,) float64
        Zeros (every linear cost is spread into the quadratic ones).
    c : (P, P) float64
        >= 0, +inf between pairs that clash on a column, 0 within a row; not symmetric.
    col_slack : (P, nc) float64
        >= 0; 0 on the pair's own column.
    lead_slack : (nc,) float64
        >= 0.
    col_index : (P,) int64
        Each pair's compressed column (0..nc-1).
    slack_order : (P, nc) int64
        Each pair's columns by increasing ``col_slack`` (stable).
    """

    const: float
    lin: NDArray[np.float64]
    c: NDArray[np.float64]
    col_slack: NDArray[np.float64]
    lead_slack: NDArray[np.float64]
    col_index: NDArray[np.int64]
    slack_order: NDArray[np.int64]


def _lap_sparse(start: NDArray[np.int64], ecol: NDArray[np.int64], ecost: NDArray[np.float64], nc: int,
                u: NDArray[np.float64], v: NDArray[np.float64], col4row: NDArray[np.int64]) -> float:
    """Minimum assignment of every row to distinct columns on a sparse matrix: row ``i``'s
    entries are ``ecol[start[i]:start[i + 1]]`` with costs ``ecost`` (every other entry +inf),
    nr <= nc. Fills the duals ``u`` (nr), ``v`` (nc, <= 0, 0 on unassigned columns) with
    ``u[i] + v[j] <= cost[i, j]`` and equality on the assignment ``col4row``; returns the value
    (``u.sum() + v.sum()``), +inf when no assignment exists. Crouse's shortest augmenting
    paths; the Dijkstra scans only the entries and the columns reached."""
    nr = start.size - 1
    u[:nr] = 0.0
    v[:nc] = 0.0
    col4row[:nr] = -1
    row4col = np.full(nc, -1, np.int64)
    path = np.full(nc, -1, np.int64)
    spc = np.full(nc, np.inf)
    sc = np.zeros(nc, np.bool_)
    touched = np.empty(nc, np.int64)
    scanned = np.empty(nc, np.int64)
    visited = np.empty(nr, np.int64)
    for cur in range(nr):
        i = cur
        min_val = 0.0
        n_t = 0
        n_s = 0
        n_v = 0
        sink = -1
        while sink == -1:
            visited[n_v] = i
            n_v += 1
            for e in range(start[i], start[i + 1]):
                j = ecol[e]
                if sc[j]:
                    continue
                r = min_val + ecost[e] - u[i] - v[j]
                if r < spc[j]:
                    if spc[j] == np.inf:
                        touched[n_t] = j
                        n_t += 1
                    path[j] = i
                    spc[j] = r
            lowest = np.inf
            best = -1
            for t in range(n_t):
                j = touched[t]
                if sc[j]:
                    continue
                if spc[j] < lowest or (spc[j] == lowest and row4col[j] == -1 and best >= 0 and row4col[best] != -1):
                    lowest = spc[j]
                    best = j
            if best < 0:
                return np.inf
            min_val = lowest
            sc[best] = True
            scanned[n_s] = best
            n_s += 1
            if row4col[best] == -1:
                sink = best
            else:
                i = row4col[best]
        u[cur] += min_val
        for t in range(1, n_v):
            r_ = visited[t]
            u[r_] += min_val - spc[col4row[r_]]
        for t in range(n_s):
            j = scanned[t]
            v[j] -= min_val - spc[j]
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            nxt = col4row[i]
            col4row[i] = j
            j = nxt
            if i == cur:
                break
        for t in range(n_t):
            j = touched[t]
            spc[j] = np.inf
            sc[j] = False
    total = 0.0
    for i in range(nr):
        total += u[i]
    for j in range(nc):
        total += v[j]
    return total


def lap_duals(cost: NDArray[np.float64]) -> tuple[float, NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Linear assignment with its duals (compiled: call :func:`available` first).

    Parameters
    ----------
    cost : (nr, nc) float64, nr <= nc, +inf where forbidden

    Returns
    -------
    value : float
        +inf when no assignment of every row exists.
    col4row : (nr,) int64
    u : (nr,) float64
    v : (nc,) float64
        ``u[i] + v[j] <= cost[i, j]``, ``v <= 0``, ``value = u.sum() + v.sum()``.
    """
    c = np.asarray(cost, dtype=np.float64)
    nr, nc = c.shape
    ri, ci = np.nonzero(np.isfinite(c))
    start = np.searchsorted(ri, np.arange(nr + 1)).astype(np.int64)
    u, v, col = np.zeros(nr), np.zeros(nc), np.full(nr, -1, np.int64)
    value = _lap_sparse(start, ci.astype(np.int64), c[ri, ci], nc, u, v, col)
    return float(value), col, u, v


def _hahn_grant(c: NDArray[np.float64], lin: NDArray[np.float64], rows: NDArray[np.int64],
                cols: NDArray[np.int64], n: int, nc: int, iterations: int, tol: float, vacc: NDArray[np.float64],
                lvacc: NDArray[np.float64]) -> float:
    """In place: ``c`` (P, P) and ``lin`` (P,) become the reformulated costs, ``vacc`` (P, nc)
    and ``lvacc`` (nc,) (zeros on entry) the accumulated column slacks; returns the constant.
    ``cols`` are compressed to 0..nc-1; +inf in ``c`` marks clashing pairs."""
    p_count = rows.size
    const = 0.0
    u = np.empty(n)
    v = np.empty(nc)
    col4row = np.empty(n, np.int64)
    lu = np.empty(n)
    lv = np.empty(nc)
    lcol = np.empty(n, np.int64)
    h = np.empty(p_count)
    istart = np.empty(n, np.int64)
    iq = np.empty(p_count, np.int64)
    icol = np.empty(p_count, np.int64)
    icost = np.empty(p_count)
    lstart = np.empty(n + 1, np.int64)
    for _ in range(iterations):
        # inner assignments: each pair's cheapest compatible completion, with duals
        for p in range(p_count):
            rp = rows[p]
            e = 0
            r_in = 0
            last = -1
            for q in range(p_count):
                rq = rows[q]
                if rq == rp:
                    continue
                if rq != last:
                    istart[r_in] = e
                    r_in += 1
                    last = rq
                if c[p, q] == np.inf or cols[q] == cols[p]:
                    continue
                iq[e] = q
                icol[e] = cols[q]
                icost[e] = c[p, q]
                e += 1
            istart[r_in] = e
            val = _lap_sparse(istart[:n], icol[:e], icost[:e], nc, u, v, col4row)
            if val == np.inf:  # no completion: the pair is in no feasible solution
                h[p] = np.inf
                continue
            h[p] = lin[p] + val
            for j in range(nc):
                vacc[p, j] -= v[j]
            r_in = 0
            for t in range(e):
                while istart[r_in + 1] <= t:
                    r_in += 1
                q = iq[t]
                c[p, q] = max(c[p, q] - u[r_in] - v[icol[t]], 0.0)
        # leader assignment over the pairs' costs
        e = 0
        last = -1
        r_in = 0
        for p in range(p_count):
            if rows[p] != last:
                lstart[r_in] = e
                r_in += 1
                last = rows[p]
            if h[p] < np.inf:
                iq[e] = p
                icol[e] = cols[p]
                icost[e] = h[p]
                e += 1
        lstart[r_in] = e
        val = _lap_sparse(lstart[:n + 1], icol[:e], icost[:e], nc, lu, lv, lcol)
        if val == np.inf:
            return np.inf
        gain = val
        const += val
        lvacc -= lv
        for p in range(p_count):
            lin[p] = 0.0
            if h[p] == np.inf:
                h[p] = 0.0  # never chosen (no completion): its costs do not matter
                continue
            h[p] = max(h[p] - lu[rows[p]] - lv[cols[p]], 0.0)
        # symmetrise the residual quadratic costs and spread the residual linear ones
        for p in range(p_count):
            for q in range(p + 1, p_count):
                if c[p, q] == np.inf or rows[p] == rows[q]:
                    continue
                s = 0.5 * (c[p, q] + c[q, p])
                c[p, q] = s
                c[q, p] = s
        for p in range(p_count):
            share = h[p] / (n - 1)
            for q in range(p_count):
                if rows[q] != rows[p] and c[p, q] != np.inf:
                    c[p, q] += share
        if gain <= tol * max(1.0, abs(const)):
            break
    return const


def hahn_grant(c: NDArray[np.float64], lin: NDArray[np.float64], rows: NDArray[np.int64],
               cols: NDArray[np.int64], iterations: int, tol: float = 1e-9
               ) -> HahnGrant:
    """The Hahn-Grant dual ascent on a pair-space objective.

    Parameters
    ----------
    c : (P, P) float64
        Quadratic costs, +inf between pairs that clash on a column, 0 within a row.
    lin : (P,) float64
    rows, cols : (P,) int64
        Row and column of each pair (rows sorted; at least two rows).
    iterations : int
        Most iterations; the ascent stops earlier when one gains less than ``tol`` relative.

    Returns
    -------
    HahnGrant
    """
    c2 = np.array(c, dtype=np.float64, order="C")
    lin2 = np.array(lin, dtype=np.float64)
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    _, comp = np.unique(np.asarray(cols), return_inverse=True)
    comp = np.ascontiguousarray(comp.reshape(-1), dtype=np.int64)
    n = int(rows.max()) + 1 if rows.size else 0
    nc = int(comp.max()) + 1 if comp.size else 0
    vacc, lvacc = np.zeros((rows.size, nc)), np.zeros(nc)
    const = _hahn_grant(c2, lin2, rows, comp, n, nc, int(iterations), float(tol), vacc, lvacc)
    if not math.isfinite(const):
        const = math.inf
    return HahnGrant(const=float(const), lin=lin2, c=c2, col_slack=vacc, lead_slack=lvacc, col_index=comp,
                     slack_order=np.argsort(vacc, axis=1, kind="stable"))


def _node_bound(wb: NDArray[np.float64], base: NDArray[np.float64], free: NDArray[np.int64],
                rows: NDArray[np.int64], comp: NDArray[np.int64], nc: int, n_free_rows: int,
                col_slack: NDArray[np.float64], slack_order: NDArray[np.int64], wsum: NDArray[np.float64],
                col_fixed: NDArray[np.bool_], h: NDArray[np.float64], chosen: NDArray[np.int64],
                seg: NDArray[np.int64]) -> tuple[float, int]:
    """One node of :func:`hiercorr.qap.branch_and_bound` in the Hahn-Grant form: fills the free
    pairs' bound costs ``h`` (Gilmore-Lawler plus their column slacks; the assignment over them
    also takes the fixed pairs' slack, ``wsum``, of every column it leaves unused), the start of each free
    row's run ``seg`` and the bound's pairs ``chosen`` (one per free row); returns (the bound
    without the fixed part, the number of free rows), +inf when no completion exists."""
    f = free.size
    nseg = 0
    for t in range(f):
        if t == 0 or rows[free[t]] != rows[free[t - 1]]:
            seg[nseg] = t
            nseg += 1
    seg[nseg] = f
    if nseg < n_free_rows or f == 0:
        return np.inf, nseg
    in_free = np.zeros(nc, np.bool_)
    for t in range(f):
        in_free[comp[free[t]]] = True
    k_free = 0
    taken = 0.0
    for j in range(nc):
        if in_free[j]:
            k_free += 1
        if not col_fixed[j]:
            taken += wsum[j]  # every column not fixed, less (in the LAP) the ones the completion uses
    rest = k_free - nseg
    for a in range(f):
        p = free[a]
        tot = base[p]
        for s in range(nseg):
            lo, hi = seg[s], seg[s + 1]
            if rows[free[lo]] == rows[p]:
                continue
            m = np.inf
            for b in range(lo, hi):
                x = wb[p, free[b]]
                if x < m:
                    m = x
            tot += m
        if tot < np.inf:
            k = 0
            for t in range(nc):  # the pair's columns by increasing slack
                j = slack_order[p, t]
                if in_free[j]:
                    if k < rest:
                        tot += col_slack[p, j]
                        k += 1
                elif not col_fixed[j]:
                    tot += col_slack[p, j]
        h[a] = tot
    ecol = np.empty(f, np.int64)
    ecost = np.empty(f)
    eidx = np.empty(f, np.int64)
    start = np.empty(nseg + 1, np.int64)
    e = 0
    for s in range(nseg):
        start[s] = e
        for a in range(seg[s], seg[s + 1]):
            if h[a] < np.inf:
                ecol[e] = comp[free[a]]
                ecost[e] = h[a] - wsum[comp[free[a]]]
                eidx[e] = a
                e += 1
    start[nseg] = e
    u = np.empty(nseg)
    v = np.empty(nc)
    c4r = np.empty(nseg, np.int64)
    val = _lap_sparse(start, ecol[:e], ecost[:e], nc, u, v, c4r)
    if val == np.inf:
        return np.inf, nseg
    for s in range(nseg):
        for t in range(start[s], start[s + 1]):
            if ecol[t] == c4r[s]:
                chosen[s] = free[eidx[t]]
                break
    return val + taken, nseg


def _value(sel: NDArray[np.int64], k: int, lin: NDArray[np.float64], w: NDArray[np.float64]) -> float:
    """F of the first ``k`` pairs of ``sel`` (ordered pairs, as :meth:`PairSpace.value`)."""
    tot = 0.0
    for a in range(k):
        p = sel[a]
        tot += lin[p]
        for b in range(k):
            tot += w[p, sel[b]]
    return tot


def _search(wb: NDArray[np.float64], w: NDArray[np.float64], lin: NDArray[np.float64],
            rows: NDArray[np.int64], comp: NDArray[np.int64], n: int, nc: int, const: float,
            col_slack: NDArray[np.float64], slack_order: NDArray[np.int64],
            freebuf: NDArray[np.int64], nfree: NDArray[np.int64], basebuf: NDArray[np.float64],
            g: NDArray[np.float64], wsum: NDArray[np.float64], col_fixed: NDArray[np.bool_],
            fix: NDArray[np.int64], childbuf: NDArray[np.int64], nchild: NDArray[np.int64],
            cidx: NDArray[np.int64], bnd: NDArray[np.float64], lohi: NDArray[np.int64],
            best: NDArray[np.int64], scal: NDArray[np.float64], ints: NDArray[np.int64],
            stop_at: int, node_limit: int) -> int:
    """The depth-first search of :func:`hiercorr.qap.branch_and_bound` on the Hahn-Grant form,
    resumable: the whole state is in the arrays (``ints`` = [depth, pending, nodes],
    ``scal`` = [best value, root bound]). Returns 0 when the search is complete, 1 when
    ``stop_at`` nodes were reached (call again to go on), 2 at ``node_limit``."""
    p_count = rows.size
    h = np.empty(p_count)
    chosen = np.empty(n, np.int64)
    seg = np.empty(p_count + 1, np.int64)
    cand = np.empty(n, np.int64)
    d = ints[0]
    pending = ints[1]
    nodes = ints[2]
    while True:
        if pending:
            if nodes >= stop_at:
                ints[0], ints[1], ints[2] = d, pending, nodes
                return 1
            nodes += 1
            if node_limit > 0 and nodes > node_limit:
                ints[0], ints[1], ints[2] = d, pending, nodes
                return 2
            pending = 0
            nf = nfree[d]
            free = freebuf[d, :nf]
            val, nseg = _node_bound(wb, basebuf[d], free, rows, comp, nc, n - d, col_slack, slack_order,
                                    wsum[d], col_fixed, h, chosen, seg)
            bound = val + g[d] + const
            if nodes == 1:
                scal[1] = bound
            prune = not (bound < np.inf)
            best_val = scal[0]
            tol = 1e-9 * max(1.0, abs(best_val)) if best_val < np.inf else 0.0
            if not prune and bound >= best_val - tol:
                prune = True
            if not prune:
                for a in range(d):
                    cand[a] = fix[a]
                for s in range(nseg):
                    cand[d + s] = chosen[s]
                value = _value(cand, n, lin, w)
                if value < best_val - tol:
                    best_val = value
                    scal[0] = value
                    for a in range(n):
                        best[rows[cand[a]]] = cand[a]
                    tol = 1e-9 * max(1.0, abs(best_val))
                    if bound >= value - tol:
                        prune = True
            if not prune and nseg == 1:  # one free row: evaluate each of its pairs
                for t in range(nf):
                    cand[d] = free[t]
                    value = _value(cand, n, lin, w)
                    if value < scal[0] - 1e-9 * max(1.0, abs(scal[0])):
                        scal[0] = value
                        for a in range(n):
                            best[rows[cand[a]]] = cand[a]
                prune = True
            if not prune:
                # fail first: the free row whose second-cheapest pair is dearest
                kbest = -1
                sbest = -np.inf
                for s in range(nseg):
                    lo, hi = seg[s], seg[s + 1]
                    first = np.inf
                    for t in range(lo, hi):
                        if h[t] < first:
                            first = h[t]
                    second = np.inf
                    for t in range(lo, hi):
                        if h[t] != first and h[t] < second:
                            second = h[t]
                    if hi - lo == 1:
                        second = np.inf
                    elif not second < np.inf:
                        second = first
                    if kbest < 0 or second > sbest:
                        kbest = s
                        sbest = second
                lo, hi = seg[kbest], seg[kbest + 1]
                order = np.argsort(h[lo:hi], kind="mergesort")
                for t in range(hi - lo):
                    childbuf[d, t] = free[lo + order[t]]
                nchild[d] = hi - lo
                cidx[d] = 0
                bnd[d] = bound
                lohi[d, 0] = lo
                lohi[d, 1] = hi
                continue
            # pruned or done: back to the parent
            if d == 0:
                ints[0], ints[1], ints[2] = d, 0, nodes
                return 0
            d -= 1
            col_fixed[comp[fix[d]]] = False
            continue
        # at depth d, between children
        best_val = scal[0]
        done = cidx[d] >= nchild[d]
        if not done and best_val < np.inf and bnd[d] >= best_val - 1e-9 * max(1.0, abs(best_val)):
            done = True
        if done:
            if d == 0:
                ints[0], ints[1], ints[2] = d, 0, nodes
                return 0
            d -= 1
            col_fixed[comp[fix[d]]] = False
            continue
        p = childbuf[d, cidx[d]]
        cidx[d] += 1
        fix[d] = p
        nf = nfree[d]
        k = 0
        for t in range(nf):
            q = freebuf[d, t]
            if lohi[d, 0] <= t < lohi[d, 1] or wb[p, q] == np.inf:
                continue
            freebuf[d + 1, k] = q
            k += 1
        nfree[d + 1] = k
        for q in range(p_count):
            basebuf[d + 1, q] = basebuf[d, q] + wb[p, q] + wb[q, p]
        g[d + 1] = g[d] + basebuf[d, p]
        for j in range(nc):
            wsum[d + 1, j] = wsum[d, j] + col_slack[p, j]
        col_fixed[comp[p]] = True
        d += 1
        pending = 1


def search(hg: HahnGrant, w: NDArray[np.float64], lin: NDArray[np.float64], rows: NDArray[np.int64],
           incumbent: NDArray[np.int64] | None, node_limit: int, deadline: float,
           chunk: int = 500) -> tuple[NDArray[np.int64] | None, float, int, float, str]:
    """Depth-first branch and bound on the Hahn-Grant form (compiled; see
    :func:`hiercorr.qap.branch_and_bound`).

    Parameters
    ----------
    hg : HahnGrant
    w : (P, P) float64
        The problem's own quadratic weights (candidates are valued on them).
    lin : (P,) float64
        The problem's own linear costs.
    rows : (P,) int64
    incumbent : (n,) int64 or None
        Pairs of a known solution.
    node_limit : int
        0: none.
    deadline : float
        ``time.perf_counter()`` value; checked every ``chunk`` nodes.

    Returns
    -------
    sel : (n,) int64 or None
        Best pairs found (None if none).
    value : float
    nodes : int
    root_bound : float
    stopped_by : str
        "", "nodes" or "time".
    """
    p_count = rows.size
    n = int(rows.max()) + 1
    nc = int(hg.lead_slack.size)
    freebuf = np.zeros((n + 1, p_count), np.int64)
    freebuf[0] = np.arange(p_count)
    nfree = np.zeros(n + 1, np.int64)
    nfree[0] = p_count
    basebuf = np.zeros((n + 1, p_count))
    basebuf[0] = hg.lin
    wsum = np.zeros((n + 1, nc))
    wsum[0] = hg.lead_slack
    best = np.full(n, -1, np.int64)
    scal = np.array([np.inf, np.inf])
    if incumbent is not None:
        best[:] = incumbent
        scal[0] = _value(np.ascontiguousarray(incumbent, dtype=np.int64), n, lin, w)
    ints = np.array([0, 1, 0], np.int64)
    state = (freebuf, nfree, basebuf, np.zeros(n + 1), wsum, np.zeros(nc, np.bool_), np.zeros(n + 1, np.int64),
             np.zeros((n + 1, p_count), np.int64), np.zeros(n + 1, np.int64), np.zeros(n + 1, np.int64),
             np.zeros(n + 1), np.zeros((n + 1, 2), np.int64), best, scal, ints)
    w = np.ascontiguousarray(w, dtype=np.float64)
    stopped = ""
    while True:
        stop_at = int(ints[2]) + chunk
        code = _search(hg.c, w, lin, rows, hg.col_index, n, nc, hg.const, hg.col_slack, hg.slack_order,
                       *state, stop_at, int(node_limit))
        if code == 0:
            break
        if code == 2:
            stopped = "nodes"
            break
        if time.perf_counter() > deadline:
            stopped = "time"
            break
    sel = None if best[0] < 0 else best.copy()
    return sel, float(scal[0]), int(ints[2]), float(scal[1]), stopped
