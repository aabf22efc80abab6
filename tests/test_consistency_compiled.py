"""The rewritten consistency step (issue 13, fifth part) against main's formulation, bit for bit.

``consistency_reference`` is the step as main had it (commit b131dd6). Every rewritten kernel is
compared with it on realistic inputs (keypoints of a bumped sphere with real orientation frames,
a deformed copy, matchers with a few gross errors), with numba's kernels and with the numpy
fallback, in the same order of calls: the outputs must be equal, not close.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere
from consistency_reference import (
    consistent_seeds as ref_seeds,
)
from consistency_reference import (
    pair_consensus as ref_consensus,
)
from consistency_reference import (
    refine_pairs as ref_refine,
)
from consistency_reference import (
    rematch_costs as ref_rematch,
)
from consistency_reference import (
    triple_table as ref_table,
)

from hiercorr import consistency
from hiercorr import consistency_compiled as compiled
from hiercorr.consistency import ConsistencyParams, consistent_seeds, pair_consensus, refine_pairs, rematch_costs
from hiercorr.orientation import keypoint_frames, triple_table

K = 48


def _shape(seed: int, bump: float):
    mesh = icosphere(3)
    rng = np.random.default_rng(seed)
    v = mesh.vertices * (1.0 + bump * rng.standard_normal(mesh.n_vertices))[:, None]
    kp = np.random.default_rng(0).choice(mesh.n_vertices, K, replace=False)  # the same keypoints
    u = mesh.vertices
    fields = np.arccos(np.clip(u[kp] @ u.T, -1.0, 1.0)) / np.sqrt(4 * np.pi)
    fields = fields * (1.0 + 0.02 * rng.standard_normal(fields.shape))  # a near-isometric deformation
    frames = keypoint_frames(v, mesh.faces, np.abs(fields), kp, 0.05)
    geo = np.abs(fields[:, kp])
    geo = (geo + geo.T) / 2
    np.fill_diagonal(geo, 0.0)
    return geo, frames


@pytest.fixture(scope="module")
def pair():
    """Two near-isometric shapes (the same keypoints), frames, and correlated descriptors."""
    geo_s, frames_s = _shape(5, 0.03)
    geo_t, frames_t = _shape(6, 0.03)
    rng = np.random.default_rng(2)
    desc_s = rng.normal(size=(K, 16))
    desc_t = desc_s + 0.3 * rng.normal(size=(K, 16))
    return geo_s, geo_t, frames_s, frames_t, desc_s, desc_t


@pytest.fixture(params=["compiled", "numpy"])
def path(request, monkeypatch):
    """Run each test with numba's kernels and with the numpy fallback."""
    if request.param == "compiled":
        if not compiled.available():
            pytest.skip("numba not available")
    else:
        monkeypatch.setattr(consistency, "_compiled", lambda: False)
    return request.param


def _matcher_pairs(seed: int, n: int, wrong: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s = rng.choice(K, n, replace=False)
    t = s.copy()
    bad = rng.choice(n, wrong, replace=False)
    t[bad] = np.roll(t[bad], 1)  # gross errors: pairs sent to another pair's target
    return s, t


def _equal(a, b) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)  # equal, NaN where NaN


def test_triple_table_is_mains_at_sorted_triples_and_exactly_antisymmetric(pair, monkeypatch):
    i = np.arange(K)
    sorted_ = (i[:, None, None] < i[None, :, None]) & (i[None, :, None] < i[None, None, :])
    repeat = (i[:, None, None] == i[None, :, None]) | (i[None, :, None] == i[None, None, :]) | \
        (i[:, None, None] == i[None, None, :])
    for frames in pair[2:4]:
        g, n = frames
        o = np.matmul(g, np.cross(g, n[:, None, :]).transpose(0, 2, 1))
        mains = (o + o.transpose(2, 0, 1) + o.transpose(1, 2, 0)) / 3.0
        tab = triple_table(*frames)
        _equal([tab[sorted_]], [mains[sorted_]])  # main's bits where x < y < z
        _equal([tab], [tab.transpose(1, 2, 0)])  # cyclic, to the bit
        _equal([tab], [-tab.transpose(0, 2, 1)])  # antisymmetric, to the bit
        assert np.all(tab[repeat] == 0.0)
        _equal([tab], [ref_table(*frames)])
        np.testing.assert_allclose(tab, mains, atol=1e-14)  # elsewhere main's to rounding
        if compiled.available():  # numba's kernel and the numpy expression: the same numbers
            with monkeypatch.context() as mp:
                mp.setattr(compiled, "available", lambda: False)
                _equal([tab], [triple_table(*frames)])
    if compiled.available():
        o = np.random.default_rng(1).normal(size=(7, 7, 7))
        mean = (o + o.transpose(2, 0, 1) + o.transpose(1, 2, 0)) / 3.0
        from hiercorr.orientation import symmetric_mean

        _equal([compiled.cyclic_mean(o)], [symmetric_mean(mean)])


@pytest.mark.parametrize("quantile", [0.5, 0.25, 0.8, 1.0, 0.0])
@pytest.mark.parametrize("m", [0, 1, 2, 3, 4, 9, 30, K])
def test_consensus_is_mains(pair, path, quantile, m):
    geo_s, geo_t, frames_s, frames_t, *_ = pair
    s, t = _matcher_pairs(m, m, m // 5)
    tables = (ref_table(*frames_s), ref_table(*frames_t))
    _equal(pair_consensus(geo_s, geo_t, frames_s, frames_t, s, t, quantile, triples=tables),
           ref_consensus(geo_s, geo_t, frames_s, frames_t, s, t, quantile, triples=tables))
    _equal(pair_consensus(geo_s, geo_t, None, None, s, t, quantile),
           ref_consensus(geo_s, geo_t, None, None, s, t, quantile))


def test_consensus_with_ties_and_non_finite_geodesics(pair, path):
    geo_s, geo_t, frames_s, frames_t, *_ = pair
    g = np.round(geo_s, 2)  # many equal distortions
    g[3, 7] = g[7, 3] = np.inf  # a disconnected pair ...
    g[5, 9] = g[9, 5] = np.nan  # ... and a broken one
    s, t = _matcher_pairs(11, 30, 4)
    s[:3] = [3, 7, 5]
    s[3] = 9
    for q in (0.5, 0.9):
        _equal(pair_consensus(g, np.round(geo_t, 2), frames_s, frames_t, s, t, q),
               ref_consensus(g, np.round(geo_t, 2), frames_s, frames_t, s, t, q))


@pytest.mark.skipif(not compiled.available(), reason="numba not available")
def test_quantile_kernel_is_numpys():
    rng = np.random.default_rng(3)
    for n in [1, 2, 3, 5, 8, 17, 100, 1001]:
        for q in [0.0, 0.1, 0.25, 1 / 3, 0.5, 0.7, 0.9, 0.999, 1.0]:
            for values in (rng.random(n), np.round(rng.random(n), 1), np.full(n, 0.25)):
                got = compiled._quantile_of(values.copy(), n, q)
                assert got == np.quantile(values, q), (n, q)


@pytest.mark.parametrize("prior", ["pairs", "scalar"])
def test_seeds_are_mains(pair, path, prior):
    geo_s, geo_t, frames_s, frames_t, desc_s, *_ = pair
    rng = np.random.default_rng(4)
    cs = np.repeat(np.arange(K), 3)
    ct = np.concatenate([np.arange(K)[:, None], rng.integers(0, K, size=(K, 2))], axis=1).reshape(-1)
    keys = np.unique(np.stack([cs, ct], axis=1), axis=0)
    cs, ct = keys[:, 0], keys[:, 1]
    w = rng.random(cs.size) if prior == "pairs" else 1.0
    for frames in ((frames_s, frames_t), (None, None)):
        _equal(consistent_seeds(geo_s, geo_t, *frames, cs, ct, w, 0.05),
               ref_seeds(geo_s, geo_t, *frames, cs, ct, w, 0.05))


def test_rematch_costs_are_mains(pair, path):
    geo_s, geo_t, frames_s, frames_t, *_ = pair
    s, t = _matcher_pairs(8, 20, 3)
    rows, cols = np.setdiff1d(np.arange(K), s), np.setdiff1d(np.arange(K), t)
    tables = (ref_table(*frames_s), ref_table(*frames_t))
    for n_near in (2, 8, 40):
        _equal(rematch_costs(geo_s, geo_t, frames_s, frames_t, rows, cols, s, t, n_near, triples=tables),
               ref_rematch(geo_s, geo_t, frames_s, frames_t, rows, cols, s, t, n_near, triples=tables))


@pytest.mark.parametrize("case", range(6))
def test_refine_pairs_is_mains(pair, path, case):
    """The whole step, on matchers of several sizes and error rates, both hypotheses, and
    parameters off their defaults."""
    geo_s, geo_t, frames_s, frames_t, desc_s, desc_t = pair
    params = [ConsistencyParams(), ConsistencyParams(max_geodesic=0.03, seeds=False),
              ConsistencyParams(quantile=0.75, n_descriptor=5), ConsistencyParams(rounds=3, n_near=4),
              ConsistencyParams(max_orientation=0.2, n_descriptor=0),
              ConsistencyParams(max_geodesic=0.08, choice="margin")][case]
    s, t = _matcher_pairs(100 + case, [30, 40, 20, 35, 44, 25][case], [3, 10, 2, 6, 15, 0][case])
    for frames in ((frames_s, frames_t), (None, None)):
        _equal(refine_pairs(geo_s, geo_t, *frames, desc_s, desc_t, s, t, params, scale=1.7),
               ref_refine(geo_s, geo_t, *frames, desc_s, desc_t, s, t, params, scale=1.7))


def test_a_kernel_that_fails_to_compile_falls_back_to_numpy(pair, monkeypatch):
    geo_s, geo_t, frames_s, frames_t, desc_s, desc_t = pair
    monkeypatch.setattr(compiled, "_ready", [])
    for name in compiled._KERNELS:  # restored afterwards, whatever available() wraps them into
        monkeypatch.setattr(compiled, name, getattr(compiled, name))

    def broken() -> None:
        raise RuntimeError("no LLVM today")

    monkeypatch.setattr(compiled, "_warm", broken)
    assert not compiled.available()
    s, t = _matcher_pairs(3, 30, 4)
    _equal(refine_pairs(geo_s, geo_t, frames_s, frames_t, desc_s, desc_t, s, t, ConsistencyParams()),
           ref_refine(geo_s, geo_t, frames_s, frames_t, desc_s, desc_t, s, t, ConsistencyParams()))


@pytest.mark.parametrize("p", [1, 2, 7, 8, 9, 15, 16, 28, 45, 60, 64, 100, 127, 128])
def test_fused_means_are_numpys(p):
    """issue 13, seventh part: the means of the anchor / orientation costs and of the re-matching
    without their (n, m, p) temporaries, in numpy's pairwise order, to the bit (NaN where NaN)."""
    if not compiled.available():
        pytest.skip("numba not available")
    rng = np.random.default_rng(p)
    x = rng.normal(size=(5, p)) * 10.0 ** rng.uniform(-4, 4, size=(5, p))
    y = rng.normal(size=(6, p))
    x[3, p // 2] = np.nan
    _equal([compiled.mean_abs_diff(x, y)], [np.abs(x[:, None, :] - y[None, :, :]).mean(axis=2)])
    tab_s, tab_t = rng.normal(size=(9, 9, 9)), rng.normal(size=(9, 9, 9))
    rows, cols = rng.integers(0, 9, 4), rng.integers(0, 9, 5)
    p1, p2, q1, q2 = (rng.integers(0, 9, (4, p)) for _ in range(4))
    full = np.ascontiguousarray(compiled.rematch_orientation(tab_s, tab_t, rows, cols, p1, p2, q1, q2))
    _equal([compiled.rematch_mean(tab_s, tab_t, rows, cols, p1, p2, q1, q2)], [full.mean(axis=2)])


def test_anchor_and_orientation_costs_are_the_same_with_and_without_numba(pair, monkeypatch):
    """The leaf IQPs' anchor and orientation costs: compiled means (rows up to PAIRWISE_BLOCK) and
    numpy's (longer rows, or no numba) give the same bits."""
    from hiercorr import matching

    geo_s, geo_t, frames_s, frames_t, *_ = pair
    tables = (triple_table(*frames_s), triple_table(*frames_t))
    rows, cols, anchors = np.arange(0, 12), np.arange(5, 25), np.arange(20, 40)

    def costs():
        return [matching.anchor_costs(geo_s, geo_t, rows, cols, anchors, anchors, 0.7),
                matching._orientation_costs(tables, rows, cols, anchors[:9], anchors[:9], 0.3)]

    fused = costs()
    monkeypatch.setattr(compiled, "PAIRWISE_BLOCK", 0)  # every mean by numpy, as before
    _equal(fused, costs())


@pytest.mark.parametrize("n_near", [2, 3, 8, 16, 17])
def test_rematch_costs_with_ties_and_repeats(n_near, monkeypatch):
    """rematch_costs with the compiled means against numpy, where the rounded distances tie
    (integers) and anchors repeat (numpy's stable lexsort decides the nearest ones)."""
    if not compiled.available():
        pytest.skip("numba not available")
    rng = np.random.default_rng(n_near)
    k = 30
    geo_s = rng.integers(0, 4, (k, k)).astype(float)
    geo_t = rng.integers(0, 4, (k, k)).astype(float)
    tables = (rng.normal(size=(k, k, k)), rng.normal(size=(k, k, k)))
    anchors_s = np.concatenate([rng.choice(k, 12, replace=False), [3, 3]])
    anchors_t = rng.integers(0, k, anchors_s.size)
    rows, cols = np.arange(0, 10), np.arange(5, 20)
    frames = (np.zeros((k, k, 3)), np.zeros((k, 3)))  # not read: the tables are given
    fused = rematch_costs(geo_s, geo_t, frames, frames, rows, cols, anchors_s, anchors_t, n_near, triples=tables)
    monkeypatch.setattr(consistency, "_compiled", lambda: False)
    _equal(fused, rematch_costs(geo_s, geo_t, frames, frames, rows, cols, anchors_s, anchors_t, n_near,
                                triples=tables))


@pytest.mark.parametrize("d", [0, 1, 7, 8, 16, 100, 101, 128])
def test_row_distances_are_numpys_norms(d):
    """The step's descriptor distances: numpy's norm (sqrt of the pairwise sum of squares), to the bit."""
    if not compiled.available():
        pytest.skip("numba not available")
    rng = np.random.default_rng(d)
    x, y = rng.normal(size=(7, d)) * 10.0 ** rng.uniform(-3, 3, size=(7, d)), rng.normal(size=(9, d))
    if d:
        x[2, 0], y[4, d - 1] = np.nan, np.inf
    _equal([compiled.row_distances(x, y)], [np.linalg.norm(x[:, None, :] - y[None, :, :], axis=2)])


@pytest.mark.skipif(not compiled.available(), reason="numba not available")
@pytest.mark.parametrize("quantile", [0.5, 0.8])
def test_consensus_reads_each_triple_once_or_row_by_row_alike(pair, quantile):
    """Up to ONCE_UP_TO pairs the consensus reads each triple once for its three pairs; above,
    row by row: on exactly antisymmetric tables the same numbers (a NaN row too)."""
    geo_s, geo_t, frames_s, frames_t, *_ = pair
    tab_s, tab_t = triple_table(*frames_s), triple_table(*frames_t)
    assert compiled.ONCE_UP_TO >= 100  # a whole 100-keypoint match takes the fast path
    for m in (3, 17, K):
        s, t = _matcher_pairs(m, m, m // 4)
        s, t = s.astype(np.int64), t.astype(np.int64)
        once = compiled._consensus(geo_s, geo_t, tab_s, tab_t, s, t, quantile, True, 10_000)
        rows = compiled._consensus(geo_s, geo_t, tab_s, tab_t, s, t, quantile, True, 0)
        _equal(once, rows)
    broken = tab_t.copy()
    a, b, c = t[1], t[2], t[3]
    for i, j, k in ((a, b, c), (b, c, a), (c, a, b), (a, c, b), (c, b, a), (b, a, c)):
        broken[i, j, k] = np.nan  # a broken triple, in every ordering
    geo, ori = compiled._consensus(geo_s, geo_t, tab_s, broken, s, t, quantile, True, 10_000)
    assert np.isnan(ori[[1, 2, 3]]).all() and not np.isnan(np.delete(ori, [1, 2, 3])).any()
    _equal(compiled._consensus(geo_s, geo_t, tab_s, broken, s, t, quantile, True, 10_000),
           compiled._consensus(geo_s, geo_t, tab_s, broken, s, t, quantile, True, 0))
