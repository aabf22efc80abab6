"""Tests of the Eq. 10 / Eq. 13 builders, the recursion of Algorithm 2 and the matcher plugins."""

from __future__ import annotations

import importlib
import itertools
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from hiercorr import (
    ConfigError,
    DecompositionTree,
    Descriptors,
    IQPProblem,
    IQPSolution,
    Keypoints,
    Mesh,
    PreparedShape,
    SolverError,
    Spectrum,
    TreeNode,
    make_registry,
)
from hiercorr.matching import (
    MatchWeights,
    candidate_mask,
    descriptor_distances,
    descriptor_scale,
    internal_problem,
    leaf_problem,
    match_flat,
    match_trees,
    orientation_costs,
    pair_distortion,
    quadratic_weight,
    reference_pairs,
)
from hiercorr.protocols import Matcher
from hiercorr.registry import BUILTIN_MODULES


# -- a brute-force solver, independent of the solver plugins ------------------------------------
@dataclass(frozen=True)
class BruteForce:
    """Enumerates every injective assignment (tiny problems only)."""

    name: ClassVar[str] = "brute"
    status: str = "optimal"

    def solve(self, problem: IQPProblem) -> IQPSolution:
        n, m = problem.shape
        best, best_x = np.inf, None
        for x in itertools.permutations(range(m), n):
            if not problem.allowed[np.arange(n), list(x)].all():
                continue
            f = problem.objective(x)
            if f < best - 1e-12:
                best, best_x = f, x
        return IQPSolution(np.array(best_x), best, self.status, self.name, 0.0, "test")


def _registry():
    """A registry of the built-ins that import (other parts of the project are still being written)."""
    blocked = []
    for mod in BUILTIN_MODULES:
        try:
            importlib.import_module(mod)
        except Exception:
            blocked.append(mod)
    return make_registry(entry_points=False, blocked=blocked)


def _registry_solver(name: str):
    try:
        return _registry().create("iqp_solver", name)
    except Exception as exc:  # a solver module that is not there yet
        pytest.skip(f"iqp solver {name!r} unavailable: {exc}")


# -- synthetic shapes --------------------------------------------------------------------------
def _node(id_, parent, level, kps, geo, hks, children=(), child_medoids=(), area=0.3):
    kps = np.asarray(kps, dtype=np.int64)
    cd = geo[np.ix_(child_medoids, child_medoids)] if children else np.zeros((0, 0))
    return TreeNode(id=id_, parent=parent, level=level, keypoints=kps, medoid=int(kps[0]),
                    area=area, descriptor=hks[kps].mean(axis=0), center=np.zeros(3), radius=1.0,
                    children=tuple(children), child_distances=cd, patch_faces=np.zeros(0, np.int64))


def _shape(rng, clusters, points=None, areas=None):
    """Keypoints in well separated clusters; tree root -> one leaf per cluster."""
    k = sum(len(c) for c in clusters)
    if points is None:
        centres = rng.normal(size=(len(clusters), 3)) * 5
        points = np.zeros((k, 3))
        for ci, c in enumerate(clusters):
            points[c] = centres[ci] + rng.normal(size=(len(c), 3)) * 0.5
    geo = cdist(points, points)
    return points, geo


@dataclass
class Synthetic:
    geo: np.ndarray
    wks: np.ndarray
    hks: np.ndarray
    tree: DecompositionTree


def _build(geo, wks, hks, clusters, areas):
    k = geo.shape[0]
    kids = []
    for ci, c in enumerate(clusters):
        kids.append(_node(ci + 1, 0, 1, c, geo, hks, area=areas[ci]))
    root = _node(0, -1, 0, np.arange(k), geo, hks, children=range(1, len(clusters) + 1),
                 child_medoids=[int(np.asarray(c)[0]) for c in clusters], area=1.0)
    return Synthetic(geo, wks, hks, DecompositionTree((root, *kids)))


def permuted_pair(seed=0, sizes=(4, 3, 4)):
    """A source and a target that is the source with keypoints and children permuted."""
    rng = np.random.default_rng(seed)
    k = sum(sizes)
    starts = np.cumsum((0,) + sizes)
    clusters = [np.arange(starts[i], starts[i + 1]) for i in range(len(sizes))]
    _, geo = _shape(rng, clusters)
    wks = rng.normal(size=(k, 6))
    hks = rng.normal(size=(k, 5))
    areas = [0.2, 0.35, 0.45][: len(sizes)]
    src = _build(geo, wks, hks, clusters, areas)
    perm = rng.permutation(k)           # target keypoint perm[i] is source keypoint i
    inv = np.argsort(perm)              # source keypoint of target keypoint j
    geo_t = geo[np.ix_(inv, inv)]
    order = rng.permutation(len(sizes))  # children in another order
    clusters_t = [np.sort(perm[clusters[c]]) for c in order]
    # the medoid (first keypoint) must be the same physical point on both sides
    clusters_t = [np.concatenate([[perm[clusters[c][0]]], np.setdiff1d(ct, [perm[clusters[c][0]]])])
                  for c, ct in zip(order, clusters_t)]
    tgt = _build(geo_t, wks[inv], hks[inv], clusters_t, [areas[c] for c in order])
    return src, tgt, perm


W = MatchWeights(alpha=1.0, beta=1.0, gamma=1.0, leaf_alpha=1.0, leaf_beta=1.0, n_candidates=None)


# -- builders ----------------------------------------------------------------------------------
def test_descriptor_distances_and_scale_by_hand():
    a = np.array([[0.0, 0.0], [3.0, 4.0]])
    b = np.array([[0.0, 0.0], [0.0, 1.0], [6.0, 8.0]])
    d = descriptor_distances(a, b)
    np.testing.assert_allclose(d, [[0, 1, 10], [5, np.sqrt(18), 5]])
    assert descriptor_scale(a, b) == pytest.approx(np.median(d))
    assert descriptor_scale(np.zeros((2, 2)), np.zeros((3, 2))) == 1.0  # no spread: no rescale
    with pytest.raises(SolverError, match="same d"):
        descriptor_distances(a, np.zeros((2, 3)))


def test_quadratic_weight():
    assert quadratic_weight(2.0, 5) == pytest.approx(0.5)
    assert quadratic_weight(2.0, 1) == 2.0
    assert quadratic_weight(2.0, 2) == 2.0


def test_internal_problem_matches_eq10_by_hand():
    region_r = np.array([[0.0, 0.0], [1.0, 0.0]])
    region_c = np.array([[0.0, 0.0], [0.0, 2.0], [1.0, 0.0]])
    area_r = np.array([0.5, 0.2])
    area_c = np.array([0.1, 0.5, 0.3])
    dr = np.array([[0.0, 0.7], [0.7, 0.0]])
    dc = np.array([[0.0, 0.7, 0.2], [0.7, 0.0, 0.4], [0.2, 0.4, 0.0]])
    p = internal_problem(region_r, region_c, area_r, area_c, dr, dc, alpha=0.3, beta=2.0, gamma=10.0,
                         scale=2.0)
    feat = np.array([[0, 2, 1], [1, np.sqrt(5), 0]]) / 2.0
    area = np.array([[0.4, 0.0, 0.2], [0.1, 0.3, 0.1]])
    np.testing.assert_allclose(p.linear, 2.0 * feat + 10.0 * area)
    np.testing.assert_array_equal(p.dist_a, dr)
    np.testing.assert_array_equal(p.dist_b, dc)
    assert p.alpha == 0.3 and p.allowed.all()
    # F(x) for x = (0, 2): linear + alpha * 2 * |0.7 - 0.2|
    assert p.objective([0, 2]) == pytest.approx(p.linear[0, 0] + p.linear[1, 2] + 0.3 * 2 * 0.5)


def test_leaf_problem_matches_eq13_and_prunes():
    wr = np.array([[0.0], [1.0]])
    wc = np.array([[0.0], [1.0], [5.0]])
    gr = np.array([[0.0, 1.0], [1.0, 0.0]])
    gc = np.array([[0.0, 1.0, 3.0], [1.0, 0.0, 2.0], [3.0, 2.0, 0.0]])
    p = leaf_problem(wr, wc, gr, gc, alpha=0.5, beta=3.0, scale=1.0, n_candidates=1)
    np.testing.assert_allclose(p.linear, 3.0 * np.abs(wr - wc.T))
    np.testing.assert_array_equal(p.allowed, [[True, False, False], [False, True, False]])
    full = leaf_problem(wr, wc, gr, gc, alpha=0.5, beta=3.0)
    assert full.allowed.all()


def test_candidate_mask_stays_feasible_when_rows_share_favourites():
    # every row's single best column is 0: top-1 alone is infeasible, the LAP column rescues it
    c = np.array([[0.0, 1.0, 2.0, 9.0], [0.0, 2.0, 1.0, 9.0], [0.0, 5.0, 5.0, 1.0]])
    mask = candidate_mask(c, 1)
    assert mask[:, 0].all()
    big = np.where(mask, c, 1e9)
    r, cc = linear_sum_assignment(big)
    assert np.all(big[r, cc] < 1e9)
    assert candidate_mask(c, 10).all() and candidate_mask(c, None).all()
    assert mask.sum(axis=1).max() <= 2


def test_pair_distortion_by_hand():
    gs = np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 1.0], [2.0, 1.0, 0.0]])
    gt = np.array([[0.0, 1.0, 5.0], [1.0, 0.0, 1.0], [5.0, 1.0, 0.0]])
    d = pair_distortion(gs, gt, [0, 1, 2], [0, 1, 2])
    np.testing.assert_allclose(d, [np.median([0, 3]), 0.0, np.median([3, 0])])
    assert pair_distortion(gs, gt, [0], [0]).tolist() == [0.0]


# -- the recursion -----------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hierarchical_recovers_a_permutation(seed):
    src, tgt, perm = permuted_pair(seed)
    res = match_trees(src.tree, tgt.tree, src.geo, tgt.geo, src.wks, tgt.wks, src.hks, tgt.hks,
                      BruteForce().solve, W)
    pairs = res.pairs
    assert len(pairs) == src.geo.shape[0]
    np.testing.assert_array_equal(pairs.target, perm[pairs.source])
    assert set(pairs.level.tolist()) == {1}
    np.testing.assert_allclose(pairs.cost, 0.0, atol=1e-12)
    assert res.n_solves == 1 + 3  # root children, then one IQP per matched leaf pair
    assert res.solver_seconds >= 0 and res.warnings == ()


@pytest.mark.parametrize("solver_name", ["exact", "pulp"])
def test_hierarchical_with_registered_solvers(solver_name):
    solver = _registry_solver(solver_name)
    src, tgt, perm = permuted_pair(3)
    res = match_trees(src.tree, tgt.tree, src.geo, tgt.geo, src.wks, tgt.wks, src.hks, tgt.hks,
                      solver.solve, W)
    np.testing.assert_array_equal(res.pairs.target, perm[res.pairs.source])
    assert len(res.pairs) == src.geo.shape[0]


def test_flat_recovers_a_permutation_and_swaps_when_source_is_larger():
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(6, 3)) * 3
    geo_s = cdist(pts, pts)
    wks_s = rng.normal(size=(6, 4))
    keep = np.array([4, 0, 5, 2])          # target keypoint j is source keypoint keep[j]
    geo_t, wks_t = geo_s[np.ix_(keep, keep)], wks_s[keep]
    res = match_flat(geo_s, geo_t, wks_s, wks_t, BruteForce().solve, W)
    assert len(res.pairs) == 4 and res.n_solves == 1
    np.testing.assert_array_equal(keep[res.pairs.target], res.pairs.source)
    # and the other way round (source smaller): pairs still read (source, target)
    res2 = match_flat(geo_t, geo_s, wks_t, wks_s, BruteForce().solve, W)
    np.testing.assert_array_equal(keep[res2.pairs.source], res2.pairs.target)


def test_internal_swap_when_source_has_more_children():
    src, tgt, perm = permuted_pair(4, sizes=(4, 3, 4))
    # the target keeps only two of its three children (drop the last one and its keypoints)
    nodes = list(tgt.tree.nodes)
    root, kids = nodes[0], nodes[1:3]
    kps = np.concatenate([k.keypoints for k in kids])
    root2 = TreeNode(id=0, parent=-1, level=0, keypoints=kps, medoid=root.medoid, area=1.0,
                     descriptor=root.descriptor, center=root.center, radius=1.0, children=(1, 2),
                     child_distances=root.child_distances[:2, :2], patch_faces=root.patch_faces)
    tgt_tree = DecompositionTree((root2, *kids))
    res = match_trees(src.tree, tgt_tree, src.geo, tgt.geo, src.wks, tgt.wks, src.hks, tgt.hks,
                      BruteForce().solve, W)
    assert len(res.pairs) == kps.size
    np.testing.assert_array_equal(res.pairs.target, perm[res.pairs.source])
    assert set(res.pairs.target.tolist()) == set(kps.tolist())


def test_leaf_against_internal_node_uses_all_its_keypoints():
    src, tgt, perm = permuted_pair(6, sizes=(3, 3))
    k = src.geo.shape[0]
    # the target's root is a leaf: one Eq. 13 problem over all keypoints
    root = tgt.tree.root
    leaf_root = TreeNode(id=0, parent=-1, level=0, keypoints=root.keypoints, medoid=root.medoid,
                         area=1.0, descriptor=root.descriptor, center=root.center, radius=1.0,
                         children=(), child_distances=np.zeros((0, 0)), patch_faces=root.patch_faces)
    solver = _registry_solver("exact")
    res = match_trees(src.tree, DecompositionTree((leaf_root,)), src.geo, tgt.geo, src.wks, tgt.wks,
                      src.hks, tgt.hks, solver.solve, W)
    assert res.n_solves == 1 and len(res.pairs) == k
    np.testing.assert_array_equal(res.pairs.target, perm[res.pairs.source])
    assert set(res.pairs.level.tolist()) == {0}


def test_solver_warnings_are_collected():
    src, tgt, _ = permuted_pair(0)
    res = match_trees(src.tree, tgt.tree, src.geo, tgt.geo, src.wks, tgt.wks, src.hks, tgt.hks,
                      BruteForce(status="feasible").solve, W)
    assert len(res.warnings) == res.n_solves == 4
    assert "not solved to optimality" in res.warnings[0]


def test_infeasible_solver_answer_is_an_error():
    @dataclass(frozen=True)
    class Broken:
        name: ClassVar[str] = "broken"

        def solve(self, problem):
            return IQPSolution(np.zeros(problem.shape[0], np.int64), 0.0, "heuristic", "broken")

    src, tgt, _ = permuted_pair(0)
    with pytest.raises(SolverError, match="infeasible"):
        match_trees(src.tree, tgt.tree, src.geo, tgt.geo, src.wks, tgt.wks, src.hks, tgt.hks,
                    Broken().solve, W)


def test_mismatched_inputs_are_errors():
    src, tgt, _ = permuted_pair(0)
    with pytest.raises(SolverError, match="same"):
        match_trees(src.tree, tgt.tree, src.geo, tgt.geo, src.wks[:-1], tgt.wks, src.hks, tgt.hks,
                    BruteForce().solve, W)


def test_outlier_rule_drops_an_inconsistent_pair():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(5, 3))
    geo = cdist(pts, pts)
    wks = rng.normal(size=(5, 3))
    wks_t = wks.copy()
    # swap two far-apart target keypoints' descriptors: with alpha = 0 the match follows the
    # descriptors, so two pairs become geometrically wrong
    far = np.unravel_index(np.argmax(geo), geo.shape)
    wks_t[[far[0], far[1]]] = wks_t[[far[1], far[0]]]
    w0 = MatchWeights(alpha=0, beta=1, gamma=0, leaf_alpha=0.0, leaf_beta=1.0, n_candidates=None)
    plain = match_flat(geo, geo, wks, wks_t, BruteForce().solve, w0)
    assert len(plain.pairs) == 5
    w1 = MatchWeights(alpha=0, beta=1, gamma=0, leaf_alpha=0.0, leaf_beta=1.0, n_candidates=None,
                      max_distortion=1e-9)
    pruned = match_flat(geo, geo, wks, wks_t, BruteForce().solve, w1)
    assert len(pruned.pairs) < 5
    np.testing.assert_array_equal(pruned.pairs.source, pruned.pairs.target)


def test_inputs_are_not_mutated():
    src, tgt, _ = permuted_pair(2)
    geo = src.geo.copy()
    wks = src.wks.copy()
    match_trees(src.tree, tgt.tree, src.geo, tgt.geo, src.wks, tgt.wks, src.hks, tgt.hks,
                BruteForce().solve, W)
    np.testing.assert_array_equal(geo, src.geo)
    np.testing.assert_array_equal(wks, src.wks)


# -- the plugins -------------------------------------------------------------------------------
def _prepared(syn: Synthetic) -> PreparedShape:
    mesh = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    n = mesh.n_vertices
    k = syn.geo.shape[0]
    return PreparedShape(
        original=mesh, mesh=mesh, to_original=np.arange(n), scale=1.0,
        spectrum=Spectrum(np.zeros(1), np.zeros((n, 1)), np.ones(n)),
        keypoints=Keypoints(np.arange(k), np.zeros(k)), geodesics=syn.geo,
        region_descriptors=Descriptors(syn.hks, "hks", np.arange(syn.hks.shape[1], dtype=float)),
        point_descriptors=Descriptors(syn.wks, "wks", np.arange(syn.wks.shape[1], dtype=float)),
        tree=syn.tree, n_detected=k, config_digest="test", version="test")


@pytest.mark.parametrize("name", ["hierarchical", "flat"])
def test_matcher_plugins_are_registered_and_match(name):
    reg = _registry()
    assert name in reg.available("matcher")
    matcher = reg.create("matcher", name, {"n_candidates": 12})
    assert isinstance(matcher, Matcher)
    src, tgt, perm = permuted_pair(7, sizes=(3, 3))
    res = matcher.match(_prepared(src), _prepared(tgt), BruteForce())
    np.testing.assert_array_equal(res.pairs.target, perm[res.pairs.source])
    # every parameter is documented for the plugin reference
    info = reg.get("matcher", name)
    assert all(p.doc for p in info.parameters()), [p.name for p in info.parameters() if not p.doc]


@pytest.mark.parametrize("name,params,key", [
    ("hierarchical", {"alpha": -1.0}, "alpha"),
    ("hierarchical", {"gamma": float("nan")}, "gamma"),
    ("hierarchical", {"n_candidates": 0}, "n_candidates"),
    ("hierarchical", {"normalize_descriptors": 1}, "normalize_descriptors"),
    ("flat", {"leaf_beta": -2}, "leaf_beta"),
    ("flat", {"max_distortion": -0.1}, "max_distortion"),
    ("hierarchical", {"orientation_weight": -1.0}, "orientation_weight"),
    ("hierarchical", {"n_references": 0}, "n_references"),
    ("hierarchical", {"leaf_margin": -0.1}, "leaf_margin"),
    ("hierarchical", {"consistency": "yes"}, "consistency"),
    ("flat", {"trust_geodesic": -0.1}, "trust_geodesic"),
    ("flat", {"trust_orientation": float("nan")}, "trust_orientation"),
    ("flat", {"seed_search": 2}, "seed_search"),
    ("hierarchical", {"hypothesis_choice": "best"}, "hypothesis_choice"),
    ("flat", {"hypothesis_choice": None}, "hypothesis_choice"),
    ("hierarchical", {"assignment_seeds": "yes"}, "assignment_seeds"),
    ("flat", {"assignment_seeds": 1}, "assignment_seeds"),
])
def test_matcher_parameters_are_validated(name, params, key):
    reg = _registry()
    with pytest.raises(ConfigError, match=key):
        reg.create("matcher", name, params)


@pytest.mark.parametrize("name", ["hierarchical", "flat"])
def test_assignment_seeds_auto_follows_the_refiner(name):
    """Twenty-first session: "auto" is on where the matcher's pairs are the answer (no refiner, or
    the matcher on its own) and off before a refiner; true and false are kept as given."""
    from hiercorr.pipeline import Pipeline
    from hiercorr.plugins.matchers import consistency_params
    alone = _registry().create("matcher", name, {})
    assert alone.assignment_seeds == "auto" and consistency_params(alone).assignment_seeds is True

    def seeds(config):
        matcher = Pipeline({"matching": {"use": name, **config.pop("matching", {})}, **config}).plugin("matching")
        return matcher.assignment_seeds

    assert seeds({"refine": "none"}) is True
    assert seeds({}) is False  # the default refiner follows
    assert seeds({"matching": {"assignment_seeds": True}}) is True
    assert seeds({"refine": "none", "matching": {"assignment_seeds": False}}) is False
    # a part in partial mode: off under "auto" (the generated parts, docs/calibration.md), whichever
    # matcher [partial] part_matcher names, the configured one included
    for part_matcher in ("flat", "hierarchical"):
        pipe = Pipeline({"matching": {"use": name}, "refine": "none", "partial": {"part_matcher": part_matcher}})
        assert pipe._part_matcher.name == part_matcher and pipe._part_matcher.assignment_seeds is False
    pipe = Pipeline({"matching": {"use": name, "assignment_seeds": True}, "partial": {"part_matcher": name}})
    assert pipe._part_matcher.assignment_seeds is True  # an explicit value is kept


# -- issue 11: orientation terms ---------------------------------------------------------------
def test_reference_pairs_are_the_nearest_distinct_anchors():
    geo = np.array([[0, 1, 2, 3], [1, 0, 1, 2], [2, 1, 0, 1], [3, 2, 1, 0]], float)
    r, c = reference_pairs(geo, 0, [3, 1, 1, 2], [7, 5, 6, 4], 2)
    np.testing.assert_array_equal(r, [1, 2])
    np.testing.assert_array_equal(c, [5, 4])  # the first pair of a repeated anchor is kept


def test_orientation_costs_by_hand():
    # frames of three keypoints where T(0, 1, 2) = 1 on one shape and -1 on the other
    g = np.zeros((3, 3, 3))
    e = np.eye(3)
    for p, (a, b) in enumerate([(1, 2), (2, 0), (0, 1)]):
        g[p, a], g[p, b] = e[0], e[1]
    n = np.tile(e[2], (3, 1))
    flipped = (g, -n)
    cost = orientation_costs((g, n), flipped, [0], [0], [1, 2], [1, 2], 2.0)
    np.testing.assert_allclose(cost, [[2.0 * 2.0]])  # weight * |1 - (-1)|
    same = orientation_costs((g, n), (g, n), [0], [0], [1, 2], [1, 2], 2.0)
    np.testing.assert_allclose(same, [[0.0]])
    assert orientation_costs((g, n), (g, n), [0], [0], [1], [1], 2.0) is None  # one reference
    assert orientation_costs((g, n), (g, n), [0], [0], [1, 2], [1, 2], 0.0) is None


@pytest.fixture(scope="module")
def mirror_rotate_results():
    """The symmetric demo figure matched from a rotated copy and from a mirror-image copy."""
    from hiercorr.bench.demo import demo_pair
    from hiercorr.pipeline import Pipeline

    fast = {"preprocess": {"target_vertices": 3000}, "spectrum": {"n_eigenpairs": 40},
            "keypoints": {"n_points": 60}}
    target = demo_pair().target
    q = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # a quarter turn about z
    rotated = Mesh(target.vertices @ q.T + 3.0, target.faces)
    mirrored = Mesh(target.vertices * np.array([-1.0, 1.0, 1.0]), target.faces)
    pipe = Pipeline(fast)
    t = pipe.prepare(target)
    return target, {"default": {name: pipe.match(pipe.prepare(m), t).correspondences
                                for name, m in (("rotated", rotated), ("mirrored", mirrored))}}


def _offset(target, src_positions, corr):
    """Median distance (in sqrt(area) units) between a matched source point and its target."""
    d = np.linalg.norm(src_positions[corr.source] - target.vertices[corr.target], axis=1)
    return float(np.median(d)) / np.sqrt(target.area)


def test_a_rotated_copy_keeps_and_a_mirrored_copy_changes_the_answer(mirror_rotate_results):
    target, out = mirror_rotate_results
    rot, mir = out["default"]["rotated"], out["default"]["mirrored"]
    # the rotated copy is matched vertex to itself (ids kept)
    assert np.mean(rot.source == rot.target) > 0.9
    # the mirror-image copy of a left/right symmetric figure is matched orientation-consistently:
    # each point to the target point where it lies in space, not to its own id (the reflection)
    mirrored_positions = target.vertices * np.array([-1.0, 1.0, 1.0])
    assert _offset(target, mirrored_positions, mir) < 0.02
    assert np.mean(mir.source == mir.target) < 0.5
    assert len(mir) >= 0.6 * len(rot)


# -- issue 13: the leaf's target neighbourhood --------------------------------------------------
@pytest.mark.parametrize("margin, columns", [(0.0, 11), (1e9, 11), (2.0, None)])
def test_leaf_margin_keeps_the_matched_node_and_its_neighbourhood(margin, columns):
    src, tgt, perm = permuted_pair(3)
    solver = _registry_solver("exact")
    shapes = []

    def solve(problem):
        shapes.append(problem.shape)
        return solver.solve(problem)

    w = MatchWeights(alpha=1.0, beta=1.0, gamma=1.0, leaf_alpha=1.0, leaf_beta=1.0, n_candidates=None,
                     leaf_scope=1, leaf_margin=margin)
    res = match_trees(src.tree, tgt.tree, src.geo, tgt.geo, src.wks, tgt.wks, src.hks, tgt.hks, solve, w)
    np.testing.assert_array_equal(res.pairs.target, perm[res.pairs.source])
    leaf_cols = [m for _, m in shapes[1:]]  # the first IQP is the root's (Eq. 10)
    if columns is not None:  # the scope is the parent, the root: every target keypoint
        assert leaf_cols == [columns] * 3
    else:  # clusters ~5 apart, 0.5 wide: only the matched cluster is within 2 of itself
        assert sorted(leaf_cols) == [3, 4, 4]
