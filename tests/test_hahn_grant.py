"""The Hahn-Grant bound of the presolve (hiercorr.qap_compiled): the assignment duals, the exact
identity of the reformulation with its column slacks, and the same optima as the row-minima
bound, the brute force and a real TOSCA leaf."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from hiercorr import qap_compiled
from hiercorr.conformance import brute_force_optimum, random_iqp
from hiercorr.iqp import IQPProblem
from hiercorr.plugins.solver_pulp import PulpSolver
from hiercorr.qap import _blocked, branch_and_bound, drop_isolated_pairs, linear_assignment, local_search, pair_space

pytestmark = pytest.mark.skipif(not qap_compiled.available(), reason="numba is not installed")

LEAF = Path(__file__).parent / "data" / "tosca_leaf_horse7.npz"


def _near_isometric(n: int, m: int, seed: int, candidates: int) -> IQPProblem:
    rng = np.random.default_rng(seed)
    pts = rng.random((m, 3))
    truth = rng.permutation(m)[:n]
    row_pts = pts[truth] + 0.03 * rng.normal(size=(n, 3))
    da = np.linalg.norm(row_pts[:, None] - row_pts[None], axis=-1)
    db = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    linear = np.linalg.norm(pts[truth][:, None] + 0.2 * rng.normal(size=(n, 1, 3)) - pts[None], axis=-1)
    allowed = np.zeros((n, m), dtype=bool)
    np.put_along_axis(allowed, np.argsort(linear, axis=1)[:, :candidates], True, axis=1)
    allowed[np.arange(n), linear_assignment(linear, np.ones((n, m), bool))] = True
    oa, ob = rng.normal(size=(2, n, n)), rng.normal(size=(2, m, m))
    return IQPProblem(linear=linear, dist_a=da, dist_b=db, alpha=1.0 / (n - 1), allowed=allowed,
                      orient_a=oa - oa.transpose(0, 2, 1), orient_b=ob - ob.transpose(0, 2, 1), orient_weight=0.2)


def _leaf() -> IQPProblem:
    d = np.load(LEAF)
    return IQPProblem(linear=d["linear"], dist_a=d["dist_a"], dist_b=d["dist_b"], alpha=float(d["alpha"]),
                      allowed=d["allowed"], orient_a=d["orient_a"], orient_b=d["orient_b"],
                      orient_weight=float(d["orient_weight"]))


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
