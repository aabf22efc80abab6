"""The IQP solvers: conformance of every registered solver, and agreement between solvers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hiercorr.conformance import (
    brute_force_optimum,
    check_iqp_solver,
    check_iqp_solver_timeout,
    check_plugin_class,
    random_iqp,
)
from hiercorr.errors import ConfigError, SolverError
from hiercorr.iqp import IQPProblem
from hiercorr.plugins.solver_game import GameSolver, candidate_strategies
from hiercorr.plugins.solver_pulp import PulpSolver, glover_bounds, highs_available
from hiercorr.plugins.solver_simple import (
    ExactSolver,
    LinearAssignmentSolver,
    enumerate_optimum,
    pair_cost_tensor,
)
from hiercorr.qap import branch_and_bound, pair_space
from hiercorr.registry import make_registry

REGISTRY = make_registry(entry_points=False)
SOLVERS = REGISTRY.available("iqp_solver")


def _isometric_problem(n: int, seed: int) -> tuple[IQPProblem, np.ndarray]:
    """dist_b is dist_a with its elements permuted; zero linear costs: optimum 0 at the permutation."""
    rng = np.random.default_rng(seed)
    pts = rng.random((n, 3))
    dist_a = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    perm = rng.permutation(n)  # row i is column perm[i]
    dist_b = np.empty_like(dist_a)
    dist_b[np.ix_(perm, perm)] = dist_a
    return IQPProblem(linear=np.zeros((n, n)), dist_a=dist_a, dist_b=dist_b, alpha=1.0), perm


def test_builtin_solvers_are_registered() -> None:
    assert {"pulp", "exact", "lap", "game"} <= set(SOLVERS)


@pytest.mark.parametrize("name", SOLVERS)
def test_plugin_class_conforms(name: str) -> None:
    check_plugin_class(REGISTRY.get("iqp_solver", name).cls)


@pytest.mark.parametrize("name", SOLVERS)
def test_solver_conforms(name: str) -> None:
    check_iqp_solver(REGISTRY.create("iqp_solver", name), trials=1)


@pytest.mark.parametrize("name", SOLVERS)
def test_time_limit_gives_an_incumbent(name: str) -> None:
    info = REGISTRY.get("iqp_solver", name)
    params = {p.name for p in info.parameters()}
    if "time_limit" not in params:
        pytest.skip(f"{name} has no time_limit parameter")
    extra = {"max_rows": 14} if "max_rows" in params else {}
    check_iqp_solver_timeout(lambda t: info.create({"time_limit": t, **extra}), time_limit=0.05, size=14)


@pytest.mark.parametrize("make", [lambda t: PulpSolver(time_limit=t, backend="cbc"),
                                  lambda t: ExactSolver(time_limit=t, max_rows=20)], ids=["pulp-cbc", "exact"])
def test_time_limit_variants(make) -> None:
    check_iqp_solver_timeout(make, time_limit=0.02, size=14, seed=3)


@pytest.mark.parametrize("n,m,pruned,linearization", [
    (5, 5, False, "glover"), (6, 6, True, "glover"), (5, 7, True, "glover"), (7, 7, True, "glover"),
    (7, 7, False, "rlt1"),  # dense 7x7 takes glover 1-8 s
])
def test_pulp_agrees_with_exact(n: int, m: int, pruned: bool, linearization: str) -> None:
    problem = random_iqp(n, m, seed=n + m, pruned=pruned)
    exact = ExactSolver().solve(problem)
    pulp_sol = PulpSolver(linearization=linearization, time_limit=120.0, presolve_nodes=0).solve(problem)
    assert exact.status == pulp_sol.status == "optimal"
    assert pulp_sol.objective == pytest.approx(exact.objective, rel=1e-6)


@pytest.mark.parametrize("n,m,pruned", [(4, 4, False), (4, 6, True), (6, 6, False)])
def test_glover_and_rlt1_agree(n: int, m: int, pruned: bool) -> None:
    problem = random_iqp(n, m, seed=10 + n + m, pruned=pruned)
    glover = PulpSolver(linearization="glover", enumerate_below=0, presolve_nodes=0).solve(problem)
    rlt1 = PulpSolver(linearization="rlt1", enumerate_below=0, presolve_nodes=0).solve(problem)
    assert glover.status == rlt1.status == "optimal"
    assert glover.objective == pytest.approx(rlt1.objective, rel=1e-6)
    assert rlt1.objective == pytest.approx(brute_force_optimum(problem)[1], rel=1e-6)


@pytest.mark.parametrize("backend", ["highs", "cbc", "auto"])
def test_pulp_backends(backend: str) -> None:
    if backend == "highs" and not highs_available():
        pytest.skip("highspy is not installed")
    problem = random_iqp(5, 6, seed=7)
    sol = PulpSolver(backend=backend, enumerate_below=0, presolve_nodes=0).solve(problem)
    assert sol.status == "optimal"
    assert sol.objective == pytest.approx(brute_force_optimum(problem)[1], rel=1e-6)
    assert (backend if backend != "auto" else "highs") in sol.message or not highs_available()


@pytest.mark.parametrize("name", ["pulp", "exact", "game"])
def test_isometric_problem_is_solved_exactly(name: str) -> None:
    problem, perm = _isometric_problem(7, seed=5)
    sol = REGISTRY.create("iqp_solver", name).solve(problem)
    np.testing.assert_array_equal(sol.assignment, perm)
    assert sol.objective == pytest.approx(0.0, abs=1e-12)


def test_glover_bounds_enclose_every_completion() -> None:
    problem = random_iqp(4, 5, seed=2, pruned=True)
    space = pair_space(problem)
    lower, upper = glover_bounds(space)
    n, m = problem.shape
    q = problem.pair_tensor()
    rows = np.arange(n)
    seen = 0
    for perm in itertools.permutations(range(m), n):
        x = np.array(perm)
        if not problem.allowed[rows, x].all():
            continue
        s = q[rows[:, None], x[:, None], rows[None, :], x[None, :]].sum(axis=1)  # s_p(x) for p = (i, x_i)
        k = space.index(x)
        assert np.all(lower[k] <= s + 1e-12)
        assert np.all(s <= upper[k] + 1e-12)
        seen += 1
    assert seen > 0


def test_pair_cost_tensor_matches_objective() -> None:
    problem = random_iqp(4, 6, seed=4)
    q = pair_cost_tensor(problem.dist_a, problem.dist_b, problem.alpha)
    x = np.array([5, 0, 3, 1])
    rows = np.arange(4)
    value = problem.linear[rows, x].sum() + q[rows[:, None], x[:, None], rows[None, :], x[None, :]].sum()
    assert value == pytest.approx(problem.objective(x))
    assert np.allclose(q, q.transpose(2, 3, 0, 1))
    assert np.all(q[1, :, 1, :] == 0) and np.all(q[:, 2, :, 2] == 0)


@pytest.mark.parametrize("n,m,seed", [(7, 7, 0), (6, 8, 1), (5, 9, 2)])
def test_branch_and_bound_equals_enumeration(n: int, m: int, seed: int) -> None:
    problem = random_iqp(n, m, seed=seed, pruned=seed == 1)
    q = pair_cost_tensor(problem.dist_a, problem.dist_b, problem.alpha)
    _, v_enum = enumerate_optimum(problem.linear, q, problem.allowed)
    space = pair_space(problem)
    res = branch_and_bound(space)
    assert res.proven
    assert res.value == pytest.approx(v_enum, rel=1e-12)
    assert problem.objective(space.cols[res.sel]) == pytest.approx(res.value, rel=1e-12)


def test_exact_refuses_large_problems() -> None:
    with pytest.raises(SolverError, match="pulp"):
        ExactSolver(max_rows=3).solve(random_iqp(4, 4))


def test_without_quadratic_term_lap_is_optimal() -> None:
    problem = random_iqp(5, 7, seed=8, alpha=0.0)
    lap = LinearAssignmentSolver().solve(problem)
    assert lap.status == "heuristic"
    for solver in (ExactSolver(), PulpSolver()):
        sol = solver.solve(problem)
        assert sol.status == "optimal"
        assert sol.objective == pytest.approx(lap.objective)


def test_game_candidates_are_pruned_per_row() -> None:
    problem = random_iqp(4, 8, seed=1, pruned=True)
    cand = candidate_strategies(problem.linear, problem.allowed, 2)
    assert np.all(cand.sum(axis=1) <= 2) and not np.any(cand & ~problem.allowed)
    costs = np.where(problem.allowed, problem.linear, np.inf)
    for i in range(4):
        kept = costs[i, cand[i]]
        assert np.all(kept <= np.sort(costs[i])[len(kept) - 1])
    sol = GameSolver(n_candidates=2).solve(problem)
    assert problem.is_feasible(sol.assignment)


@pytest.mark.parametrize("cls,params", [
    (PulpSolver, {"linearization": "mccormick"}),
    (PulpSolver, {"backend": "gurobi"}),
    (PulpSolver, {"time_limit": 0.0}),
    (PulpSolver, {"mip_gap": 1.0}),
    (PulpSolver, {"presolve_nodes": -1}),
    (ExactSolver, {"max_rows": 0}),
    (ExactSolver, {"time_limit": -1.0}),
    (GameSolver, {"lam": -1.0}),
    (GameSolver, {"n_games": 0}),
    (GameSolver, {"n_candidates": -1}),
    (GameSolver, {"max_iter": 2.5}),
])
def test_bad_parameters_raise_config_error(cls: type, params: dict) -> None:
    with pytest.raises(ConfigError, match=next(iter(params))):
        cls(**params)


def test_pulp_presolve_enumerates_small_problems_exactly() -> None:
    problem = random_iqp(4, 5, seed=3)
    sol = PulpSolver().solve(problem)  # 5!/1! = 120 assignments <= enumerate_below
    assert sol.status == "optimal" and sol.message.startswith("trivial:")
    assert sol.objective == pytest.approx(brute_force_optimum(problem)[1], rel=1e-9)
    big = random_iqp(6, 7, seed=3)  # 5040 assignments: branch and bound
    sol = PulpSolver().solve(big)
    assert sol.message.startswith("presolve:")


def _oriented_problem(seed: int = 3) -> IQPProblem:
    rng = np.random.default_rng(seed)
    n, m, r = 4, 5, 2
    pa, pb = rng.normal(size=(n, 3)), rng.normal(size=(m, 3))
    da = np.linalg.norm(pa[:, None] - pa[None], axis=-1)
    db = np.linalg.norm(pb[:, None] - pb[None], axis=-1)
    oa = rng.normal(size=(r, n, n))
    ob = rng.normal(size=(r, m, m))
    oa, ob = oa - oa.transpose(0, 2, 1), ob - ob.transpose(0, 2, 1)  # antisymmetric channels
    return IQPProblem(linear=rng.random((n, m)), dist_a=da, dist_b=db, alpha=0.3,
                      orient_a=oa, orient_b=ob, orient_weight=0.7)


def test_orientation_term_in_pair_weights_and_objective() -> None:
    p = _oriented_problem()
    q = p.pair_tensor()
    n, m = p.shape
    for i, j, i2, j2 in [(0, 1, 2, 3), (1, 0, 3, 4), (2, 2, 0, 1)]:
        want = 0.3 * abs(p.dist_a[i, i2] - p.dist_b[j, j2]) + 0.7 * np.mean(
            np.abs(p.orient_a[:, i, i2] - p.orient_b[:, j, j2]))
        assert q[i, j, i2, j2] == pytest.approx(want)
        assert p.pair_cost(i, j, i2, j2) == pytest.approx(want)
    assert np.all(q[np.arange(n), :, np.arange(n), :] == 0)
    x = np.array([0, 2, 4, 1])
    lin = p.linear[np.arange(n), x].sum()
    quad = sum(q[i, x[i], k, x[k]] for i in range(n) for k in range(n) if i != k)
    assert p.objective(x) == pytest.approx(lin + quad)
    flat = IQPProblem(linear=p.linear, dist_a=p.dist_a, dist_b=p.dist_b, alpha=0.3)
    assert p.objective(x) > flat.objective(x)  # the channels differ, so the term adds cost


def test_orientation_channels_validated() -> None:
    p = _oriented_problem()
    with pytest.raises(SolverError, match="together"):
        IQPProblem(linear=p.linear, dist_a=p.dist_a, dist_b=p.dist_b, alpha=0.3, orient_a=p.orient_a)
    with pytest.raises(SolverError, match="orient_a"):
        IQPProblem(linear=p.linear, dist_a=p.dist_a, dist_b=p.dist_b, alpha=0.3,
                   orient_a=p.orient_a[:, :2, :2], orient_b=p.orient_b)
    with pytest.raises(SolverError, match="orient_weight"):
        IQPProblem(linear=p.linear, dist_a=p.dist_a, dist_b=p.dist_b, alpha=0.3,
                   orient_a=p.orient_a, orient_b=p.orient_b, orient_weight=-1.0)


@pytest.mark.parametrize("solver", ["exact", "pulp"])
def test_solvers_optimise_the_orientation_term(solver: str) -> None:
    from hiercorr.conformance import brute_force_optimum
    from hiercorr.registry import make_registry

    p = _oriented_problem(5)
    want, value = brute_force_optimum(p)
    got = make_registry().create("iqp_solver", solver, {}).solve(p)
    assert got.objective == pytest.approx(value)
