"""The consistency step: consensus scores, seeds, re-matching and coverage, on a bumped sphere."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from hiercorr import consistency
from hiercorr.consistency import (
    DENSE_EIGEN_BELOW,
    ConsistencyParams,
    consistent_seeds,
    leading_eigenvector,
    pair_consensus,
    refine_pairs,
    rematch_costs,
    trusted_mask,
)
from hiercorr.errors import SolverError
from hiercorr.orientation import keypoint_frames, triple_orientation, triple_table

K = 40


@pytest.fixture(scope="module")
def shape():
    """Keypoints on a bumped unit sphere: geodesics (angles), frames, and random descriptors."""
    mesh = icosphere(3)
    rng = np.random.default_rng(5)
    v = mesh.vertices * (1.0 + 0.03 * rng.standard_normal(mesh.n_vertices))[:, None]
    kp = rng.choice(mesh.n_vertices, K, replace=False)
    u = mesh.vertices
    fields = np.arccos(np.clip(u[kp] @ u.T, -1.0, 1.0)) / np.sqrt(4 * np.pi)  # unit-area units
    frames = keypoint_frames(v, mesh.faces, fields, kp, 0.05)
    geo = fields[:, kp]
    desc = rng.normal(size=(K, 8))
    return geo, frames, desc, v, mesh.faces, kp, fields


def _mirror_frames(shape):
    geo, frames, desc, v, f, kp, fields = shape
    return keypoint_frames(v * np.array([-1.0, 1.0, 1.0]), f, fields, kp, 0.05)


def test_consensus_flags_the_wrong_pairs(shape):
    geo, frames, *_ = shape
    s = np.arange(K)
    t = s.copy()
    t[[3, 17]] = t[[17, 3]]  # two pairs swapped
    g, o = pair_consensus(geo, geo, frames, frames, s, t)
    assert g.shape == o.shape == (K,)
    bad = np.zeros(K, dtype=bool)
    bad[[3, 17]] = True
    assert g[bad].min() > g[~bad].max()
    assert o[bad].min() > o[~bad].max()
    assert not trusted_mask(g, o, ConsistencyParams(max_geodesic=0.02, max_orientation=0.3))[bad].any()


def test_orientation_consensus_sees_a_mirror_image(shape):
    geo, frames, *_ = shape
    mirror = _mirror_frames(shape)
    s = np.arange(K)
    _, o_direct = pair_consensus(geo, geo, frames, frames, s, s)
    _, o_mirror = pair_consensus(geo, geo, frames, mirror, s, s)
    g, _ = pair_consensus(geo, geo, frames, mirror, s, s)
    np.testing.assert_allclose(g, 0.0, atol=1e-12)  # geodesics are blind to it ...
    assert o_mirror.min() > 3 * o_direct.max()  # ... orientation is not


@pytest.mark.parametrize("seeds", [True, False])
def test_refine_drops_gross_pairs_and_covers_every_keypoint(shape, seeds):
    geo, frames, desc, *_ = shape
    rng = np.random.default_rng(1)
    s = rng.choice(K, 25, replace=False)  # a matcher that found 25 of 40 ...
    t = s.copy()
    wrong = s[:4]
    t[:4] = np.roll(wrong, 1)  # ... 4 of them wrong
    out_s, out_t, kept, cost = refine_pairs(geo, geo, frames, frames, desc, desc, s, t,
                                            ConsistencyParams(max_geodesic=0.02, seeds=seeds))
    np.testing.assert_array_equal(out_t, out_s)  # every pair right
    assert out_s.size == K  # every keypoint covered
    n = int(kept.sum())
    assert kept[:n].all() and not kept[n:].any()  # the matcher's pairs first ...
    assert n == 21 if not seeds else n >= 15  # (seeds may pick some of them up as new pairs)
    assert set(out_s[kept].tolist()) <= set(s[4:].tolist())  # ... only its right ones
    order = {v: i for i, v in enumerate(s.tolist())}
    assert np.all(np.diff([order[x] for x in out_s[kept].tolist()]) > 0)  # in its order
    assert cost.shape == (K,) and np.all(cost[kept] == 0)


def test_seeds_recover_from_a_mostly_wrong_matcher(shape):
    geo, frames, desc, *_ = shape
    rng = np.random.default_rng(2)
    s = np.arange(K)
    t = rng.permutation(K)  # a matcher that got (nearly) everything wrong
    out_s, out_t, _, _ = refine_pairs(geo, geo, frames, frames, desc, desc, s, t,
                                      ConsistencyParams(max_geodesic=0.02))
    assert out_s.size >= 0.9 * K
    assert np.mean(out_s == out_t) >= 0.95


def test_assignment_seeds_reach_what_the_matcher_cannot(shape):
    """Twenty-first session: with the seed candidates limited to the matcher's pairs
    (``n_descriptor = 0``) a wrong matcher's seed set stays among its mistakes; the second seed
    search, around the descriptors' own assignment, grows the right answer, which the margins
    prefer."""
    geo, frames, desc, *_ = shape
    s = np.arange(K)
    t = np.random.default_rng(3).permutation(K)  # a matcher that got (nearly) everything wrong
    before = ConsistencyParams(max_geodesic=0.02, n_descriptor=0, assignment_seeds=False)
    out_s, out_t, _, _ = refine_pairs(geo, geo, frames, frames, desc, desc, s, t, before)
    assert np.mean(out_s == out_t) < 0.5
    out_s, out_t, kept, _ = refine_pairs(geo, geo, frames, frames, desc, desc, s, t,
                                         ConsistencyParams(max_geodesic=0.02, n_descriptor=0))
    np.testing.assert_array_equal(out_s, out_t)
    assert out_s.size == K
    assert set(out_s[kept].tolist()) == set(np.flatnonzero(s == t).tolist())  # the matcher's right pairs first
    without_seeds = ConsistencyParams(max_geodesic=0.02, n_descriptor=0, seeds=False)  # nothing to search around
    a = refine_pairs(geo, geo, frames, frames, desc, desc, s, t, without_seeds)
    b = refine_pairs(geo, geo, frames, frames, desc, desc, s, t,
                     ConsistencyParams(max_geodesic=0.02, n_descriptor=0, seeds=False, assignment_seeds=False))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_seed_set_prefers_the_orientation_keeping_answer(shape):
    geo, frames, *_ = shape
    s = np.arange(K)
    seeds_s, seeds_t = consistent_seeds(geo, geo, frames, _mirror_frames(shape), s, s, np.ones(K), 0.02)
    assert seeds_s.size == 0  # the only candidate set is a mirror image: nothing is trusted
    seeds_s, seeds_t = consistent_seeds(geo, geo, frames, frames, s, s, np.ones(K), 0.02)
    assert seeds_s.size == K


def test_without_frames_only_geodesics_are_used(shape):
    geo, _, desc, *_ = shape
    s = np.arange(K)
    g, o = pair_consensus(geo, geo, None, None, s, s)
    np.testing.assert_array_equal(o, 0.0)
    out_s, out_t, kept, _ = refine_pairs(geo, geo, None, None, desc, desc, s[:30], s[:30], ConsistencyParams())
    np.testing.assert_array_equal(out_s, out_t)
    assert out_s.size == K and kept.sum() == 30


def test_a_grown_answer_scores_each_pair_by_its_margins(shape):
    """issue 11, ninth part: a right answer on exact geodesics scores 2 a pair (no distortion in
    either tolerance); on noisy geodesics each pair scores its consensus margins."""
    geo, frames, desc, *_ = shape
    params = ConsistencyParams(max_geodesic=0.05)
    s = np.arange(K)
    dd = consistency._descriptor_distances(desc, desc, 1.0)
    tab = triple_table(*frames)
    out = consistency._grow(geo, geo, frames, frames, dd, s, s, s, s, params, (tab, tab))
    assert out is not None and out[0].size == K
    assert out[4] == pytest.approx(2.0 * K, abs=1e-9)
    noise = np.random.default_rng(4).uniform(0.0, 0.01, geo.shape)
    noise = (noise + noise.T) / 2
    np.fill_diagonal(noise, 0.0)
    out = consistency._grow(geo, geo + noise, frames, frames, dd, s, s, s, s, params, (tab, tab))
    assert out is not None and out[0].size == K and out[2].all()  # every pair trusted, none re-matched
    g, o = pair_consensus(geo, geo + noise, frames, frames, s, s, triples=(tab, tab))
    assert 0 < out[4] < 2.0 * K
    assert out[4] == pytest.approx(float(np.sum(1 - g / 0.05) + np.sum(1 - o / 0.3)), rel=1e-12)


def test_the_choice_between_hypotheses():
    """"margin" (the default) keeps the answer whose pairs fit better though it is smaller; "size" the larger."""
    pairs = np.arange(30)

    def grown(n: int, score: float) -> consistency.Grown:
        return pairs[:n], pairs[:n], np.ones(n, dtype=bool), np.zeros(n), score

    big_loose, small_tight = grown(30, 31.0), grown(28, 50.0)
    geo = np.zeros((30, 30))
    margin = ConsistencyParams(choice="margin")
    pick = consistency._choose(geo, geo, None, None, [big_loose, small_tight], margin, None)
    assert pick is small_tight
    assert consistency._choose(geo, geo, None, None, [big_loose, small_tight], ConsistencyParams(), None) \
        is small_tight  # "margin" is the default
    pick = consistency._choose(geo, geo, None, None, [big_loose, small_tight], ConsistencyParams(choice="size"), None)
    assert pick is big_loose
    twin = grown(28, 50.0)
    assert consistency._choose(geo, geo, None, None, [small_tight, twin], margin, None) is small_tight
    with pytest.raises(SolverError, match="choice must be one of size, margin, got 'best'"):
        ConsistencyParams(choice="best")


def test_bad_pairs_are_errors(shape):
    geo, frames, *_ = shape
    with pytest.raises(SolverError, match="same length"):
        pair_consensus(geo, geo, frames, frames, [0, 1], [0])
    with pytest.raises(SolverError, match="within the keypoints"):
        pair_consensus(geo, geo, frames, frames, [0, K], [0, 1])


@pytest.mark.parametrize("size", [DENSE_EIGEN_BELOW - 10, DENSE_EIGEN_BELOW + 40])
def test_leading_eigenvector_is_the_perron_vector(size):
    rng = np.random.default_rng(size)
    a = rng.random((size, size))
    a = a + a.T
    vec = leading_eigenvector(a)
    w, v = np.linalg.eigh(a)
    np.testing.assert_allclose(np.abs(vec), np.abs(v[:, -1]), atol=1e-10)
    np.testing.assert_allclose(a @ vec, w[-1] * vec, atol=1e-8)


def test_consensus_from_tables_is_the_loop_over_triangles(shape):
    """The vectorised orientation consensus equals its definition, pair by pair."""
    geo, frames, *_ = shape
    rng = np.random.default_rng(2)
    s = rng.permutation(K)[:12]
    t = np.where(rng.random(12) < 0.7, s, rng.permutation(K)[:12])
    _, ori = pair_consensus(geo, geo, frames, frames, s, t, 0.5)
    _, ori_tab = pair_consensus(geo, geo, frames, frames, s, t, 0.5, triples=(triple_table(*frames),) * 2)
    i1, i2 = np.triu_indices(12, k=1)
    for k in range(12):
        sel = (i1 != k) & (i2 != k)
        ts = triple_orientation(*frames, s[k], s[i1[sel]], s[i2[sel]])
        tt = triple_orientation(*frames, t[k], t[i1[sel]], t[i2[sel]])
        assert ori[k] == pytest.approx(float(np.median(np.abs(ts - tt))), abs=1e-12)
    np.testing.assert_allclose(ori_tab, ori, atol=1e-12)
    assert ori[s == t].max() < ori[s != t].max()  # the wrong pairs disagree more


def test_rematch_orientation_from_tables(shape):
    geo, frames, *_ = shape
    rows, cols = np.arange(5), np.arange(5, 15)
    anchors = np.arange(20, 30)
    g0, o0 = rematch_costs(geo, geo, frames, frames, rows, cols, anchors, anchors, 4)
    g1, o1 = rematch_costs(geo, geo, frames, frames, rows, cols, anchors, anchors, 4,
                           triples=(triple_table(*frames),) * 2)
    np.testing.assert_allclose(o1, o0, atol=1e-12)
    i, j, k = rows[0], anchors[0], anchors[1]
    assert o0.shape == (5, 10) and np.all(o0 >= 0)
    assert triple_table(*frames)[i, j, k] == pytest.approx(float(triple_orientation(*frames, i, j, k)), abs=1e-12)
