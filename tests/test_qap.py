"""The combinatorial core of the IQP solvers (hiercorr.qap) and the paths of the pulp solver,
each checked against brute force on random and near-isometric problems, with and without
orientation channels, pruned and not."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest

from hiercorr.conformance import brute_force_optimum, random_iqp
from hiercorr.errors import SolverError
from hiercorr.iqp import IQPProblem
from hiercorr.plugins.solver_pulp import PulpSolver
from hiercorr.qap import (
    branch_and_bound,
    drop_isolated_pairs,
    linear_assignment,
    local_search,
    pair_lower_bounds,
    pair_space,
    reformulate,
)


def _near_isometric(n: int, m: int, seed: int, *, noise: float = 0.02, orient: bool = False,
                    candidates: int | None = None) -> IQPProblem:
    """Rows are n of the m column points, jittered and permuted; descriptor costs are noisy
    distances to the true column, so the truth is near (not always at) the optimum."""
    rng = np.random.default_rng(seed)
    pts = rng.random((m, 3))
    truth = rng.permutation(m)[:n]
    row_pts = pts[truth] + noise * rng.normal(size=(n, 3))
    da = np.linalg.norm(row_pts[:, None] - row_pts[None], axis=-1)
    db = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    desc_r, desc_c = pts[truth] + 0.3 * rng.normal(size=(n, 3)), pts
    linear = np.linalg.norm(desc_r[:, None] - desc_c[None], axis=-1)
    allowed = None
    if candidates is not None:
        allowed = np.zeros((n, m), dtype=bool)
        np.put_along_axis(allowed, np.argsort(linear, axis=1)[:, :candidates], True, axis=1)
        allowed[np.arange(n), linear_assignment(linear, np.ones((n, m), bool))] = True
    kw = {}
    if orient:
        r = 2
        oa = rng.normal(size=(r, n, n))
        ob = rng.normal(size=(r, m, m))
        kw = {"orient_a": oa - oa.transpose(0, 2, 1), "orient_b": ob - ob.transpose(0, 2, 1),
              "orient_weight": 0.3}
    return IQPProblem(linear=linear, dist_a=da, dist_b=db, alpha=1.0 / max(n - 1, 1), allowed=allowed, **kw)


def _oriented_random(n: int, m: int, seed: int, pruned: bool) -> IQPProblem:
    base = random_iqp(n, m, seed=seed, pruned=pruned)
    rng = np.random.default_rng(seed + 100)
    oa, ob = rng.normal(size=(3, n, n)), rng.normal(size=(3, m, m))
    return IQPProblem(linear=base.linear, dist_a=base.dist_a, dist_b=base.dist_b, alpha=base.alpha,
                      allowed=base.allowed, orient_a=oa - oa.transpose(0, 2, 1),
                      orient_b=ob - ob.transpose(0, 2, 1), orient_weight=0.5)


CASES = [
    *[("random", n, m, seed, pruned) for (n, m, seed) in [(4, 6, 0), (5, 5, 1), (6, 7, 2), (3, 8, 3)]
      for pruned in (False, True)],
    *[("isometric", n, m, seed, pruned) for (n, m, seed) in [(5, 7, 4), (6, 6, 5), (6, 8, 6)]
      for pruned in (False, True)],
    *[("oriented", n, m, seed, pruned) for (n, m, seed) in [(4, 6, 7), (5, 6, 8)] for pruned in (False, True)],
    *[("isometric-oriented", 5, 7, 9, pruned) for pruned in (False, True)],
]


def _problem(kind: str, n: int, m: int, seed: int, pruned: bool) -> IQPProblem:
    if kind == "random":
        return random_iqp(n, m, seed=seed, pruned=pruned)
    if kind == "oriented":
        return _oriented_random(n, m, seed, pruned)
    return _near_isometric(n, m, seed, orient=kind.endswith("oriented"), candidates=3 if pruned else None)


def _feasible(problem: IQPProblem):
    n, m = problem.shape
    for perm in itertools.permutations(range(m), n):
        x = np.array(perm)
        if problem.allowed[np.arange(n), x].all():
            yield x


@pytest.mark.parametrize("kind,n,m,seed,pruned", CASES)
def test_branch_and_bound_finds_the_brute_force_optimum(kind: str, n: int, m: int, seed: int, pruned: bool) -> None:
    problem = _problem(kind, n, m, seed, pruned)
    _, want = brute_force_optimum(problem)
    space = pair_space(problem)
    for start in (None, space.index(linear_assignment(problem.linear, problem.allowed))):
        for ascent, node_ascent in ((0, 0), (10, 0), (5, 2)):
            res = branch_and_bound(space, start, ascent=ascent, node_ascent=node_ascent)
            assert res.proven and res.stopped_by == ""
            assert res.value == pytest.approx(want, rel=1e-9, abs=1e-12)
            assert problem.is_feasible(space.cols[res.sel])
            assert problem.objective(space.cols[res.sel]) == pytest.approx(want, rel=1e-9, abs=1e-12)
            assert res.root_bound <= want + 1e-9


@pytest.mark.parametrize("kind,n,m,seed,pruned", CASES[::3])
def test_reformulation_keeps_every_objective(kind: str, n: int, m: int, seed: int, pruned: bool) -> None:
    problem = _problem(kind, n, m, seed, pruned)
    space = pair_space(problem)
    assert drop_isolated_pairs(space).all()
    const, lin2, c2 = reformulate(space, 7)
    assert np.all(lin2 >= 0) and np.all(c2 >= 0)
    count = 0
    for x in _feasible(problem):
        k = space.index(x)
        assert const + lin2[k].sum() + c2[np.ix_(k, k)].sum() == pytest.approx(problem.objective(x), rel=1e-9)
        count += 1
    assert count > 0


@pytest.mark.parametrize("kind,n,m,seed,pruned", CASES[1::3])
def test_pair_lower_bounds_hold_for_every_solution_using_the_pair(kind: str, n: int, m: int, seed: int,
                                                                  pruned: bool) -> None:
    problem = _problem(kind, n, m, seed, pruned)
    space = pair_space(problem)
    bounds = pair_lower_bounds(space)
    best = np.full(space.size, np.inf)
    for x in _feasible(problem):
        k = space.index(x)
        best[k] = np.minimum(best[k], problem.objective(x))
    assert np.all(bounds <= best + 1e-9)


@pytest.mark.parametrize("kind,n,m,seed,pruned", CASES[::2])
def test_local_search_improves_the_linear_assignment(kind: str, n: int, m: int, seed: int, pruned: bool) -> None:
    problem = _problem(kind, n, m, seed, pruned)
    space = pair_space(problem)
    x0 = linear_assignment(problem.linear, problem.allowed)
    sel, value = local_search(space, space.index(x0))
    x = space.cols[sel]
    assert problem.is_feasible(x)
    assert value == pytest.approx(problem.objective(x))
    assert value <= problem.objective(x0) + 1e-12
    # a local optimum: no single move or swap improves it
    n_, m_ = problem.shape
    for i in range(n_):
        for j in range(m_):
            y = x.copy()
            if j in y:
                k = int(np.flatnonzero(y == j)[0])
                y[k] = y[i]
            y[i] = j
            if problem.is_feasible(y):
                assert problem.objective(y) >= value - 1e-9


def test_node_limit_stops_the_search_deterministically() -> None:
    problem = random_iqp(8, 8, seed=11)
    space = pair_space(problem)
    a = branch_and_bound(space, node_limit=5)
    b = branch_and_bound(space, node_limit=5)
    assert not a.proven and a.stopped_by == "nodes" and a.nodes >= 5
    assert np.array_equal(a.sel, b.sel) and a.value == b.value
    assert problem.is_feasible(space.cols[a.sel])


def test_infeasible_problem_is_a_solver_error() -> None:
    allowed = np.zeros((3, 4), dtype=bool)
    allowed[:, 0] = True  # every row wants column 0
    problem = IQPProblem(linear=np.zeros((3, 4)), dist_a=np.ones((3, 3)), dist_b=np.ones((4, 4)), alpha=1.0,
                         allowed=allowed)
    with pytest.raises(SolverError, match="infeasible"):
        branch_and_bound(pair_space(problem))


@pytest.mark.parametrize("kind,n,m,seed,pruned", CASES[::2])
@pytest.mark.parametrize("params", [{"enumerate_below": 0},  # presolve branch and bound
                                    {"enumerate_below": 0, "presolve_nodes": 1, "ilp_after_presolve": True},  # the ILP after 1 node
                                    {"enumerate_below": 0, "presolve_nodes": 0}],  # the ILP from the warm start
                         ids=["presolve", "ilp-after-1-node", "ilp"])
def test_every_pulp_path_is_optimal(kind: str, n: int, m: int, seed: int, pruned: bool, params: dict) -> None:
    problem = _problem(kind, n, m, seed, pruned)
    _, want = brute_force_optimum(problem)
    sol = PulpSolver(**params).solve(problem)
    assert sol.status == "optimal", sol.message
    assert sol.objective == pytest.approx(want, rel=1e-6, abs=1e-9)
    path = "presolve" if params.get("presolve_nodes", 1) > 1 else "ilp"
    assert sol.message.startswith(path + ":") or sol.message.startswith("presolve:"), sol.message


def test_answer_does_not_depend_on_the_time_limit_once_proven() -> None:
    problem = _near_isometric(14, 30, seed=21, candidates=4)
    sols = [PulpSolver(time_limit=t, enumerate_below=0).solve(problem) for t in (0.5, 5.0, 60.0)]
    assert all(s.status == "optimal" for s in sols)
    assert all(np.array_equal(s.assignment, sols[0].assignment) for s in sols)


def test_the_highs_banner_is_not_printed() -> None:
    code = ("from hiercorr.conformance import random_iqp\n"
            "from hiercorr.plugins.solver_pulp import PulpSolver, highs_available\n"
            "assert highs_available()\n"
            "s = PulpSolver(enumerate_below=0, presolve_nodes=0, backend='highs').solve(random_iqp(5, 6, seed=1))\n"
            "assert s.message.startswith('ilp:'), s.message\n"
            "print('done')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "done", out.stdout
    assert "HiGHS" not in out.stderr


def test_forced_rows_remove_their_column_elsewhere() -> None:
    allowed = np.array([[True, False, False], [True, True, False], [False, True, True]])
    problem = IQPProblem(linear=np.zeros((3, 3)), dist_a=np.ones((3, 3)), dist_b=np.ones((3, 3)), alpha=1.0,
                         allowed=allowed)
    space = pair_space(problem)
    keep = drop_isolated_pairs(space)  # row 0 forces column 0, then row 1 column 1, row 2 column 2
    assert [(int(r), int(c)) for r, c in zip(space.rows[keep], space.cols[keep])] == [(0, 0), (1, 1), (2, 2)]
    clash = IQPProblem(linear=np.zeros((2, 3)), dist_a=np.ones((2, 2)), dist_b=np.ones((3, 3)), alpha=1.0,
                       allowed=np.array([[True, False, False], [True, False, False]]))
    with pytest.raises(SolverError, match="infeasible"):
        drop_isolated_pairs(pair_space(clash))


def test_a_node_budget_stop_is_the_same_at_any_time_limit():
    from hiercorr.conformance import random_iqp
    from hiercorr.plugins.solver_pulp import PulpSolver

    problem = random_iqp(9, 12, seed=4)  # too big to close in 20 nodes
    answers = [PulpSolver(presolve_nodes=20, enumerate_below=0, time_limit=t).solve(problem) for t in (5.0, 60.0)]
    assert all(a.status == "feasible" and "node budget" in a.message for a in answers)
    np.testing.assert_array_equal(answers[0].assignment, answers[1].assignment)


def test_hahn_grant_bound_falls_back_to_gl_without_the_compiled_kernels(monkeypatch) -> None:
    from hiercorr import qap_compiled

    problem = _near_isometric(8, 20, 3, candidates=4)
    space = pair_space(problem)
    want = branch_and_bound(space, bound="gl")
    monkeypatch.setattr(qap_compiled, "_ready", [False])
    got = branch_and_bound(space, bound="hahn_grant")
    assert got.proven and got.nodes == want.nodes
    assert got.value == want.value and np.array_equal(got.sel, want.sel)
    with pytest.raises(SolverError, match="bound must be"):
        branch_and_bound(space, bound="exact")
