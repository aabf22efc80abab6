"""Tests of the built-in clusterers (hiercorr.plugins.clustering)."""

from __future__ import annotations

import numpy as np
import pluggy
import pytest

from hiercorr import hookspecs
from hiercorr.errors import ConfigError, InvalidInputError
from hiercorr.plugins import clustering
from hiercorr.plugins.clustering import (
    AdaptiveMedoid,
    KMedoids,
    adaptive_thresholds,
    farthest_order,
    kmedoids_clustering,
    medoid,
    silhouette_score,
)
from hiercorr.protocols import Clusterer
from hiercorr.registry import Registry


def pairwise(points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points[:, None] - points[None], axis=-1)


def groups(centers: list[tuple[float, float]], sizes: list[int], spread: float,
           seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points in tight groups on a plane; returns (distances, true group label)."""
    rng = np.random.default_rng(seed)
    pts, lab = [], []
    for g, (c, n) in enumerate(zip(centers, sizes)):
        pts.append(np.asarray(c) + rng.uniform(-spread, spread, size=(n, 2)))
        lab += [g] * n
    return pairwise(np.vstack(pts)), np.asarray(lab)


def as_partition(clusters: list[np.ndarray]) -> set[frozenset[int]]:
    return {frozenset(c.tolist()) for c in clusters}


def check_output(clusters: list[np.ndarray], k: int) -> None:
    seen = np.zeros(k, dtype=bool)
    for c in clusters:
        assert c.dtype == np.int64 and c.ndim == 1 and c.size > 0
        assert np.all(np.diff(c) > 0)                       # sorted, no repeats
        assert not seen[c].any()
        seen[c] = True


# -- thresholds and helpers ------------------------------------------------------------------------
def test_thresholds_closed_form() -> None:
    assert adaptive_thresholds(1.0) == pytest.approx((0.4, 0.8))
    r, s = adaptive_thresholds(0.5)
    assert r == pytest.approx(0.4 * np.exp(-0.25 / 0.5)) and s == pytest.approx(2 * r)
    # the paper's lower end: R = 0.1 where exp(-(a-1)^2/0.5) = 1/4
    a = 1 - np.sqrt(0.5 * np.log(4))
    assert adaptive_thresholds(a)[0] == pytest.approx(0.1)
    assert adaptive_thresholds(0.3, r0=1.0, width=2.0, s_factor=3.0) == pytest.approx(
        (np.exp(-0.49 / 2), 3 * np.exp(-0.49 / 2)))


def test_medoid_eq6() -> None:
    x = np.array([0.0, 1.0, 2.0, 10.0])
    d = np.abs(x[:, None] - x[None])
    assert medoid(d, np.arange(4)) == 1                     # sums 13, 11, 11, 27: tie -> first
    assert medoid(d, np.array([2, 1, 0, 3])) == 2            # ... first as listed
    assert medoid(d, np.array([0, 1, 2])) == 1


def test_farthest_order_is_a_permutation_starting_at_the_periphery() -> None:
    x = np.array([0.0, 1.0, 2.0, 3.0, 10.0])
    order = farthest_order(np.abs(x[:, None] - x[None]))
    assert order.tolist()[:2] == [4, 0]
    assert sorted(order.tolist()) == list(range(5))


def test_silhouette_closed_form() -> None:
    x = np.array([0.0, 1.0, 10.0, 11.0])
    d = np.abs(x[:, None] - x[None])
    s = silhouette_score(d, np.array([0, 0, 1, 1]))
    assert s == pytest.approx(((10.5 - 1) / 10.5 + (9.5 - 1) / 9.5) / 2)
    # the singleton {0} scores 0; point 1: a = 9.5, b = 1; points 10, 11: a = 5, 5.5, b = 10, 11
    assert silhouette_score(d, np.array([0, 1, 1, 1])) == pytest.approx(
        (0 + (1 - 9.5) / 9.5 + 0.5 + 0.5) / 4)


# -- adaptive medoid ---------------------------------------------------------------------------------
def test_three_separated_groups_give_three_clusters() -> None:
    d, lab = groups([(0, 0), (3, 0), (0, 3)], [20, 15, 12], spread=0.1)
    clusters = AdaptiveMedoid().cluster(d, 1.0)
    check_output(clusters, d.shape[0])
    assert as_partition(clusters) == {frozenset(np.flatnonzero(lab == g).tolist()) for g in range(3)}
    assert [c.size for c in clusters] == [20, 15, 12]       # largest first


def test_single_tight_group_is_one_cluster() -> None:
    d, _ = groups([(0, 0)], [40], spread=0.1)
    clusters = AdaptiveMedoid().cluster(d, 1.0)
    assert len(clusters) == 1 and clusters[0].size == 40


def test_small_groups_are_dropped() -> None:
    d, lab = groups([(0, 0), (3, 0), (0, 3)], [20, 15, 9], spread=0.1)
    clusters = AdaptiveMedoid(min_cluster_size=10).cluster(d, 1.0)
    assert as_partition(clusters) == {frozenset(np.flatnonzero(lab == g).tolist()) for g in range(2)}
    assert len(AdaptiveMedoid(min_cluster_size=5).cluster(d, 1.0)) == 3


def test_threshold_shrinks_with_area_ratio() -> None:
    # two groups 0.5 apart: at the root (R=0.4, S=0.8) the second group falls in the band
    # between R and S and is left out; in a small region (R~0.1, S~0.2) it is its own cluster
    d, lab = groups([(0, 0), (0.5, 0)], [15, 15], spread=0.02)
    assert len(AdaptiveMedoid().cluster(d, 1.0)) == 1
    small = AdaptiveMedoid().cluster(d, 0.2)
    assert as_partition(small) == {frozenset(np.flatnonzero(lab == g).tolist()) for g in range(2)}


def test_keypoints_between_r_and_s_are_unassigned() -> None:
    # a group and a lone point 0.6 away (R < 0.6 < S): the lone point joins no cluster
    x = np.r_[np.linspace(0.0, 0.1, 15), 0.6]
    d = np.abs(x[:, None] - x[None])
    clusters = AdaptiveMedoid(order="density").cluster(d, 1.0)
    assert as_partition(clusters) == {frozenset(range(15))}


@pytest.mark.parametrize("order", ["farthest", "density"])
def test_independent_of_keypoint_numbering(order: str) -> None:
    d, _ = groups([(0, 0), (2.0, 0), (1.0, 1.8), (2.0, 2.0)], [25, 20, 18, 15], spread=0.3, seed=4)
    base = AdaptiveMedoid(order=order).cluster(d, 1.0)
    perm = np.random.default_rng(1).permutation(d.shape[0])
    permuted = AdaptiveMedoid(order=order).cluster(d[np.ix_(perm, perm)], 1.0)
    assert len(base) >= 3
    # same clusters in the same order, once mapped back to the original numbering
    assert [sorted(perm[c].tolist()) for c in permuted] == [c.tolist() for c in base]


def test_deterministic_and_input_untouched() -> None:
    d, _ = groups([(0, 0), (2, 0)], [30, 30], spread=0.4, seed=2)
    before = d.copy()
    a = AdaptiveMedoid().cluster(d, 0.9)
    b = AdaptiveMedoid().cluster(d, 0.9)
    np.testing.assert_array_equal(d, before)
    assert [x.tolist() for x in a] == [x.tolist() for x in b]


def test_drop_each_pass_changes_the_clusters() -> None:
    # a small group beside a large one: kept between passes (the default), its medoid pulls in a
    # point of the large group that is then lost with it at the end; dropped after every pass, the
    # large group keeps all its points. (seed 26: the first seed where the two differ)
    rng = np.random.default_rng(26)
    pts = np.concatenate([rng.normal((0, 0), 0.1, (20, 2)), rng.normal((0.6, 0.15), 0.05, (3, 2)),
                          rng.normal((3, 0), 0.1, (15, 2))])
    d = pairwise(pts)
    each = AdaptiveMedoid(drop_each_pass=True).cluster(d, 1.0)
    end = AdaptiveMedoid(drop_each_pass=False).cluster(d, 1.0)
    check_output(each, d.shape[0])
    check_output(end, d.shape[0])
    assert as_partition(each) != as_partition(end)
    assert as_partition(each) == {frozenset(range(20)), frozenset(range(23, 38))}
    assert sorted(c.size for c in end) == [15, 19]


def test_empty_input() -> None:
    assert AdaptiveMedoid().cluster(np.zeros((0, 0)), 1.0) == []
    assert KMedoids().cluster(np.zeros((0, 0)), 1.0) == []


# -- k-medoids ---------------------------------------------------------------------------------------
def test_kmedoids_picks_three_by_silhouette() -> None:
    d, lab = groups([(0, 0), (3, 0), (0, 3)], [20, 15, 12], spread=0.2)
    clusters = KMedoids().cluster(d, 1.0)
    check_output(clusters, d.shape[0])
    assert as_partition(clusters) == {frozenset(np.flatnonzero(lab == g).tolist()) for g in range(3)}


def test_kmedoids_fixed_count_and_min_size() -> None:
    d, lab = groups([(0, 0), (3, 0), (0, 3)], [20, 15, 5], spread=0.2)
    assert len(KMedoids(n_clusters=2, min_cluster_size=1).cluster(d, 1.0)) == 2
    clusters = KMedoids().cluster(d, 1.0)
    assert all(c.size >= 10 for c in clusters)


def test_kmedoids_converges_to_fixed_point() -> None:
    d, _ = groups([(0, 0), (1, 0), (2, 0)], [10, 10, 10], spread=0.45, seed=7)
    labels, meds = kmedoids_clustering(d, 3)
    np.testing.assert_array_equal(labels, np.argmin(d[:, meds], axis=1))
    for c in range(3):
        assert meds[c] == medoid(d, np.flatnonzero(labels == c))


# -- validation and registration ----------------------------------------------------------------------
@pytest.mark.parametrize("cls, params, match", [
    (AdaptiveMedoid, {"r0": 0.0}, "'r0' parameter of adaptive_medoid"),
    (AdaptiveMedoid, {"width": -1.0}, "'width'"),
    (AdaptiveMedoid, {"s_factor": 0.5}, "'s_factor'"),
    (AdaptiveMedoid, {"n_passes": 0}, "'n_passes'"),
    (AdaptiveMedoid, {"min_cluster_size": 0}, "'min_cluster_size'"),
    (AdaptiveMedoid, {"order": "random"}, "'order'"),
    (AdaptiveMedoid, {"drop_each_pass": 1}, "'drop_each_pass'"),
    (KMedoids, {"n_clusters": 0}, "'n_clusters' parameter of kmedoids"),
    (KMedoids, {"max_clusters": 1}, "'max_clusters'"),
    (KMedoids, {"min_cluster_size": 0}, "'min_cluster_size'"),
    (KMedoids, {"max_iter": 0}, "'max_iter'"),
])
def test_bad_parameters(cls: type, params: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        cls(**params)


@pytest.mark.parametrize("cls", [AdaptiveMedoid, KMedoids])
@pytest.mark.parametrize("d, ratio, match", [
    (np.zeros((3, 2)), 1.0, "square"),
    (np.array([[0.0, np.inf], [np.inf, 0.0]]), 1.0, "finite"),
    (np.array([[0.0, -1.0], [-1.0, 0.0]]), 1.0, "non-negative"),
    (np.array([[0.0, 1.0], [2.0, 0.0]]), 1.0, "symmetric"),
    (np.zeros((2, 2)), 0.0, "area_ratio"),
    (np.zeros((2, 2)), float("nan"), "area_ratio"),
])
def test_bad_inputs(cls: type, d: np.ndarray, ratio: float, match: str) -> None:
    with pytest.raises(InvalidInputError, match=match):
        cls().cluster(d, ratio)


def test_registered_through_the_hook() -> None:
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    pm.register(clustering, name="hiercorr.plugins.clustering")
    reg = Registry(pm)
    assert reg.available("clusterer") == ["adaptive_medoid", "kmedoids"]
    info = reg.get("clusterer", "adaptive_medoid")
    assert info.defaults()["r0"] == 0.4 and info.defaults()["min_cluster_size"] == 5
    assert all(p.doc for p in info.parameters())             # every parameter documented
    assert all(p.doc for p in reg.get("clusterer", "kmedoids").parameters())
    for name in reg.available("clusterer"):
        assert isinstance(reg.create("clusterer", name), Clusterer)
