"""Combinatorial numerics shared by the IQP solvers: assignment, enumeration, local search, and
branch and bound with Gilmore-Lawler bounds.

Everything works in *pair space*: the allowed assignments of an :class:`~hiercorr.iqp.IQPProblem`
are listed as pairs ``p = (rows[p], cols[p])`` (sorted by row, :func:`pair_space`) with linear
costs ``lin[p]`` and the quadratic weights ``w[p, p']`` of :meth:`IQPProblem.pair_weights`, so
the cost of a problem with ``P`` allowed pairs is ``P^2`` whatever ``n`` and ``m``. A feasible
solution picks one pair in every row with distinct columns; its value is

    F = sum_p lin[p] x_p + sum_{p != p'} w[p, p'] x_p x_p'

(ordered pairs). Nothing here assumes how ``w`` was made: it is any nonnegative symmetric matrix
that is 0 between pairs sharing a row or a column.

The functions are pure: arrays in, arrays out; deadlines and node budgets are arguments. The
branch and bound's default bound for the ``pulp`` solver, ``bound="hahn_grant"``, runs in
:mod:`hiercorr.qap_compiled` (numba); ``bound="gl"`` is the numpy one here.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from . import qap_compiled
from ._arrays import readonly
from .errors import SolverError
from .iqp import IQPProblem

__all__ = [
    "replicator_dynamics",
    "ENUMERATION_LIMIT",
    "PairSpace",
    "pair_space",
    "pair_cost_tensor",
    "linear_assignment",
    "enumerate_optimum",
    "local_search",
    "BranchAndBoundResult",
    "branch_and_bound",
    "pair_lower_bounds",
    "reformulate",
    "drop_isolated_pairs",
    "restrict",
]

log = logging.getLogger(__name__)

ENUMERATION_LIMIT = 2000
"""Problems with at most this many injective assignments (m!/(m-n)!) may be enumerated."""

ASCENT_ITERATIONS = 10
"""Default iterations of :func:`reformulate` before branch and bound."""

NODE_ASCENT = 0
"""Default iterations of the same ascent on each node's subproblem."""

HAHN_GRANT_ITERATIONS = 5
"""Most iterations of the Hahn-Grant ascent (``bound="hahn_grant"``); it stops earlier when an
iteration gains less than a relative 1e-9."""


@dataclass(frozen=True, eq=False)
class PairSpace:
    """The allowed assignments of an IQP as a list of pairs.

    Attributes
    ----------
    n, m : int
        Rows and columns of the problem.
    rows, cols : (P,) int64
        Pair ``p`` assigns row ``rows[p]`` to column ``cols[p]``; sorted by row, then column.
    lin : (P,) float64
        Linear cost of each pair.
    w : (P, P) float64
        Quadratic weights (symmetric, nonnegative, 0 between pairs sharing a row or a column).
    starts : (n + 1,) int64
        The pairs of row ``i`` are ``starts[i]:starts[i + 1]``.
    """

    n: int
    m: int
    rows: NDArray[np.int64]
    cols: NDArray[np.int64]
    lin: NDArray[np.float64]
    w: NDArray[np.float64]
    starts: NDArray[np.int64]

    @property
    def size(self) -> int:
        """Number of pairs P."""
        return int(self.rows.size)

    def index(self, assignment: NDArray[np.int64]) -> NDArray[np.int64]:
        """Pair index of each row's column in ``assignment`` (every pair must be allowed)."""
        lookup = np.full((self.n, self.m), -1, dtype=np.int64)
        lookup[self.rows, self.cols] = np.arange(self.size)
        idx = lookup[np.arange(self.n), np.asarray(assignment, dtype=np.int64)]
        if np.any(idx < 0):
            raise SolverError(f"assignment {np.asarray(assignment).tolist()} uses a pair that is not allowed")
        return idx

    def value(self, sel: NDArray[np.int64]) -> float:
        """F of the pairs ``sel`` (one per row)."""
        return float(self.lin[sel].sum() + self.w[np.ix_(sel, sel)].sum())


def pair_space(problem: IQPProblem, keep: NDArray[np.bool_] | None = None) -> PairSpace:
    """List the allowed pairs of ``problem`` (optionally only those where ``keep``).

    Parameters
    ----------
    problem : IQPProblem
    keep : (n, m) bool, optional
        A subset of ``problem.allowed`` (e.g. after fixing pairs that cannot be optimal).

    Returns
    -------
    PairSpace
    """
    n, m = problem.shape
    mask = problem.allowed if keep is None else (problem.allowed & keep)
    rows, cols = np.nonzero(mask)
    rows, cols = rows.astype(np.int64), cols.astype(np.int64)
    w = problem.pair_weights(rows, cols) if problem.has_quadratic else np.zeros((rows.size, rows.size))
    starts = np.searchsorted(rows, np.arange(n + 1)).astype(np.int64)
    return PairSpace(n=n, m=m, rows=rows, cols=cols, lin=problem.linear[rows, cols].astype(np.float64),
                     w=w, starts=starts)


def pair_cost_tensor(dist_a: NDArray[np.float64], dist_b: NDArray[np.float64],
                     alpha: float) -> NDArray[np.float64]:
    """The paper's quadratic weights ``q[i, j, i2, j2] = alpha |dist_a[i, i2] - dist_b[j, j2]|``.

    Entries with ``i == i2`` or ``j == j2`` (two assignments that share an element, never
    both chosen) are 0, so ``F(x) = sum lin + sum_{p, p'} q[p, p'] x_p x_p'`` over ordered pairs.

    Parameters
    ----------
    dist_a : (n, n) float64
    dist_b : (m, m) float64
    alpha : float

    Returns
    -------
    (n, m, n, m) float64
        Symmetric under ``(i, j) <-> (i2, j2)``, nonnegative.
    """
    a = np.asarray(dist_a, dtype=np.float64)
    b = np.asarray(dist_b, dtype=np.float64)
    n, m = a.shape[0], b.shape[0]
    q = alpha * np.abs(a[:, None, :, None] - b[None, :, None, :])  # (n, m, n, m)
    q[np.arange(n), :, np.arange(n), :] = 0.0
    q[:, np.arange(m), :, np.arange(m)] = 0.0
    return q


def linear_assignment(costs: NDArray[np.float64], allowed: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Minimum-cost one-to-one assignment of every row, on allowed pairs only.

    Parameters
    ----------
    costs : (n, m) float64, n <= m
    allowed : (n, m) bool

    Returns
    -------
    (n,) int64
        Column of each row.

    Raises
    ------
    SolverError
        If no assignment of every row to a distinct allowed column exists.
    """
    c = np.where(allowed, costs, np.inf)
    try:
        rows, cols = linear_sum_assignment(c)
    except ValueError as exc:  # scipy: "cost matrix is infeasible"
        raise SolverError(
            f"the IQP is infeasible: no assignment of all {c.shape[0]} rows to distinct allowed "
            f"columns exists ({int(allowed.sum())} allowed pairs of {allowed.size})"
        ) from exc
    out = np.empty(c.shape[0], dtype=np.int64)
    out[rows] = cols
    return out


@lru_cache(maxsize=64)
def _injections(n: int, m: int) -> NDArray[np.int64]:
    """Every injective map of n rows into m columns, shape (m!/(m-n)!, n), read-only."""
    return readonly(np.array(list(itertools.permutations(range(m), n)), dtype=np.int64).reshape(-1, n))


def enumerate_optimum(linear: NDArray[np.float64], q: NDArray[np.float64],
                      allowed: NDArray[np.bool_]) -> tuple[NDArray[np.int64], float]:
    """Optimum by evaluating every feasible assignment at once (tiny problems only).

    Ties go to the first assignment in lexicographic order.

    Parameters
    ----------
    linear : (n, m) float64
    q : (n, m, n, m) float64
        Quadratic weights, e.g. :meth:`IQPProblem.pair_tensor`.
    allowed : (n, m) bool

    Returns
    -------
    assignment : (n,) int64
    value : float

    Raises
    ------
    SolverError
        If no feasible assignment exists.
    """
    n, m = linear.shape
    perms = _injections(n, m)  # (N, n)
    rows = np.arange(n)
    perms = perms[allowed[rows, perms].all(axis=1)]
    if perms.shape[0] == 0:
        raise SolverError(f"the IQP is infeasible: no assignment of all {n} rows to distinct allowed columns")
    values = linear[rows, perms].sum(axis=1)
    if n > 1:
        values = values + q[rows[:, None], perms[:, :, None], rows[None, :], perms[:, None, :]].sum(axis=(1, 2))
    best = int(np.argmin(values))
    return perms[best].copy(), float(values[best])


def local_search(space: PairSpace, sel: NDArray[np.int64], *, max_moves: int = 10_000
                 ) -> tuple[NDArray[np.int64], float]:
    """Best-improvement descent over moves (a row to a free column) and swaps (two rows
    exchange their columns).

    Deterministic: each step takes the most improving move (the first in pair order on ties)
    and stops when none improves by more than a relative 1e-12.

    Parameters
    ----------
    space : PairSpace
    sel : (n,) int64
        Starting pairs, one per row (e.g. from :meth:`PairSpace.index` of the linear assignment).
    max_moves : int
        Most moves applied.

    Returns
    -------
    sel : (n,) int64
        The pairs of a local optimum.
    value : float
    """
    n, m = space.n, space.m
    sel = np.array(sel, dtype=np.int64)
    lookup = np.full((n, m), -1, dtype=np.int64)
    lookup[space.rows, space.cols] = np.arange(space.size)
    value = space.value(sel)
    for _ in range(max_moves):
        s = space.w[:, sel].sum(axis=1)  # (P,): interaction of each pair with the chosen ones
        cur = space.lin[sel] + 2.0 * s[sel]  # (n,): what each row's choice costs now
        used = np.zeros(m, dtype=bool)
        used[space.cols[sel]] = True
        # moves to a free column: pair p replaces sel[rows[p]]; s[p] includes w[p, sel[row]] = 0
        move = space.lin + 2.0 * s - cur[space.rows]
        move[used[space.cols]] = np.inf
        # swaps: rows i, k exchange columns
        col = space.cols[sel]
        p_ik = lookup[np.arange(n)[:, None], col[None, :]]  # (n, n): pair (i, col_k)
        ok = p_ik >= 0
        ok &= ok.T
        np.fill_diagonal(ok, False)
        safe = np.where(ok, p_ik, 0)
        gain = space.lin[safe] + 2.0 * s[safe]  # row i on col_k, against the current others
        swap = gain + gain.T - cur[:, None] - cur[None, :]
        swap += 2.0 * space.w[safe, safe.T] + 2.0 * space.w[sel[:, None], sel[None, :]]
        swap[~ok] = np.inf
        bm, bs = int(np.argmin(move)), int(np.argmin(swap))
        tol = 1e-12 * max(1.0, abs(value))
        if min(move[bm], swap.flat[bs]) >= -tol:
            break
        if move[bm] <= swap.flat[bs]:
            sel[space.rows[bm]] = bm
        else:
            i, k = divmod(bs, n)
            sel[i], sel[k] = safe[i, k], safe[k, i]
        value = space.value(sel)
    return sel, value


@dataclass(frozen=True, eq=False)
class BranchAndBoundResult:
    """The outcome of :func:`branch_and_bound`.

    Attributes
    ----------
    sel : (n,) int64
        Pairs of the best assignment found.
    value : float
        Its objective.
    proven : bool
        True when the search was complete (``value`` is the optimum).
    nodes : int
        Nodes explored.
    root_bound : float
        The Gilmore-Lawler bound at the root (a lower bound on the optimum).
    stopped_by : str
        "" when proven, else "nodes" or "time".
    """

    sel: NDArray[np.int64]
    value: float
    proven: bool
    nodes: int
    root_bound: float
    stopped_by: str = ""


def _blocked(space: PairSpace) -> NDArray[np.float64]:
    """w with +inf between pairs of different rows sharing a column (they cannot coexist)."""
    wb = space.w.copy()
    clash = (space.cols[:, None] == space.cols[None, :]) & (space.rows[:, None] != space.rows[None, :])
    wb[clash] = np.inf
    return wb


def reformulate(space: PairSpace, iterations: int) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """An equivalent objective whose Gilmore-Lawler bound is tighter (a dual ascent).

    Returns ``(const, lin2, c2)`` with ``F(x) = const + sum_p lin2[p] x_p + sum_{p != p'}
    c2[p, p'] x_p x_p'`` for every feasible ``x``, ``lin2 >= 0``, ``c2 >= 0`` (asymmetric,
    +inf between pairs that clash on a column, 0 within a row). One iteration: each pair's
    cheapest partner in each other row (the Gilmore-Lawler step) is moved into its linear
    cost, the row minimum of those costs into ``const``; the residual quadratic weights are
    symmetrised (``x_p x_p' = x_p' x_p``), and each pair's remaining linear cost is spread over
    its compatible partners in the other rows (``x_p = sum_{p' in row r} x_p x_p'`` for every
    other row r, since exactly one pair of r is chosen and it cannot clash with p). Each
    iteration keeps the identity and does not decrease ``const`` (the Hahn-Grant idea, with
    row minima in place of the inner assignment problems).

    Parameters
    ----------
    space : PairSpace
        Every pair must have a compatible partner in every other row
        (:func:`drop_isolated_pairs`).
    iterations : int
        0 returns the problem itself (const 0).
    """
    c = _blocked(space)
    if space.n < 2 or space.size == 0:
        return 0.0, space.lin.copy(), c
    return _ascent(c, space.lin.copy(), space.rows, space.starts[:-1], iterations)


def _ascent(c: NDArray[np.float64], lin: NDArray[np.float64], rows: NDArray[np.int64],
            seg: NDArray[np.int64], iterations: int) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """:func:`reformulate` on arrays: ``c`` (P, P) with +inf at clashes and 0 within a row,
    ``rows`` sorted, ``seg`` the start of each row's run (at least two rows)."""
    n = seg.size
    const = 0.0
    run = _row_starts(rows)[1]
    clash = ~np.isfinite(c)
    same_row = rows[:, None] == rows[None, :]
    for _ in range(iterations):
        mins = np.minimum.reduceat(c, seg, axis=1)  # (P, n); 0 in the own row
        resid = c - mins[:, run]
        h = lin + mins.sum(axis=1)
        u = np.minimum.reduceat(h, seg)
        const += float(u.sum())
        red = h - u[run]
        resid[clash] = 0.0
        c = 0.5 * (resid + resid.T)
        c += (red / (n - 1))[:, None]
        c[same_row] = 0.0
        c[clash] = np.inf
        lin = np.zeros_like(lin)
    return const, lin, c


def drop_isolated_pairs(space: PairSpace) -> NDArray[np.bool_]:
    """Pairs that some feasible assignment could use, by a cheap test.

    A row left with one pair is forced to its column, so the other rows' pairs in that
    column are dropped; repeated until nothing changes.

    Returns
    -------
    (P,) bool
        True for the pairs kept.

    Raises
    ------
    SolverError
        If some row loses every pair, or two forced rows want the same column.
    """
    keep = np.ones(space.size, dtype=bool)
    while True:
        counts = np.bincount(space.rows[keep], minlength=space.n)
        if np.any(counts == 0):
            raise SolverError(f"the IQP is infeasible: row {int(np.argmin(counts))} has no usable column left")
        forced = keep & (counts[space.rows] == 1)
        owner = np.full(space.m, -1, dtype=np.int64)
        owner[space.cols[forced]] = space.rows[forced]
        if np.count_nonzero(owner >= 0) < np.count_nonzero(forced):
            raise SolverError("the IQP is infeasible: two rows are forced to the same column")
        o = owner[space.cols]
        ok = keep & ((o < 0) | (o == space.rows))
        if np.array_equal(ok, keep):
            return keep
        keep = ok


def restrict(space: PairSpace, keep: NDArray[np.bool_]) -> PairSpace:
    """The pairs where ``keep``, as a new :class:`PairSpace`."""
    idx = np.flatnonzero(keep)
    rows = space.rows[idx]
    starts = np.searchsorted(rows, np.arange(space.n + 1)).astype(np.int64)
    if np.any(np.diff(starts) == 0):
        raise SolverError("the IQP is infeasible: some row has no usable pair left")
    return PairSpace(n=space.n, m=space.m, rows=rows, cols=space.cols[idx], lin=space.lin[idx],
                     w=space.w[np.ix_(idx, idx)], starts=starts)


def _row_starts(rows: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """For pairs sorted by row: the start of each row's run, and each pair's run index."""
    change = np.empty(rows.size, dtype=bool)
    if rows.size:
        change[0] = True
        np.not_equal(rows[1:], rows[:-1], out=change[1:])
    run = np.cumsum(change)
    run -= 1
    return np.flatnonzero(change), run


def _gl_costs(wb: NDArray[np.float64], base: NDArray[np.float64], free: NDArray[np.int64],
              free_rows: NDArray[np.int64], seg: NDArray[np.int64]) -> NDArray[np.float64]:
    """Gilmore-Lawler cost of each free pair: its cost with the fixed rows (``base``) plus, for
    every other free row, its cheapest compatible partner there.

    ``free`` lists the free pairs sorted by row, ``seg`` the start of each free row's run in
    ``free`` (one entry per row of ``free_rows``).
    """
    sub = wb.take(free, axis=0).take(free, axis=1).T  # (F, F), partners along axis 0
    mins = np.minimum.reduceat(sub, seg, axis=0)  # (R, F): cheapest partner in each free row
    return base[free] + mins.sum(axis=0)  # own row contributes 0 (w is 0 within a row)


def _node_bound(wb: NDArray[np.float64], base: NDArray[np.float64], space: PairSpace,
                free: NDArray[np.int64], n_free_rows: int, ascent: int = 0
                ) -> tuple[float, NDArray[np.int64] | None, NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Bound of a node from its free pairs: (bound, completing pairs or None, h, row runs, the
    free pairs that remain after dropping those without a completion).

    ``n_free_rows`` rows are unfixed; if some has no free pair left the node is infeasible.
    """
    empty = np.zeros(0, dtype=np.int64)
    if free.size == 0:
        return math.inf, None, np.zeros(0), empty, free
    rows = space.rows[free]
    seg, run = _row_starts(rows)
    if seg.size < n_free_rows:
        return math.inf, None, np.zeros(0), empty, free
    const = 0.0
    if ascent and seg.size > 1:
        sub = wb[np.ix_(free, free)]
        while True:  # drop pairs with no compatible partner in some free row
            ok = np.isfinite(np.minimum.reduceat(sub, seg, axis=1)).all(axis=1)
            if ok.all():
                break
            free, sub, rows = free[ok], sub[np.ix_(ok, ok)], rows[ok]
            if free.size == 0:
                return math.inf, None, np.zeros(0), empty, free
            seg, run = _row_starts(rows)
            if seg.size < n_free_rows:
                return math.inf, None, np.zeros(0), empty, free
        const, lin, c = _ascent(sub, base[free], rows, seg, ascent)
        mins = np.minimum.reduceat(c, seg, axis=1)
        h = lin + mins.sum(axis=1)
    else:
        h = _gl_costs(wb, base, free, rows[seg], seg)
    bound, chosen = _lap_bound(space, free, run, seg, h)
    return bound + const, chosen, h, seg, free


def _lap_bound(space: PairSpace, free: NDArray[np.int64], r_of: NDArray[np.int64], seg: NDArray[np.int64],
               h: NDArray[np.float64]) -> tuple[float, NDArray[np.int64] | None]:
    """The linear assignment over the free pairs' bound costs ``h`` (``r_of``: each free pair's
    free-row index): (value, chosen pairs), (inf, None) when none exists."""
    present = np.zeros(space.m + 1, dtype=np.int64)
    present[space.cols[free] + 1] = 1
    n_cols = int(present.sum())
    if n_cols < seg.size:  # fewer free columns than free rows
        return math.inf, None
    c_of = np.cumsum(present)[space.cols[free]]
    mat = np.full((seg.size, n_cols), np.inf)
    mat[r_of, c_of] = h
    try:
        ri, ci = linear_sum_assignment(mat)
    except ValueError:  # no completion avoids a clash
        return math.inf, None
    bound = float(mat[ri, ci].sum())
    if not np.isfinite(bound):
        return math.inf, None
    at = np.full(mat.shape, -1, dtype=np.int64)
    at[r_of, c_of] = np.arange(free.size)
    return bound, free[at[ri, ci]]


def branch_and_bound(space: PairSpace, incumbent: NDArray[np.int64] | None = None, *,
                     node_limit: int = 0, deadline: float = math.inf,
                     ascent: int = ASCENT_ITERATIONS, node_ascent: int = NODE_ASCENT,
                     bound: str = "gl") -> BranchAndBoundResult:
    """Depth-first branch and bound on the assignment with the Gilmore-Lawler bound of the
    :func:`reformulate` form of the objective (same value for every feasible assignment).

    At a node some rows are fixed. Each free pair gets its linear cost, twice its weight with
    the fixed pairs, and, for every other free row, its cheapest compatible quadratic partner
    there; a linear assignment over these costs bounds every completion from below (each
    ordered pair of free rows is counted once, from its first row). The bound's own
    assignment is evaluated as a candidate. The search branches on the free row whose
    second-cheapest pair has the largest bound cost (a forced row first), children in
    increasing bound-cost order.

    Parameters
    ----------
    space : PairSpace
    incumbent : (n,) int64, optional
        Pairs of a known feasible solution (e.g. :func:`local_search`'s).
    node_limit : int
        Stop after this many nodes (0: no limit); deterministic, unlike ``deadline``.
    deadline : float
        ``time.perf_counter()`` value at which to stop.
    ascent : int
        Iterations of :func:`reformulate` before the search (0: the plain Gilmore-Lawler
        bound on the problem as given).
    node_ascent : int
        Iterations of the same ascent on each node's subproblem.
    bound : {"gl", "hahn_grant"}
        "gl": the row-minima ascent of :func:`reformulate` (``ascent`` iterations).
        "hahn_grant": the Hahn-Grant ascent with inner linear assignments
        (:func:`hiercorr.qap_compiled.hahn_grant`, ``HAHN_GRANT_ITERATIONS``), whose column
        slacks each node takes back on the columns its completions must leave unused; needs
        numba, falls back to "gl" without it. Same optimum, fewer nodes.

    Returns
    -------
    BranchAndBoundResult

    Raises
    ------
    SolverError
        If no feasible assignment exists.
    """
    keep = drop_isolated_pairs(space)
    if not keep.all():
        idx = np.flatnonzero(keep)
        back = np.full(space.size, -1, dtype=np.int64)
        back[idx] = np.arange(idx.size)
        start = None
        if incumbent is not None and np.all(back[np.asarray(incumbent)] >= 0):
            start = back[np.asarray(incumbent)]
        res = branch_and_bound(restrict(space, keep), start, node_limit=node_limit, deadline=deadline,
                               ascent=ascent, node_ascent=node_ascent, bound=bound)
        if incumbent is not None and start is None and space.value(np.asarray(incumbent)) <= res.value:
            return BranchAndBoundResult(sel=np.array(incumbent, dtype=np.int64), value=space.value(np.asarray(incumbent)),
                                        proven=res.proven, nodes=res.nodes, root_bound=res.root_bound,
                                        stopped_by=res.stopped_by)
        return BranchAndBoundResult(sel=idx[res.sel], value=res.value, proven=res.proven, nodes=res.nodes,
                                    root_bound=res.root_bound, stopped_by=res.stopped_by)
    n = space.n
    if bound not in ("gl", "hahn_grant"):
        raise SolverError(f"bound must be 'gl' or 'hahn_grant', got {bound!r}")
    if bound == "hahn_grant" and n > 1 and qap_compiled.available():
        try:
            return _compiled_search(space, incumbent, node_limit, deadline)
        except SolverError:
            raise
        except Exception as exc:  # noqa: BLE001 - a kernel that fails to compile: the numpy bound
            qap_compiled.disable(f"{type(exc).__name__}: {exc}")
    const, lin2, wb = reformulate(space, ascent)
    best_sel = None if incumbent is None else np.array(incumbent, dtype=np.int64)
    best_val = math.inf if best_sel is None else space.value(best_sel)
    nodes = 0
    stopped = ""
    root_bound = math.inf
    fixed = np.full(n, -1, dtype=np.int64)

    def visit(base: NDArray[np.float64], free: NDArray[np.int64], g: float, depth: int) -> None:
        nonlocal best_sel, best_val, nodes, stopped, root_bound
        nodes += 1
        if node_limit and nodes > node_limit:
            stopped = "nodes"
            return
        if time.perf_counter() > deadline:
            stopped = "time"
            return
        bound, chosen, h, seg, free = _node_bound(wb, base, space, free, n - depth, node_ascent)
        bound += g + const
        if nodes == 1:
            root_bound = bound
        if chosen is None or not np.isfinite(bound):
            return
        tol = 1e-9 * max(1.0, abs(best_val)) if np.isfinite(best_val) else 0.0
        if bound >= best_val - tol:
            return
        cand = fixed.copy()
        cand[space.rows[chosen]] = chosen
        value = space.value(cand)
        if value < best_val - tol:
            best_sel, best_val = cand, value
            tol = 1e-9 * max(1.0, abs(best_val))
            if bound >= value - tol:
                return
        if seg.size == 1:
            return  # one free row: the bound's assignment is the best leaf
        counts = np.diff(seg, append=free.size)
        # fail first: the free row whose second-cheapest pair is dearest (chosen against the
        # fewest-pairs and largest-regret rules on the TOSCA leaf problems: docs/benchmarks.md)
        hs = np.where(np.isfinite(h), h, np.inf)
        first = np.minimum.reduceat(hs, seg)
        second = np.minimum.reduceat(np.where(hs == np.repeat(first, counts), np.inf, hs), seg)
        second = np.where(counts == 1, np.inf, np.where(np.isfinite(second), second, first))
        k = int(np.argmax(second))
        lo, hi = int(seg[k]), int(seg[k]) + int(counts[k])
        branch = free[lo:hi]
        order = np.argsort(h[lo:hi], kind="stable")
        for p in branch[order]:
            if stopped:
                return
            keep = np.isfinite(wb[p, free])
            keep[lo:hi] = False
            fixed[space.rows[p]] = p
            visit(base + wb[p] + wb[:, p], free[keep], g + float(base[p]), depth + 1)
            fixed[space.rows[p]] = -1
            if best_val < math.inf and bound >= best_val - 1e-9 * max(1.0, abs(best_val)):
                return

    visit(lin2, np.arange(space.size, dtype=np.int64), 0.0, 0)
    if best_sel is None:
        if stopped:
            raise SolverError(f"no feasible assignment found before the search stopped ({stopped})")
        raise SolverError(f"the IQP is infeasible: no assignment of all {n} rows to distinct allowed columns")
    return BranchAndBoundResult(sel=best_sel, value=float(best_val), proven=not stopped, nodes=nodes,
                                root_bound=float(root_bound), stopped_by=stopped)


def _compiled_search(space: PairSpace, incumbent: NDArray[np.int64] | None, node_limit: int,
                     deadline: float) -> BranchAndBoundResult:
    """:func:`branch_and_bound` with ``bound="hahn_grant"``, in :mod:`hiercorr.qap_compiled`."""
    hg = qap_compiled.hahn_grant(_blocked(space), space.lin, space.rows, space.cols, HAHN_GRANT_ITERATIONS)
    start = None if incumbent is None else np.asarray(incumbent, dtype=np.int64)
    sel, value, nodes, root_bound, stopped = qap_compiled.search(hg, space.w, space.lin, space.rows, start,
                                                                 node_limit, deadline)
    if sel is None:
        if stopped:
            raise SolverError(f"no feasible assignment found before the search stopped ({stopped})")
        raise SolverError(f"the IQP is infeasible: no assignment of all {space.n} rows to distinct allowed columns")
    return BranchAndBoundResult(sel=sel, value=value, proven=not stopped, nodes=nodes, root_bound=root_bound,
                                stopped_by=stopped)


def pair_lower_bounds(space: PairSpace, ascent: int = ASCENT_ITERATIONS) -> NDArray[np.float64]:
    """A lower bound on the objective of every solution that uses pair ``p``, for each p.

    The bound of the branch-and-bound node that fixes ``p`` alone (after ``ascent``
    iterations of :func:`reformulate`). A pair whose bound is above a known solution's value
    is in no optimal solution and can be left out of a model.

    Returns
    -------
    (P,) float64
        +inf where fixing ``p`` leaves no completion.
    """
    out = np.full(space.size, np.inf)
    keep = drop_isolated_pairs(space)
    idx = np.flatnonzero(keep)
    sub = restrict(space, keep)
    const, lin2, wb = reformulate(sub, ascent)
    if sub.n == 1:
        out[idx] = const + lin2
        return out
    for k in range(sub.size):
        free = np.flatnonzero(np.isfinite(wb[k]) & (sub.rows != sub.rows[k]))
        bound, _, _, _, _ = _node_bound(wb, lin2 + wb[k] + wb[:, k], sub, free, sub.n - 1)
        out[idx[k]] = const + lin2[k] + bound
    return out


def replicator_dynamics(payoff: NDArray[np.float64], *, max_iter: int = 1000,
                        tol: float = 1e-10) -> NDArray[np.float64]:
    """Discrete replicator dynamics ``x <- x * (A x) / (x' A x)`` from the barycentre.

    Parameters
    ----------
    payoff : (K, K) float64, nonnegative
    max_iter : int
    tol : float
        Stop when the L1 change of ``x`` falls below it.

    Returns
    -------
    (K,) float64
        A point of the simplex (an ESS of the game when the dynamics converged).
    """
    k = payoff.shape[0]
    x = np.full(k, 1.0 / k)
    for _ in range(max_iter):
        ax = payoff @ x
        mean = float(x @ ax)
        if mean <= 0.0:
            break
        new = x * ax / mean
        if float(np.abs(new - x).sum()) < tol:
            x = new
            break
        x = new
    return x
