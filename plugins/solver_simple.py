"""Two simple IQP solvers.

``exact``
    Proven optimum of the IQP of Eq. 10/13: vectorised enumeration when the problem is tiny,
    depth-first branch-and-bound with Gilmore-Lawler bounds otherwise (:mod:`hiercorr.qap`).
``lap``
    The linear terms only, solved by :func:`scipy.optimize.linear_sum_assignment` (an
    ablation: what matching gives without the geometric consistency term).

The numerics live in the core module :mod:`hiercorr.qap`, shared by every solver; the names
:func:`linear_assignment`, :func:`enumerate_optimum`, :func:`pair_cost_tensor` and
``ENUMERATION_LIMIT`` are re-exported here for plugins that import them from this module.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import ClassVar

from hiercorr.errors import SolverError
from hiercorr.hookspecs import hookimpl
from hiercorr.iqp import IQPProblem, IQPSolution
from hiercorr.params import check_float, check_int
from hiercorr.qap import (
    ENUMERATION_LIMIT,
    branch_and_bound,
    enumerate_optimum,
    linear_assignment,
    local_search,
    pair_cost_tensor,
    pair_space,
)

__all__ = [
    "ENUMERATION_LIMIT",
    "ExactSolver",
    "LinearAssignmentSolver",
    "pair_cost_tensor",
    "linear_assignment",
    "enumerate_optimum",
]

log = logging.getLogger(__name__)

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
            if math.perm(m, n) <= ENUMERATION_LIMIT:
                x, _ = enumerate_optimum(problem.linear, problem.pair_tensor(), allowed)
                message = f"enumerated {math.perm(m, n)} assignments"
            else:
                space = pair_space(problem)
                sel, _ = local_search(space, space.index(linear_assignment(problem.linear, allowed)))
                res = branch_and_bound(space, sel, deadline=start + self.time_limit)
                x, proven = space.cols[res.sel], res.proven
                message = f"branch-and-bound, {res.nodes} nodes"
                if not proven:
                    message = f"time limit of {self.time_limit:g} s reached; best incumbent after {res.nodes} nodes"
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
def hiercorr_register_iqp_solvers(register) -> None:
    """Register the exact and lap solvers."""
    register(ExactSolver)
    register(LinearAssignmentSolver)
