"""The integer quadratic program of Eq. 10 and Eq. 13, as data shared by every IQP solver.

Given ``n <= m`` elements ``t_i`` and ``s_j``, a binary ``x`` of shape (n, m) is feasible when
every row has exactly one 1 and every column at most one (Eq. 12 as docs/paper-reading.md reads it), and
only allowed pairs are used. The objective is

    F(x) = sum_ij linear[i, j] x_ij
         + sum_{i != i', j != j'} w(i, j, i', j') x_ij x_i'j'

    w(i, j, i', j') = alpha * |dist_a[i, i'] - dist_b[j, j']|
                    + orient_weight * mean_r |orient_a[r, i, i'] - orient_b[r, j, j']|

with the quadratic sum over ordered pairs of distinct assignments, as printed in the paper. The
second term (hiercorr's, not the paper's; 0 unless orientation channels are given) compares
signed orientations: ``orient_a[r, i, i']`` is the orientation of the pair (i, i') seen from the
r-th reference point of the row shape, a quantity an isometry keeps and a reflection flips. Every
solver reads the quadratic weights through :meth:`IQPProblem.pair_weights` (or
:meth:`IQPProblem.pair_tensor`), so new terms reach every solver at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from ._arrays import readonly, set_frozen
from .errors import SolverError

__all__ = ["IQPProblem", "IQPSolution", "Status", "candidate_mask"]

_COMPILED_FROM = 8
"""Lists of at least this many assignments get their weights from the compiled kernel (the
same numbers, issue 13's sixth part); below it numpy is as fast and imports no numba."""

Status = Literal["optimal", "feasible", "heuristic"]
"""``optimal``: proven optimal. ``feasible``: stopped early (time limit) with its best
incumbent. ``heuristic``: a method that makes no claim of optimality (lap, game)."""


@dataclass(frozen=True, eq=False)
class IQPProblem:
    """One IQP instance.

    Parameters
    ----------
    linear : (n, m) array_like of float
        Cost of each assignment (beta * descriptor distance, plus gamma * area difference).
    dist_a : (n, n) array_like of float
        Symmetric distances among the n row elements.
    dist_b : (m, m) array_like of float
        Symmetric distances among the m column elements.
    alpha : float
        Weight of the quadratic (geometric consistency) term, >= 0.
    allowed : (n, m) array_like of bool, optional
        Pairs a solver may use (candidate pruning); all pairs when omitted. Every row must
        allow at least one column.
    orient_a : (r, n, n) array_like of float, optional
        Signed orientations among the row elements, one channel per reference point
        (antisymmetric in the last two axes); None for no orientation term.
    orient_b : (r, m, m) array_like of float, optional
        The same among the column elements, channel for channel.
    orient_weight : float
        Weight of the orientation term, >= 0 (0: the paper's IQP).

    Raises
    ------
    SolverError
        If shapes disagree, ``n > m``, a value is not finite, or a row allows no column.
    """

    linear: NDArray[np.float64]
    dist_a: NDArray[np.float64]
    dist_b: NDArray[np.float64]
    alpha: float
    allowed: NDArray[np.bool_] = None  # type: ignore[assignment]  # None: every pair (set in __post_init__)
    orient_a: NDArray[np.float64] | None = None
    orient_b: NDArray[np.float64] | None = None
    orient_weight: float = 0.0

    def __post_init__(self) -> None:
        c = np.asarray(self.linear, dtype=np.float64)
        a = np.asarray(self.dist_a, dtype=np.float64)
        b = np.asarray(self.dist_b, dtype=np.float64)
        if c.ndim != 2:
            raise SolverError(f"linear costs must be a (n, m) matrix, got shape {c.shape}")
        n, m = c.shape
        if n == 0:
            raise SolverError("an IQP needs at least one row element, got n = 0")
        if n > m:
            raise SolverError(f"an IQP needs n <= m (rows no more than columns), got n={n}, m={m}")
        if a.shape != (n, n) or b.shape != (m, m):
            raise SolverError(f"expected dist_a ({n}, {n}) and dist_b ({m}, {m}), got {a.shape} and {b.shape}")
        for label, arr in (("linear", c), ("dist_a", a), ("dist_b", b)):
            if not np.all(np.isfinite(arr)):
                raise SolverError(f"IQP {label} must be finite, got NaN or infinity")
        if not (np.isfinite(self.alpha) and self.alpha >= 0):
            raise SolverError(f"alpha must be a finite number >= 0, got {self.alpha!r}")
        if self.allowed is None:
            mask = np.ones((n, m), dtype=bool)
        else:
            mask = np.asarray(self.allowed, dtype=bool)
            if mask.shape != (n, m):
                raise SolverError(f"allowed must have shape ({n}, {m}), got {mask.shape}")
            if not mask.any(axis=1).all():
                raise SolverError("every row of an IQP must allow at least one column")
        set_frozen(self, "linear", readonly(c))
        set_frozen(self, "dist_a", readonly(a))
        set_frozen(self, "dist_b", readonly(b))
        set_frozen(self, "alpha", float(self.alpha))
        set_frozen(self, "allowed", readonly(mask))
        if (self.orient_a is None) != (self.orient_b is None):
            raise SolverError("orient_a and orient_b must be given together, got only one of them")
        if not (np.isfinite(self.orient_weight) and self.orient_weight >= 0):
            raise SolverError(f"orient_weight must be a finite number >= 0, got {self.orient_weight!r}")
        set_frozen(self, "orient_weight", float(self.orient_weight))
        if self.orient_a is not None:
            oa = np.asarray(self.orient_a, dtype=np.float64)
            ob = np.asarray(self.orient_b, dtype=np.float64)
            if oa.ndim != 3 or oa.shape[1:] != (n, n) or ob.shape != (oa.shape[0], m, m):
                raise SolverError(
                    f"expected orient_a (r, {n}, {n}) and orient_b (r, {m}, {m}) with the same r, "
                    f"got {oa.shape} and {ob.shape}"
                )
            if not (np.all(np.isfinite(oa)) and np.all(np.isfinite(ob))):
                raise SolverError("IQP orientation channels must be finite, got NaN or infinity")
            set_frozen(self, "orient_a", readonly(oa))
            set_frozen(self, "orient_b", readonly(ob))

    @property
    def shape(self) -> tuple[int, int]:
        """``(n, m)``."""
        n, m = self.linear.shape
        return int(n), int(m)

    @property
    def has_quadratic(self) -> bool:
        """True when some quadratic weight can be nonzero (more than one row and a positive
        ``alpha`` or orientation term)."""
        orient = self.orient_a is not None and self.orient_weight > 0 and self.orient_a.shape[0] > 0
        return self.shape[0] > 1 and (self.alpha > 0 or orient)

    def pair_weights(self, rows: ArrayLike, cols: ArrayLike) -> NDArray[np.float64]:
        """The quadratic weights among a list of assignments.

        Parameters
        ----------
        rows, cols : (p,) array_like of int
            Assignment ``k`` is (rows[k], cols[k]).

        Returns
        -------
        (p, p) float64
            ``w[k, l]`` of the module docstring for assignments k and l; 0 where they share a
            row or a column (they are never both chosen). Symmetric and nonnegative.
        """
        r = np.asarray(rows, dtype=np.int64).reshape(-1)
        c = np.asarray(cols, dtype=np.int64).reshape(-1)
        if r.size >= _COMPILED_FROM and (r.size == 0 or (r.min() >= 0 and r.max() < self.shape[0]
                                                         and c.min() >= 0 and c.max() < self.shape[1])):
            from . import qap_compiled  # numba only for the problems large enough to gain from it

            if qap_compiled.available():
                return qap_compiled.pair_weights(self.dist_a, self.dist_b, r, c, self.alpha, self.orient_a,
                                                 self.orient_b, self.orient_weight)
        w = self.alpha * np.abs(self.dist_a[np.ix_(r, r)] - self.dist_b[np.ix_(c, c)])
        if self.orient_a is not None and self.orient_weight > 0 and self.orient_a.shape[0] > 0:
            acc = np.zeros_like(w)
            for oa, ob in zip(self.orient_a, self.orient_b):  # type: ignore[arg-type]
                acc += np.abs(oa[np.ix_(r, r)] - ob[np.ix_(c, c)])
            w += self.orient_weight * acc / self.orient_a.shape[0]
        w[(r[:, None] == r[None, :]) | (c[:, None] == c[None, :])] = 0.0
        return w

    def pair_tensor(self) -> NDArray[np.float64]:
        """Every quadratic weight, ``q[i, j, i2, j2]`` of shape (n, m, n, m) (0 where
        ``i == i2`` or ``j == j2``): :meth:`pair_weights` over all n m assignments."""
        n, m = self.shape
        ii, jj = np.divmod(np.arange(n * m), m)
        return self.pair_weights(ii, jj).reshape(n, m, n, m)

    def pair_cost(self, i: int, j: int, i2: int, j2: int) -> float:
        """The quadratic weight of one ordered pair of assignments (i, j), (i2, j2)."""
        return float(self.pair_weights([i, i2], [j, j2])[0, 1])

    def objective(self, assignment: ArrayLike) -> float:
        """F(x) for ``assignment`` (column of each row; -1 for an unassigned row).

        Parameters
        ----------
        assignment : (n,) array_like of int

        Returns
        -------
        float
        """
        x = np.asarray(assignment, dtype=np.int64)
        rows = np.flatnonzero(x >= 0)
        cols = x[rows]
        lin = float(self.linear[rows, cols].sum())
        if rows.size < 2 or not self.has_quadratic:
            return lin
        return lin + float(self.pair_weights(rows, cols).sum())

    def is_feasible(self, assignment: ArrayLike) -> bool:
        """True if every row is assigned once to an allowed, distinct column."""
        x = np.asarray(assignment, dtype=np.int64)
        n, m = self.shape
        if x.shape != (n,) or np.any(x < 0) or np.any(x >= m):
            return False
        if np.unique(x).size != n:
            return False
        return bool(self.allowed[np.arange(n), x].all())


@dataclass(frozen=True, eq=False)
class IQPSolution:
    """A solver's answer to an :class:`IQPProblem`.

    Attributes
    ----------
    assignment : (n,) int64
        Column matched to each row.
    objective : float
        F(x) of the assignment, as :meth:`IQPProblem.objective` computes it.
    status : {"optimal", "feasible", "heuristic"}
        See :data:`Status`.
    solver : str
        Registry name of the solver.
    seconds : float
        Wall time of the solve.
    message : str
        Free text from the back-end (e.g. "time limit reached after 10 s").
    """

    assignment: NDArray[np.int64]
    objective: float
    status: Status
    solver: str
    seconds: float = 0.0
    message: str = ""

    def __post_init__(self) -> None:
        if self.status not in ("optimal", "feasible", "heuristic"):
            raise SolverError(f"status must be optimal, feasible or heuristic, got {self.status!r}")
        set_frozen(self, "assignment", readonly(self.assignment, np.int64))


def candidate_mask(linear: ArrayLike, n_candidates: int | None,
                   allowed: ArrayLike | None = None) -> NDArray[np.bool_]:
    """Prune each row of an assignment problem to its ``n_candidates`` cheapest columns.

    The columns of the optimal *linear* assignment (Hungarian method on ``linear``, over the
    allowed pairs) are always kept as well, so the pruned problem stays feasible whenever the
    unpruned one is (a row-wise top-k alone can leave two rows with the same single candidate).
    The one pruning rule of hiercorr: the matchers use it to build leaf IQPs, the ``game``
    solver to choose its strategies.

    Parameters
    ----------
    linear : (n, m) array_like of float
        Linear costs, ``n <= m``.
    n_candidates : int or None
        Columns kept per row; None, 0 or ``>= m`` keeps every allowed column.
    allowed : (n, m) array_like of bool, optional
        Pairs that may be kept at all (default: every pair).

    Returns
    -------
    (n, m) bool
        The kept pairs, a subset of ``allowed``.

    Raises
    ------
    SolverError
        If no assignment of every row to a distinct allowed column exists.
    """
    c = np.asarray(linear, dtype=np.float64)
    n, m = c.shape
    ok = np.ones((n, m), dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    if not n_candidates or n_candidates >= m:
        return ok.copy()
    k = max(int(n_candidates), 1)
    finite = c[ok]
    big = (float(np.abs(finite).max()) + 1.0) * (n + 1) if finite.size else 1.0
    costs = np.where(ok, c, big)
    best = np.argpartition(costs, k - 1, axis=1)[:, :k]
    mask = np.zeros((n, m), dtype=bool)
    np.put_along_axis(mask, best, True, axis=1)
    rows, cols = linear_sum_assignment(costs)
    if not ok[rows, cols].all():
        raise SolverError(f"no assignment of all {n} rows to distinct allowed columns exists "
                          f"({int(ok.sum())} allowed pairs of {ok.size})")
    mask[rows, cols] = True
    return mask & ok
