"""Game-theoretic matching (Rodola, Bronstein, Albarelli, Bergamasco, Torsello 2012).

The strategies of a symmetric game are the candidate assignments ``p = (i, j)``. Two
strategies that share a row or a column earn nothing together; otherwise their payoff is
their geodesic consistency, ``exp(-lam |dist_a[i, i2] - dist_b[j, j2]| / d)`` with ``d`` the
median distance among the rows, times the descriptor similarity of both,
``exp(-linear / median(linear))`` raised to ``descriptor_weight``. Replicator dynamics from
the barycentre converge to an evolutionarily stable strategy whose support is a set of
mutually consistent assignments; the support is read greedily into a one-to-one matching.
``n_games`` games are played in turn, each on the rows and columns the previous ones left
free, and rows still unmatched are completed by a linear assignment (keeping every game
pair that a feasible completion allows), so the answer is always a feasible assignment.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from hiercorr.hookspecs import hookimpl
from hiercorr.iqp import IQPProblem, IQPSolution, candidate_mask
from hiercorr.params import check_float, check_int
from hiercorr.qap import replicator_dynamics  # the game dynamics, shared with hiercorr.partial

from .solver_simple import linear_assignment

__all__ = ["GameSolver", "candidate_strategies", "payoff_matrix", "replicator_dynamics", "play_games",
           "complete_assignment"]

log = logging.getLogger(__name__)


def candidate_strategies(linear: NDArray[np.float64], allowed: NDArray[np.bool_],
                         n_candidates: int) -> NDArray[np.bool_]:
    """Allowed pairs, pruned to the ``n_candidates`` cheapest per row (0: no pruning), plus the
    linear assignment's pairs so that every row keeps a distinct candidate
    (:func:`hiercorr.iqp.candidate_mask`)."""
    return candidate_mask(linear, n_candidates, allowed)


def payoff_matrix(rows: NDArray[np.int64], cols: NDArray[np.int64], linear: NDArray[np.float64],
                  dist_a: NDArray[np.float64], dist_b: NDArray[np.float64], *, lam: float,
                  descriptor_weight: float) -> NDArray[np.float64]:
    """Payoffs between strategies ``(rows[k], cols[k])``.

    Parameters
    ----------
    rows, cols : (K,) int64
        The strategies.
    linear : (n, m) float64
    dist_a : (n, n) float64
    dist_b : (m, m) float64
    lam : float
        Consistency sharpness, per median row distance.
    descriptor_weight : float
        Exponent of the descriptor similarity (0 ignores descriptors).

    Returns
    -------
    (K, K) float64
        Symmetric, nonnegative, 0 between strategies sharing a row or a column.
    """
    n = dist_a.shape[0]
    off = dist_a[~np.eye(n, dtype=bool)]
    scale = float(np.median(off)) if off.size and np.median(off) > 0 else 1.0
    distortion = np.abs(dist_a[np.ix_(rows, rows)] - dist_b[np.ix_(cols, cols)])
    pay = np.exp(-lam * distortion / scale)
    cost = linear[rows, cols]
    med = float(np.median(np.abs(cost)))
    sim = np.exp(-descriptor_weight * (cost - cost.min()) / med) if med > 0 else np.ones_like(cost)
    pay *= sim[:, None] * sim[None, :]
    pay[(rows[:, None] == rows[None, :]) | (cols[:, None] == cols[None, :])] = 0.0
    return pay


def _support_matching(x: NDArray[np.float64], rows: NDArray[np.int64], cols: NDArray[np.int64],
                      threshold: float) -> list[tuple[int, int]]:
    """Strategies of the support, strongest first, skipping those that conflict."""
    chosen: list[tuple[int, int]] = []
    used_r: set[int] = set()
    used_c: set[int] = set()
    cut = threshold * float(x.max()) if x.size else 0.0
    for k in np.argsort(-x, kind="stable"):
        if x[k] <= cut:
            break
        r, c = int(rows[k]), int(cols[k])
        if r not in used_r and c not in used_c:
            chosen.append((r, c))
            used_r.add(r)
            used_c.add(c)
    return chosen


def play_games(linear: NDArray[np.float64], dist_a: NDArray[np.float64], dist_b: NDArray[np.float64],
               candidates: NDArray[np.bool_], *, n_games: int, lam: float, descriptor_weight: float,
               max_iter: int = 1000) -> list[tuple[int, int]]:
    """Play up to ``n_games`` games, each on the rows and columns still free.

    Returns
    -------
    list of (row, column)
        Mutually non-conflicting pairs, in the order found.
    """
    n, m = linear.shape
    free_r = np.ones(n, dtype=bool)
    free_c = np.ones(m, dtype=bool)
    matched: list[tuple[int, int]] = []
    for _ in range(n_games):
        mask = candidates & free_r[:, None] & free_c[None, :]
        rows, cols = np.nonzero(mask)
        if rows.size == 0:
            break
        if rows.size == 1:
            pairs = [(int(rows[0]), int(cols[0]))]
        else:
            pay = payoff_matrix(rows, cols, linear, dist_a, dist_b, lam=lam,
                                descriptor_weight=descriptor_weight)
            x = replicator_dynamics(pay, max_iter=max_iter)
            pairs = _support_matching(x, rows, cols, threshold=1e-3)
        if not pairs:
            break
        for r, c in pairs:
            free_r[r] = False
            free_c[c] = False
        matched.extend(pairs)
    return matched


def complete_assignment(linear: NDArray[np.float64], allowed: NDArray[np.bool_],
                        pairs: list[tuple[int, int]]) -> NDArray[np.int64]:
    """A feasible assignment keeping as many of ``pairs`` as possible, then cheapest linear.

    Parameters
    ----------
    linear : (n, m) float64
    allowed : (n, m) bool
    pairs : list of (row, column)

    Returns
    -------
    (n,) int64

    Raises
    ------
    SolverError
        If the problem has no feasible assignment at all.
    """
    finite = linear[allowed]
    spread = float(finite.max() - finite.min()) if finite.size else 0.0
    bonus = linear.shape[0] * spread + 1.0  # keeping one more game pair beats any linear saving
    costs = linear.astype(np.float64, copy=True)
    if pairs:
        r, c = np.array(pairs, dtype=np.int64).T
        costs[r, c] -= bonus
    return linear_assignment(costs, allowed)


@dataclass(frozen=True, kw_only=True)
class GameSolver:
    """Game-theoretic matching by replicator dynamics (Rodola et al. 2012); status "heuristic".

    Parameters
    ----------
    lam : float
        Sharpness of the geodesic consistency payoff exp(-lam |d_a - d_b| / median d_a).
    descriptor_weight : float
        Exponent of the descriptor similarity exp(-linear / median linear) in the payoff;
        0 plays on geometry alone. Defaults (lam=2, descriptor_weight=0.1) were chosen on
        synthetic near-isometric problems (random planar points, 2-5% noise, 6x8 to 12x15):
        fraction of true pairs recovered 0.98 / 0.82 at noise 0.02 / 0.05, against 0.45 at
        noise 0.02 for lam=5, descriptor_weight=1; larger descriptor weights hurt there.
    n_candidates : int
        Strategies per row: the n_candidates allowed pairs of least linear cost (0: all).
    n_games : int
        Games played in turn on the rows and columns the previous games left free.
    max_iter : int
        Replicator iterations per game.
    """

    name: ClassVar[str] = "game"
    lam: float = 2.0
    descriptor_weight: float = 0.1
    n_candidates: int = 0
    n_games: int = 25
    max_iter: int = 1000

    def __post_init__(self) -> None:
        check_float(self.name, "lam", self.lam, low=0.0)
        check_float(self.name, "descriptor_weight", self.descriptor_weight, low=0.0)
        check_int(self.name, "n_candidates", self.n_candidates, low=0)
        check_int(self.name, "n_games", self.n_games, low=1)
        check_int(self.name, "max_iter", self.max_iter, low=1)

    def solve(self, problem: IQPProblem) -> IQPSolution:
        """Return the games' matching, completed to a feasible assignment."""
        start = time.perf_counter()
        linear = problem.linear
        linear_assignment(linear, problem.allowed)  # fail early and clearly if infeasible
        cand = candidate_strategies(linear, problem.allowed, self.n_candidates)
        pairs = play_games(linear, problem.dist_a, problem.dist_b, cand, n_games=self.n_games,
                           lam=self.lam, descriptor_weight=self.descriptor_weight, max_iter=self.max_iter)
        x = complete_assignment(linear, problem.allowed, pairs)
        kept = sum(int(x[r] == c) for r, c in pairs)
        return IQPSolution(assignment=x, objective=problem.objective(x), status="heuristic",
                           solver=self.name, seconds=time.perf_counter() - start,
                           message=f"{kept} of {problem.shape[0]} rows matched by the games, "
                                   "the rest by linear assignment")


@hookimpl
def hiercorr_register_iqp_solvers(register: Callable[[type], None]) -> None:
    """Register the game-theoretic solver."""
    register(GameSolver)
