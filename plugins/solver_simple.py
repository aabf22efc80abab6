"""Two simple IQP solvers, and the numerics the other IQP solvers share.

``exact``
    Proven optimum of the IQP of Eq. 10/13: vectorised enumeration when the problem is tiny,
    depth-first branch-and-bound with the Gilmore-Lawler bound otherwise.
``lap``
    The linear terms only, solved by :func:`scipy.optimize.linear_sum_assignment` (an
    ablation: what matching gives without the geometric consistency term).

Module-level functions (:func:`pair_cost_tensor`, :func:`linear_assignment`,
:func:`enumerate_optimum`, :func:`branch_and_bound`) are pure functions on arrays; the
plugin classes only hold their parameters and call them.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from dataclasses import dataclass
from functools import lru_cache
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from hiercorr._arrays import readonly
from hiercorr.errors import SolverError
from hiercorr.hookspecs import hookimpl
from hiercorr.iqp import IQPProblem, IQPSolution
from hiercorr.params import check_float, check_int

__all__ = [
    "ExactSolver",
    "LinearAssignmentSolver",
    "pair_cost_tensor",
    "linear_assignment",
    "enumerate_optimum",
    "branch_and_bound",
]

log = logging.getLogger(__name__)

ENUMERATION_LIMIT = 2000
"""Problems with at most this many injective assignments (m!/(m-n)!) are enumerated."""


def pair_cost_tensor(dist_a: NDArray[np.float64], dist_b: NDArray[np.float64],
                     alpha: float) -> NDArray[np.float64]:
    """The quadratic weights ``q[i, j, i2, j2] = alpha |dist_a[i, i2] - dist_b[j, j2]|``.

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

    Parameters
    ----------
    linear : (n, m) float64
    q : (n, m, n, m) float64
        From :func:`pair_cost_tensor`.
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


def _blocked_tensor(q: NDArray[np.float64], allowed: NDArray[np.bool_]) -> NDArray[np.float64]:
    """q with +inf where (i2, j2) cannot accompany (i, j): same column or not allowed.

    Entries with ``i == i2`` stay 0 so that a row contributes nothing to its own bound.
    """
    n, m = allowed.shape
    qb = q.copy()
    qb[:, :, ~allowed] = np.inf
    same_col = np.broadcast_to(np.eye(m, dtype=bool)[None, :, None, :], qb.shape)
    qb[same_col] = np.inf
    qb[np.arange(n), :, np.arange(n), :] = 0.0
    return qb


def _objective(linear: NDArray[np.float64], q: NDArray[np.float64], x: NDArray[np.int64]) -> float:
    rows = np.arange(x.size)
    return float(linear[rows, x].sum() + q[rows[:, None], x[:, None], rows[None, :], x[None, :]].sum())


def branch_and_bound(linear: NDArray[np.float64], q: NDArray[np.float64], allowed: NDArray[np.bool_],
                     *, deadline: float = math.inf) -> tuple[NDArray[np.int64], float, bool, int]:
    """Depth-first branch-and-bound with the Gilmore-Lawler bound.

    At a node with some rows assigned, each free pair (r, j) gets the cost it adds with the
    assigned rows plus, for every other free row, the cheapest quadratic partner it could
    have; a linear assignment over these costs bounds every completion from below. The
    bound's own assignment, completed, is evaluated as a candidate incumbent.

    Parameters
    ----------
    linear : (n, m) float64
    q : (n, m, n, m) float64
        From :func:`pair_cost_tensor` (nonnegative).
    allowed : (n, m) bool
    deadline : float
        ``time.perf_counter()`` value at which to stop and return the incumbent.

    Returns
    -------
    assignment : (n,) int64
    value : float
    proven : bool
        False if the deadline stopped the search (the assignment is the best incumbent).
    nodes : int
        Nodes explored.

    Raises
    ------
    SolverError
        If no feasible assignment exists.
    """
    n, m = linear.shape
    qb = _blocked_tensor(q, allowed)
    x0 = linear_assignment(linear, allowed)
    best = {"x": x0, "value": _objective(linear, q, x0), "nodes": 0, "stopped": False}
    assign = np.full(n, -1, dtype=np.int64)

    def node(extra: NDArray[np.float64], free: NDArray[np.bool_], g: float) -> None:
        best["nodes"] += 1
        if time.perf_counter() > deadline:
            best["stopped"] = True
            return
        rem = np.flatnonzero(assign < 0)
        cols = np.flatnonzero(free)
        sub = qb[np.ix_(rem, cols, rem, cols)]  # (R, F, R, F)
        h = extra[np.ix_(rem, cols)] + sub.min(axis=3).sum(axis=2)  # (R, F), inf where impossible
        try:
            r_idx, c_idx = linear_sum_assignment(h)
        except ValueError:  # no completion
            return
        bound = g + float(h[r_idx, c_idx].sum())
        tol = 1e-9 * max(1.0, abs(best["value"]))
        if bound >= best["value"] - tol:
            return
        cand = assign.copy()
        cand[rem[r_idx]] = cols[c_idx]
        value = _objective(linear, q, cand)
        if value < best["value"] - tol:
            best["x"], best["value"] = cand, value
            if bound >= value - tol:
                return
        if rem.size == 1:
            return  # the bound's assignment is the leaf, already evaluated
        finite = np.isfinite(h)
        k = int(np.argmin(finite.sum(axis=1)))  # branch on the most constrained row
        r = int(rem[k])
        for f in np.argsort(h[k], kind="stable"):
            if not finite[k, f] or best["stopped"]:
                break
            j = int(cols[f])
            assign[r] = j
            free[j] = False
            node(extra + 2.0 * q[r, j], free, g + float(extra[r, j]))
            free[j] = True
            assign[r] = -1

    node(np.where(allowed, linear, np.inf), np.ones(m, dtype=bool), 0.0)
    return np.asarray(best["x"], dtype=np.int64), float(best["value"]), not best["stopped"], int(best["nodes"])


@dataclass(frozen=True, kw_only=True)
class ExactSolver:
    """Proven optimum of the IQP by enumeration (tiny sizes) or branch-and-bound.

    Parameters
    ----------
    max_rows : int
        Largest number of rows accepted; larger problems raise SolverError (use "pulp").
    time_limit : float
        Seconds before the search stops and returns its incumbent with status "feasible".
    """

    name: ClassVar[str] = "exact"
    max_rows: int = 12
    time_limit: float = 10.0

    def __post_init__(self) -> None:
        check_int(self.name, "max_rows", self.max_rows, low=1)
        check_float(self.name, "time_limit", self.time_limit, low=0.0, closed="neither")

    def solve(self, problem: IQPProblem) -> IQPSolution:
        """Return a proven optimal assignment, or the incumbent at the time limit."""
        start = time.perf_counter()
        n, m = problem.shape
        if n > self.max_rows:
            raise SolverError(
                f"the exact solver accepts at most max_rows={self.max_rows} rows, got an IQP with "
                f"n={n}; use the 'pulp' solver for problems of this size"
            )
        allowed = problem.allowed
        message = ""
        proven = True
        if not problem.has_quadratic:
            x = linear_assignment(problem.linear, allowed)
            message = "no quadratic term: linear assignment is exact"
        else:
            q = problem.pair_tensor()
            if math.perm(m, n) <= ENUMERATION_LIMIT:
                x, _ = enumerate_optimum(problem.linear, q, allowed)
                message = f"enumerated {math.perm(m, n)} assignments"
            else:
                x, _, proven, nodes = branch_and_bound(problem.linear, q, allowed,
                                                       deadline=start + self.time_limit)
                message = f"branch-and-bound, {nodes} nodes"
                if not proven:
                    message = f"time limit of {self.time_limit:g} s reached; best incumbent after {nodes} nodes"
        return IQPSolution(assignment=x, objective=problem.objective(x),
                           status="optimal" if proven else "feasible", solver=self.name,
                           seconds=time.perf_counter() - start, message=message)


@dataclass(frozen=True, kw_only=True)
class LinearAssignmentSolver:
    """Linear terms only, by the Hungarian method (an ablation without geometric consistency).

    Parameters
    ----------
    (none)
    """

    name: ClassVar[str] = "lap"

    def solve(self, problem: IQPProblem) -> IQPSolution:
        """Return the minimum of the linear costs over one-to-one assignments (status "heuristic")."""
        start = time.perf_counter()
        x = linear_assignment(problem.linear, problem.allowed)
        return IQPSolution(assignment=x, objective=problem.objective(x), status="heuristic",
                           solver=self.name, seconds=time.perf_counter() - start,
                           message="linear terms only (quadratic term ignored)")


@hookimpl
def hiercorr_register_iqp_solvers(register) -> None:  # type: ignore[no-untyped-def]
    """Register the exact and lap solvers."""
    register(ExactSolver)
    register(LinearAssignmentSolver)
