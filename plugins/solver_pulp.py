"""The default IQP solver: a combinatorial presolve (:mod:`hiercorr.qap`), then the IQP
linearised to an integer linear program and solved through PuLP for what the presolve leaves.

Two linearisations of ``F(x) = c.x + sum_{p, p'} q[p, p'] x_p x_p'`` (ordered pairs ``p, p'``
of allowed assignments, ``q >= 0``, see :meth:`hiercorr.iqp.IQPProblem.pair_weights`), built
over the pairs of a :class:`hiercorr.qap.PairSpace` (only those that can still be optimal):

``glover`` (compact, Glover 1975)
    One continuous ``z_p >= 0`` per assignment standing for ``x_p s_p(x) - L_p x_p`` with
    ``s_p(x) = sum_p' q[p, p'] x_p'``. ``L_p`` and ``U_p`` are the least and the largest value
    ``s_p`` can take when ``x_p = 1``; with every other row assigned once they are bounded by
    the sum over the other rows of each row's cheapest (dearest) compatible partner. Rows:
    ``z_p >= s_p(x) - U_p + (U_p - L_p) x_p``; objective ``sum (c_p + L_p) x_p + sum z_p``.
    Pairs with ``L_p = inf`` (some other row has no compatible column) are left out.
``rlt1``
    One ``y`` per unordered pair of compatible assignments, with the first-level RLT rows:
    the assignment constraints multiplied by ``x_p`` (``sum_j' y[p, (i', j')] = x_p`` for each
    other row ``i'``; ``sum_i' y[p, (i', j')] <= x_p`` for each other column ``j'``, ``=`` when
    n == m). Tighter LP relaxation, n^2 m^2 / 2 variables.

Back-ends: HiGHS in-process (highspy) or CBC (subprocess). Both get the presolve's incumbent
as a warm start (PuLP 3.3's HiGHS interface ignores warm starts, so :class:`_WarmHiGHS` passes
it to ``Highs.setSolution``). Their output (and the HiGHS banner) appears only when this
module's logger is at DEBUG (``hiercorr -v``).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pulp
from numpy.typing import NDArray

from hiercorr.errors import SolverError
from hiercorr.hookspecs import hookimpl
from hiercorr.iqp import IQPProblem, IQPSolution
from hiercorr.params import check_bool, check_choice, check_float, check_int
from hiercorr.qap import (
    ENUMERATION_LIMIT,
    PairSpace,
    branch_and_bound,
    enumerate_optimum,
    linear_assignment,
    local_search,
    pair_lower_bounds,
    pair_space,
    restrict,
)

__all__ = ["PulpSolver", "glover_bounds", "build_glover", "build_rlt1", "highs_available"]

log = logging.getLogger(__name__)


def highs_available() -> bool:
    """True if PuLP can run HiGHS in-process (highspy importable)."""
    return bool(pulp.HiGHS().available())


@contextmanager
def _quiet_stdout(quiet: bool) -> Iterator[None]:
    """Send the process's standard output (file descriptor 1) to the null device, if ``quiet``.

    highspy prints its banner ("Running HiGHS ... Copyright") from C++ when the first
    ``Highs`` object of a process is made, before any option can switch output off.
    """
    if not quiet:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class _WarmHiGHS(pulp.HiGHS):
    """pulp.HiGHS that hands a start (variable name -> value) to ``Highs.setSolution`` and
    keeps the HiGHS banner off standard output unless ``msg``."""

    def __init__(self, start: dict[str, float] | None = None, node_limit: int = 0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.start = start or {}
        self.node_limit = node_limit
        self.node_limited = False

    def createAndConfigureSolver(self, lp: pulp.LpProblem) -> None:  # noqa: N802 (PuLP's name)
        with _quiet_stdout(not self.msg):
            super().createAndConfigureSolver(lp)

    def buildSolverModel(self, lp: pulp.LpProblem) -> None:  # noqa: N802 (PuLP's name)
        super().buildSolverModel(lp)
        lp.solverModel.setOptionValue("threads", 1)  # one thread: the search is reproducible
        if self.node_limit:
            lp.solverModel.setOptionValue("mip_max_nodes", int(self.node_limit))

        if not self.start:
            return
        pairs = [(v.index, self.start[v.name]) for v in lp.variables() if v.name in self.start]
        idx = np.array([p[0] for p in pairs], dtype=np.int32)
        val = np.array([p[1] for p in pairs], dtype=np.float64)
        lp.solverModel.setSolution(len(pairs), idx, val)

    def findSolutionValues(self, lp: pulp.LpProblem) -> tuple[int, int]:  # noqa: N802 (PuLP's name)
        import highspy

        model = lp.solverModel
        if model.getModelStatus() != highspy.HighsModelStatus.kSolutionLimit:
            return super().findSolutionValues(lp)
        # stopped at mip_max_nodes (PuLP 3.3 has no mapping for it): read the incumbent as
        # PuLP reads a time-limited stop
        self.node_limited = True
        if model.getInfo().primal_solution_status != 2:  # 2: a feasible solution exists
            return pulp.LpStatusNotSolved, pulp.LpSolutionNoSolutionFound
        values = list(model.getSolution().col_value)
        for var in lp.variables():
            var.varValue = values[var.index]
        return pulp.LpStatusOptimal, pulp.LpSolutionIntegerFeasible


def glover_bounds(space: PairSpace) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least and largest ``s_p(x) = sum_p' w[p, p'] x_p'`` over completions with ``x_p = 1``.

    Each other row takes exactly one of its pairs in a column other than ``p``'s; column
    distinctness among the other rows is relaxed, so these are valid (not always tight) bounds.

    Parameters
    ----------
    space : PairSpace

    Returns
    -------
    lower, upper : (P,) float64
        ``lower`` is +inf where some other row has no pair outside ``p``'s column.
    """
    if space.size == 0:
        return np.zeros(0), np.zeros(0)
    clash = (space.cols[:, None] == space.cols[None, :]) & (space.rows[:, None] != space.rows[None, :])
    seg = space.starts[:-1]
    lo = np.minimum.reduceat(np.where(clash, np.inf, space.w), seg, axis=1)  # (P, n); 0 in own row
    hi = np.maximum.reduceat(np.where(clash, -np.inf, space.w), seg, axis=1)
    own = np.arange(space.size), space.rows
    lo[own], hi[own] = 0.0, 0.0
    return lo.sum(axis=1), hi.sum(axis=1)


def _assignment_rows(prob: pulp.LpProblem, x: dict[tuple[int, int], pulp.LpVariable], n: int, m: int) -> None:
    for i in range(n):
        terms = [(v, 1.0) for (a, _), v in x.items() if a == i]
        prob += pulp.LpConstraint(pulp.LpAffineExpression(terms), pulp.LpConstraintEQ, f"row_{i}", 1.0)
    sense = pulp.LpConstraintEQ if n == m else pulp.LpConstraintLE
    for j in range(m):
        terms = [(v, 1.0) for (_, b), v in x.items() if b == j]
        if terms:
            prob += pulp.LpConstraint(pulp.LpAffineExpression(terms), sense, f"col_{j}", 1.0)


def build_glover(space: PairSpace) -> tuple[pulp.LpProblem, dict[tuple[int, int], pulp.LpVariable]]:
    """The compact (Glover) ILP of the IQP over the pairs of ``space``.

    Parameters
    ----------
    space : PairSpace
        The pairs the model may use (e.g. after dropping those that cannot be optimal).

    Returns
    -------
    problem : pulp.LpProblem
    x : dict (i, j) -> binary variable
        Only for pairs that can be part of a feasible assignment.
    """
    lower, upper = glover_bounds(space)
    usable = np.flatnonzero(np.isfinite(lower))
    pairs = {int(k): (int(space.rows[k]), int(space.cols[k])) for k in usable}
    prob = pulp.LpProblem("iqp_glover", pulp.LpMinimize)
    x = {p: pulp.LpVariable(f"x_{p[0]}_{p[1]}", cat=pulp.LpBinary) for p in pairs.values()}
    obj: list[tuple[pulp.LpVariable, float]] = [(x[pairs[k]], float(space.lin[k] + lower[k])) for k in usable]  # type: ignore[index]  # numpy/matplotlib stubs are stricter than the code needs
    for k in usable:
        i, j = pairs[k]  # type: ignore[index]  # numpy/matplotlib stubs are stricter than the code needs
        if upper[k] - lower[k] <= 0.0:
            continue  # s_p(x) = L_p whenever x_p = 1: z_p = 0
        row = space.w[k]
        terms = [(x[pairs[r]], -float(row[r])) for r in usable if row[r] > 0.0]  # type: ignore[index]  # numpy/matplotlib stubs are stricter than the code needs
        z = pulp.LpVariable(f"z_{i}_{j}", lowBound=0.0)
        obj.append((z, 1.0))
        terms.append((z, 1.0))
        terms.append((x[pairs[k]], -float(upper[k] - lower[k])))  # type: ignore[index]  # numpy/matplotlib stubs are stricter than the code needs
        prob += pulp.LpConstraint(pulp.LpAffineExpression(terms), pulp.LpConstraintGE, f"glover_{i}_{j}",
                                  -float(upper[k]))
    prob += pulp.LpAffineExpression(obj)
    _assignment_rows(prob, x, space.n, space.m)
    return prob, x


def build_rlt1(space: PairSpace) -> tuple[pulp.LpProblem, dict[tuple[int, int], pulp.LpVariable]]:
    """The pair-variable ILP of the IQP with first-level RLT rows, over the pairs of ``space``.

    Parameters
    ----------
    space : PairSpace

    Returns
    -------
    problem : pulp.LpProblem
    x : dict (i, j) -> binary variable
    """
    n, m = space.n, space.m
    pairs = [(int(i), int(j)) for i, j in zip(space.rows, space.cols)]
    prob = pulp.LpProblem("iqp_rlt1", pulp.LpMinimize)
    x = {p: pulp.LpVariable(f"x_{p[0]}_{p[1]}", cat=pulp.LpBinary) for p in pairs}
    obj: list[tuple[pulp.LpVariable, float]] = [(x[p], float(c)) for p, c in zip(pairs, space.lin)]
    # y for unordered compatible pairs; by_row[p][i2] / by_col[p][j2]: y's touching p
    by_row: dict[tuple[int, int], dict[int, list[pulp.LpVariable]]] = {p: {} for p in pairs}
    by_col: dict[tuple[int, int], dict[int, list[pulp.LpVariable]]] = {p: {} for p in pairs}
    for a, p in enumerate(pairs):
        for b in range(a + 1, len(pairs)):
            r = pairs[b]
            if r[0] == p[0] or r[1] == p[1]:
                continue
            y = pulp.LpVariable(f"y_{p[0]}_{p[1]}_{r[0]}_{r[1]}", lowBound=0.0, upBound=1.0)
            weight = 2.0 * float(space.w[a, b])
            if weight > 0.0:
                obj.append((y, weight))
            by_row[p].setdefault(r[0], []).append(y)
            by_row[r].setdefault(p[0], []).append(y)
            by_col[p].setdefault(r[1], []).append(y)
            by_col[r].setdefault(p[1], []).append(y)
    col_sense = pulp.LpConstraintEQ if n == m else pulp.LpConstraintLE
    for p in pairs:
        i, j = p
        for i2 in range(n):
            if i2 == i:
                continue
            terms = [(y, 1.0) for y in by_row[p].get(i2, [])] + [(x[p], -1.0)]
            prob += pulp.LpConstraint(pulp.LpAffineExpression(terms), pulp.LpConstraintEQ,
                                      f"rlt_r_{i}_{j}_{i2}", 0.0)
        for j2, ys in by_col[p].items():
            terms = [(y, 1.0) for y in ys] + [(x[p], -1.0)]
            prob += pulp.LpConstraint(pulp.LpAffineExpression(terms), col_sense, f"rlt_c_{i}_{j}_{j2}", 0.0)
    prob += pulp.LpAffineExpression(obj)
    _assignment_rows(prob, x, n, m)
    return prob, x


_BUILDERS = {"glover": build_glover, "rlt1": build_rlt1}


@dataclass(frozen=True, kw_only=True)
class PulpSolver:
    """The IQP to proven optimality: our presolve, then a PuLP ILP for the rest (the default).

    Paths, in order (the message of the solution names the one that closed the problem):
    ``trivial`` (no quadratic term: the linear assignment; or few enough assignments to
    enumerate), ``presolve`` (a local search from the linear assignment gives the incumbent,
    then branch and bound on a Hahn-Grant reformulation, compiled (``presolve_bound``),
    :func:`hiercorr.qap.branch_and_bound`, proves it or improves it within ``presolve_nodes``
    nodes), ``ilp`` (the linearised IQP over only the pairs whose bound is below the incumbent,
    warm-started from it). ``time_limit`` stops any path (status "feasible").

    Parameters
    ----------
    linearization : {"glover", "rlt1"}
        "glover": compact form, one continuous variable per assignment with big-M bounds
        tightened by the assignment structure. "rlt1": one variable per pair of assignments
        with first-level RLT constraints (tighter relaxation, far larger model).
    backend : {"auto", "highs", "cbc"}
        "highs": HiGHS in-process through highspy; "cbc": the CBC binary bundled with PuLP;
        "auto": HiGHS when highspy is importable, CBC otherwise.
    time_limit : float
        Seconds for the whole solve, a safety net (presolve search and back-end; building the
        model is not counted); at the limit the best incumbent is returned with status
        "feasible".
    mip_gap : float
        Relative optimality gap at which the back-end stops and reports optimal.
    node_limit : int
        Branch-and-bound nodes the back-end may explore (0: no limit). Unlike the time limit it
        stops the search at the same point on a fast or a loaded machine, so results are
        reproducible; at the limit the best incumbent is returned with status "feasible".
    enumerate_below : int
        Presolve: a problem with at most this many feasible assignments (m! / (m - n)!) is
        solved exactly by evaluating them all in-process instead of building an ILP (most
        internal-node IQPs, 2-6 children, are that small); 0 sends everything on.
    presolve_nodes : int
        Nodes the presolve branch and bound may explore before the problem goes to the ILP
        (0: no presolve search, only the local-search warm start). A node budget, not a time,
        so the path taken is the same on a fast or a loaded machine.
    presolve_bound : {"hahn_grant", "gl"}
        The presolve's bound: "hahn_grant" (inner linear assignments that see the column
        constraints, their column slacks taken back at each node; compiled with numba, "gl"
        without it) or "gl" (per-row minima, the bound before issue 13's fourth part). Same
        optimum; on the TOSCA leaf IQPs "hahn_grant" proves every one within the node budget,
        "gl" leaves five open (docs/benchmarks.md, "Issue 13, fourth part").
    ilp_after_presolve : bool
        Hand a problem the presolve did not close within ``presolve_nodes`` to the ILP (whose
        stop is the time limit, so its answer can depend on the machine's load). False returns
        the presolve's incumbent at once, status "feasible": the answer is then the same on any
        machine. On TOSCA the ILP closed none of the leaves the presolve left open (issue 13).
    """

    name: ClassVar[str] = "pulp"
    linearization: str = "glover"
    backend: str = "auto"
    time_limit: float = 30.0
    mip_gap: float = 1e-6
    node_limit: int = 0
    enumerate_below: int = 720
    presolve_nodes: int = 50_000
    presolve_bound: str = "hahn_grant"
    ilp_after_presolve: bool = False

    def __post_init__(self) -> None:
        check_int(self.name, "enumerate_below", self.enumerate_below, low=0, high=ENUMERATION_LIMIT)
        check_int(self.name, "node_limit", self.node_limit, low=0)
        check_int(self.name, "presolve_nodes", self.presolve_nodes, low=0)
        check_bool(self.name, "ilp_after_presolve", self.ilp_after_presolve)
        check_choice(self.name, "linearization", self.linearization, tuple(_BUILDERS))
        check_choice(self.name, "backend", self.backend, ("auto", "highs", "cbc"))
        check_choice(self.name, "presolve_bound", self.presolve_bound, ("hahn_grant", "gl"))
        check_float(self.name, "time_limit", self.time_limit, low=0.0, closed="neither")
        check_float(self.name, "mip_gap", self.mip_gap, low=0.0, high=1.0, closed="left")

    def _make_backend(self, start: dict[str, float], time_limit: float) -> tuple[Any, str]:
        use_highs = self.backend == "highs" or (self.backend == "auto" and highs_available())
        if use_highs:
            if not highs_available():
                raise SolverError("backend='highs' needs highspy: pip install highspy (or use backend='cbc')")
            return _WarmHiGHS(start=start, node_limit=self.node_limit,
                              msg=log.isEnabledFor(logging.DEBUG), timeLimit=time_limit,
                              gapRel=self.mip_gap, gapAbs=1e-9), "highs"
        solver = pulp.PULP_CBC_CMD(msg=log.isEnabledFor(logging.DEBUG), timeLimit=time_limit,
                                   gapRel=self.mip_gap, gapAbs=1e-9, warmStart=True, threads=1,
                                   maxNodes=self.node_limit or None)
        if not solver.available():
            raise SolverError("backend='cbc' needs the CBC binary that ships with PuLP; reinstall pulp")
        return solver, "cbc"

    def _done(self, problem: IQPProblem, x: NDArray[np.int64], status: str, path: str, message: str,
              start: float, value: float | None = None) -> IQPSolution:
        """The answer ``x``; ``value``: its objective when the path already computed it (the
        branch and bound's, over the same weights), else :meth:`IQPProblem.objective`."""
        n, m = problem.shape
        log.debug("IQP %dx%d closed by %s (%s): %s", n, m, path, status, message)
        objective = problem.objective(x) if value is None else float(value)
        return IQPSolution(assignment=x, objective=objective, status=status,  # type: ignore[arg-type]
                           solver=self.name, seconds=time.perf_counter() - start, message=f"{path}: {message}")

    def solve(self, problem: IQPProblem) -> IQPSolution:
        """Solve ``problem`` to proven optimality, or return the incumbent at the time limit.

        Raises
        ------
        SolverError
            If the problem is infeasible or the back-end fails.
        """
        start = time.perf_counter()
        deadline = start + self.time_limit
        n, m = problem.shape
        allowed = problem.allowed
        warm = linear_assignment(problem.linear, allowed)  # raises if infeasible
        if not problem.has_quadratic:
            return self._done(problem, warm, "optimal", "trivial", "no quadratic term: linear assignment is exact",
                              start)
        if math.perm(m, n) <= self.enumerate_below:
            best, best_value = enumerate_optimum(problem.linear, problem.pair_tensor(), allowed)
            return self._done(problem, best, "optimal", "trivial",
                              f"all {math.perm(m, n)} assignments evaluated", start, best_value)
        space = pair_space(problem)
        sel, value = local_search(space, space.index(warm))
        nodes = 0
        if self.presolve_nodes:
            res = branch_and_bound(space, sel, node_limit=self.presolve_nodes, deadline=deadline,
                                   bound=self.presolve_bound)
            sel, value, nodes = res.sel, res.value, res.nodes
            if res.proven:
                return self._done(problem, space.cols[sel], "optimal", "presolve",
                                  f"branch and bound proved the optimum in {res.nodes} nodes "
                                  f"({space.size} pairs)", start, res.value)
            if res.stopped_by == "time":
                return self._done(problem, space.cols[sel], "feasible", "presolve",
                                  f"time limit of {self.time_limit:g} s reached in the presolve branch and "
                                  f"bound after {res.nodes} nodes; best incumbent, optimality not proven", start,
                                  res.value)
            if not self.ilp_after_presolve:
                return self._done(problem, space.cols[sel], "feasible", "presolve",
                                  f"node budget of {self.presolve_nodes} reached in the presolve branch and "
                                  f"bound; best incumbent (the same on any machine), optimality not proven",
                                  start, res.value)
        return self._solve_ilp(problem, space, sel, value, nodes, start, deadline)

    def _solve_ilp(self, problem: IQPProblem, space: PairSpace, sel: NDArray[np.int64], value: float,
                   nodes: int, start: float, deadline: float) -> IQPSolution:
        """The ILP over the pairs that can still improve on the incumbent ``sel``."""
        n, m = problem.shape
        incumbent = space.cols[sel]
        bounds = pair_lower_bounds(space)
        keep = bounds <= value + 1e-9 * max(1.0, abs(value))
        keep[sel] = True
        sub = restrict(space, keep)
        prob, x = _BUILDERS[self.linearization](sub)
        start_values = {v.name: float(incumbent[i] == j) for (i, j), v in x.items()}
        for v in x.values():
            v.setInitialValue(start_values[v.name])
        remaining = max(deadline - time.perf_counter(), 1e-3)
        backend, used = self._make_backend(start_values, remaining)
        built = time.perf_counter()
        try:
            prob.solve(backend)
        except pulp.PulpSolverError as exc:
            raise SolverError(f"the {used} back-end failed on a {n}x{m} IQP: {exc}") from exc
        solve_s = time.perf_counter() - built
        sol = prob.sol_status
        label = (f"{used}/{self.linearization}, {len(prob.variables())} variables, {len(prob.constraints)} rows, "
                 f"{sub.size} of {space.size} pairs kept after {nodes} presolve nodes")
        if sol in (pulp.LpSolutionInfeasible, pulp.LpSolutionUnbounded):
            raise SolverError(f"the {used} back-end reports the {n}x{m} IQP {pulp.LpStatus[prob.status]} "
                              f"(solution status {sol}), expected a feasible assignment problem")
        assignment = None
        if sol in (pulp.LpSolutionOptimal, pulp.LpSolutionIntegerFeasible):
            assignment = _read_assignment(x, n)
            if assignment is not None and not problem.is_feasible(assignment):
                log.warning("%s returned an infeasible assignment %s; using the warm start", used, assignment)
                assignment = None
        if assignment is not None and problem.objective(assignment) > value:
            assignment = None  # the back-end's answer is no better than the presolve's incumbent
            if sol == pulp.LpSolutionOptimal:
                return self._done(problem, incumbent, "optimal", "ilp", f"proven optimal ({label}, {solve_s:.3g} s "
                                  "in the back-end; the presolve incumbent)", start)
        if assignment is None:
            return self._done(problem, incumbent, "feasible", "ilp",
                              f"time limit of {self.time_limit:g} s reached with no better solution from "
                              f"{used} (solution status {sol}); returning the presolve incumbent ({label})", start)
        if sol == pulp.LpSolutionOptimal:
            return self._done(problem, assignment, "optimal", "ilp",
                              f"proven optimal ({label}, {solve_s:.3g} s in the back-end)", start)
        if getattr(backend, "node_limited", False):
            return self._done(problem, assignment, "feasible", "ilp",
                              f"node limit of {self.node_limit} reached; best incumbent, optimality not "
                              f"proven ({label})", start)
        return self._done(problem, assignment, "feasible", "ilp",
                          f"time limit of {self.time_limit:g} s reached; best incumbent, optimality not "
                          f"proven ({label})", start)


def _read_assignment(x: dict[tuple[int, int], pulp.LpVariable], n: int) -> NDArray[np.int64] | None:
    """Column of each row from the binary values, or None if some row has none."""
    out = np.full(n, -1, dtype=np.int64)
    for (i, j), v in x.items():
        if v.varValue is not None and v.varValue > 0.5:
            out[i] = j
    return None if np.any(out < 0) else out


@hookimpl
def hiercorr_register_iqp_solvers(register) -> None:
    """Register the PuLP solver."""
    register(PulpSolver)
