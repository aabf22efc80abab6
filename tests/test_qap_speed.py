"""Issue 13, sixth part: the rewritten presolve search, the compiled pair weights and the triple
table cache give main's numbers to the bit (``tests/qap_compiled_reference.py`` is main's
compiled presolve, kept verbatim): the same Hahn-Grant form, the same nodes, root bound,
assignment and value, on near-isometric leaf-sized problems (some with more than 64 columns,
several words of column bits), random ones and a real TOSCA leaf."""

from __future__ import annotations

import math

import numpy as np
import pytest
import qap_compiled_reference as reference
from iqp_cases import LEAF
from iqp_cases import near_isometric as _near_isometric
from iqp_cases import tosca_leaf as _leaf

import hiercorr.consistency as consistency
import hiercorr.iqp as iqp
from hiercorr import qap_compiled
from hiercorr.conformance import random_iqp
from hiercorr.iqp import IQPProblem
from hiercorr.orientation import triple_table
from hiercorr.qap import _blocked, branch_and_bound, linear_assignment, local_search, pair_space

pytestmark = pytest.mark.skipif(not (qap_compiled.available() and reference.available()),
                                reason="numba is not installed")


def _same_search(problem: IQPProblem, node_limit: int = 50_000) -> int:
    """Main's and the current Hahn-Grant form and search on ``problem``, compared to the bit;
    returns the nodes."""
    space = pair_space(problem)
    sel, _ = local_search(space, space.index(linear_assignment(problem.linear, problem.allowed)))
    blocked = _blocked(space)
    old_hg = reference.hahn_grant(blocked, space.lin, space.rows, space.cols, 5)
    new_hg = qap_compiled.hahn_grant(blocked, space.lin, space.rows, space.cols, 5)
    assert old_hg.const == new_hg.const
    for field in ("lin", "c", "col_slack", "lead_slack", "col_index", "slack_order"):
        assert np.array_equal(getattr(old_hg, field), getattr(new_hg, field)), field
    for start in (sel, None):
        old = reference.search(old_hg, space.w, space.lin, space.rows, start, node_limit, math.inf)
        new = qap_compiled.search(new_hg, space.w, space.lin, space.rows, start, node_limit, math.inf)
        assert np.array_equal(old[0], new[0])
        assert old[1:] == new[1:]  # value, nodes, root bound, stop
    return int(new[2])


@pytest.mark.parametrize("n,m,candidates,seed", [(8, 20, 3, 0), (12, 30, 4, 1), (16, 40, 4, 2), (20, 60, 4, 3),
                                                  (24, 90, 4, 4), (30, 96, 4, 5), (18, 130, 6, 6), (6, 9, 9, 7)])
def test_the_search_is_mains_to_the_bit_on_near_isometric_problems(n: int, m: int, candidates: int,
                                                                    seed: int) -> None:
    problem = _near_isometric(n, m, seed, candidates)
    nodes = _same_search(problem)
    assert nodes >= 1
    if seed == 6:  # more than 64 compressed columns: several words of column bits
        assert np.unique(np.nonzero(problem.allowed)[1]).size > 64


@pytest.mark.parametrize("seed", range(6))
def test_the_search_is_mains_to_the_bit_on_random_problems(seed: int) -> None:
    _same_search(random_iqp(6, 8, seed=seed, pruned=seed % 2 == 1))


def test_the_search_is_mains_to_the_bit_at_the_node_budget() -> None:
    problem = _near_isometric(30, 96, 5, 5)
    assert _same_search(problem, node_limit=7) == 8  # stopped: the budget plus the node that hit it


def test_the_search_is_mains_to_the_bit_on_a_real_tosca_leaf() -> None:
    problem = _leaf()
    _same_search(problem)
    res = branch_and_bound(pair_space(problem), bound="hahn_grant")
    assert np.array_equal(pair_space(problem).cols[res.sel], np.load(LEAF)["main_assignment"])


@pytest.mark.parametrize("channels", [0, 1, 8])
@pytest.mark.parametrize("size", [5, 40, 170])
def test_compiled_pair_weights_are_the_numpy_ones_to_the_bit(channels: int, size: int,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    problem = _near_isometric(20, 50, size, 5, channels=channels)
    rng = np.random.default_rng(size)
    rows, cols = rng.integers(0, 20, size), rng.integers(0, 50, size)
    monkeypatch.setattr(iqp, "_COMPILED_FROM", 1 << 62)
    want = problem.pair_weights(rows, cols)
    monkeypatch.setattr(iqp, "_COMPILED_FROM", 0)
    got = problem.pair_weights(rows, cols)
    assert got.dtype == want.dtype and got.shape == want.shape
    assert np.array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))


def test_pair_weights_out_of_range_still_raise_and_negative_indices_still_wrap(
        monkeypatch: pytest.MonkeyPatch) -> None:
    problem = _near_isometric(6, 9, 0, 4)
    monkeypatch.setattr(iqp, "_COMPILED_FROM", 0)
    with pytest.raises(IndexError):
        problem.pair_weights([0, 6], [0, 1])
    monkeypatch.setattr(iqp, "_COMPILED_FROM", 1 << 62)
    want = problem.pair_weights([-1, 0], [0, 1])
    monkeypatch.setattr(iqp, "_COMPILED_FROM", 0)
    assert np.array_equal(problem.pair_weights([-1, 0], [0, 1]), want)


def test_pair_weights_without_numba_are_the_numpy_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    problem = _near_isometric(12, 30, 3, 4)
    rows, cols = np.nonzero(problem.allowed)
    want = problem.pair_weights(rows, cols)
    monkeypatch.setattr(qap_compiled, "available", lambda: False)
    monkeypatch.setattr(iqp, "_COMPILED_FROM", 0)
    assert np.array_equal(problem.pair_weights(rows, cols), want)


def _frames(k: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(k, k, 3))
    return g, rng.normal(size=(k, 3))


def test_the_triple_table_cache_returns_the_same_table_read_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(consistency, "TABLE_CACHE_SIZE", 2)  # the default too
    consistency._tables.clear()
    fa, fb, fc = _frames(9, 0), _frames(9, 1), _frames(9, 2)
    ta, tb = consistency.triple_tables(fa, fb)
    assert np.array_equal(ta, triple_table(*fa)) and np.array_equal(tb, triple_table(*fb))
    assert not ta.flags.writeable
    again = consistency.triple_tables(tuple(np.array(x) for x in fa), fb)  # equal contents, new arrays
    assert again[0] is ta and again[1] is tb
    changed = (fa[0].copy(), fa[1].copy())
    changed[1][0, 0] = np.nextafter(changed[1][0, 0], np.inf)  # one ulp: another table
    assert consistency.triple_tables(changed, fb)[0] is not ta
    consistency.triple_tables(fc, fb)
    assert len(consistency._tables) == 2  # the least recently used ones were dropped
    monkeypatch.setattr(consistency, "TABLE_CACHE_SIZE", 0)
    consistency._tables.clear()
    t1 = consistency.triple_tables(fa, fb)[0]
    assert consistency.triple_tables(fa, fb)[0] is not t1 and np.array_equal(t1, ta)
    consistency._tables.clear()


def test_the_search_without_its_partner_table_is_mains_to_the_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(qap_compiled, "PARTNER_TABLE_LIMIT", 0)  # as for a problem too large for it
    _same_search(_near_isometric(24, 90, 4, 4))
    _same_search(_leaf())
