"""The Hahn-Grant bound of the presolve (hiercorr.qap_compiled): the assignment duals, the exact
identity of the reformulation with its column slacks, and the same optima as the row-minima
bound, the brute force and a real TOSCA leaf."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from iqp_cases import LEAF
from iqp_cases import near_isometric as _near_isometric
from iqp_cases import tosca_leaf as _leaf
from scipy.optimize import linear_sum_assignment

from hiercorr import qap_compiled
from hiercorr.conformance import brute_force_optimum, random_iqp
from hiercorr.plugins.solver_pulp import PulpSolver
from hiercorr.qap import _blocked, branch_and_bound, drop_isolated_pairs, linear_assignment, local_search, pair_space

pytestmark = pytest.mark.skipif(not qap_compiled.available(), reason="numba is not installed")


@pytest.mark.parametrize("seed", range(40))
def test_lap_duals_match_scipy_and_are_dual_feasible(seed: int) -> None:
    rng = np.random.default_rng(seed)
    nr = int(rng.integers(1, 9))
    nc = nr + int(rng.integers(0, 5))
    cost = rng.random((nr, nc))
    if seed % 2:
        cost = np.round(cost * 3) / 3  # ties
    cost[rng.random((nr, nc)) < 0.4] = np.inf
    value, col, u, v = qap_compiled.lap_duals(cost)
    try:
        r, c = linear_sum_assignment(cost)
        want = float(cost[r, c].sum())
    except ValueError:
        assert value == np.inf
        return
    assert value == pytest.approx(want, abs=1e-12)
    assert cost[np.arange(nr), col].sum() == pytest.approx(want, abs=1e-12)
    assert np.all(u[:, None] + v[None, :] <= cost + 1e-12)
    assert np.all(v <= 0.0)
    unused = np.setdiff1d(np.arange(nc), col)
    assert np.all(v[unused] == 0.0)


@pytest.mark.parametrize("seed,n,m,pruned", [(0, 4, 6, False), (1, 5, 5, True), (2, 5, 7, True), (3, 6, 6, False)])
def test_reformulation_with_slacks_is_the_objective_of_every_solution(seed: int, n: int, m: int, pruned: bool) -> None:
    problem = random_iqp(n, m, seed=seed, pruned=pruned)
    space = pair_space(problem)
    assert drop_isolated_pairs(space).all()
    hg = qap_compiled.hahn_grant(_blocked(space), space.lin, space.rows, space.cols, 10)
    finite = np.isfinite(hg.c)
    assert np.all(hg.c[finite] >= 0.0) and np.all(hg.col_slack >= 0.0) and np.all(hg.lead_slack >= 0.0)
    checked = 0
    for perm in itertools.permutations(range(m), n):
        x = np.array(perm)
        if not problem.allowed[np.arange(n), x].all():
            continue
        sel = space.index(x)
        sub = hg.c[np.ix_(sel, sel)].copy()
        np.fill_diagonal(sub, 0.0)
        unused = np.ones(hg.lead_slack.size, dtype=bool)
        unused[hg.col_index[sel]] = False
        got = (hg.const + hg.lin[sel].sum() + sub.sum() + hg.col_slack[np.ix_(sel, unused)].sum()
               + hg.lead_slack[unused].sum())
        assert got == pytest.approx(problem.objective(x), rel=1e-9, abs=1e-9)
        assert hg.const <= problem.objective(x) + 1e-9
        checked += 1
    assert checked > 0


@pytest.mark.parametrize("kind,seed", [(k, s) for k in ("random", "pruned", "isometric") for s in range(6)])
def test_hahn_grant_search_finds_the_brute_force_optimum(kind: str, seed: int) -> None:
    if kind == "isometric":
        problem = _near_isometric(6, 9, seed, candidates=3)
    else:
        problem = random_iqp(5, 7, seed=seed, pruned=kind == "pruned")
    _, want = brute_force_optimum(problem)
    space = pair_space(problem)
    for start in (None, space.index(linear_assignment(problem.linear, problem.allowed))):
        res = branch_and_bound(space, start, bound="hahn_grant")
        assert res.proven
        assert res.value == pytest.approx(want, rel=1e-9, abs=1e-12)
        assert problem.objective(space.cols[res.sel]) == pytest.approx(want, rel=1e-9, abs=1e-12)
        assert res.root_bound <= want + 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_both_bounds_prove_the_same_optimum_on_leaf_sized_problems(seed: int) -> None:
    problem = _near_isometric(14, 40, seed, candidates=4)
    space = pair_space(problem)
    sel, _ = local_search(space, space.index(linear_assignment(problem.linear, problem.allowed)))
    old = branch_and_bound(space, sel, bound="gl")
    new = branch_and_bound(space, sel, bound="hahn_grant")
    assert old.proven and new.proven
    assert new.value == pytest.approx(old.value, rel=1e-12, abs=1e-12)


def test_a_real_tosca_leaf_gets_the_same_optimum_in_fewer_nodes() -> None:
    problem = _leaf()
    want = float(np.load(LEAF)["main_objective"])  # proven by the "gl" presolve on main (1245 nodes)
    space = pair_space(problem)
    sel, _ = local_search(space, space.index(linear_assignment(problem.linear, problem.allowed)))
    old = branch_and_bound(space, sel, bound="gl")
    new = branch_and_bound(space, sel, bound="hahn_grant")
    assert old.proven and new.proven
    assert old.value == pytest.approx(want, rel=1e-12)
    assert new.value == pytest.approx(want, rel=1e-12)
    assert np.array_equal(space.cols[new.sel], np.load(LEAF)["main_assignment"])
    assert new.nodes < old.nodes / 2


def test_the_pulp_default_uses_the_hahn_grant_bound_and_matches_gl() -> None:
    problem = _leaf()
    new = PulpSolver().solve(problem)
    old = PulpSolver(presolve_bound="gl").solve(problem)
    assert new.status == old.status == "optimal"
    assert np.array_equal(new.assignment, old.assignment)
    assert "presolve" in new.message
