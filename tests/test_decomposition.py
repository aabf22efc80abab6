"""Tests of the decomposition tree (Algorithm 1) and of the smallest enclosing sphere."""

from __future__ import annotations

import itertools
import json
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from hiercorr.decomposition import build_tree, cluster_medoid, grow_patch
from hiercorr.errors import ConfigError, InvalidMeshError, PluginError
from hiercorr.mesh import Mesh
from hiercorr.miniball import circumsphere, smallest_enclosing_sphere
from hiercorr.plugins.clustering import AdaptiveMedoid, KMedoids
from hiercorr.tree import DecompositionTree

DATA = Path(os.environ.get("HIERCORR_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


# =================================================================================================
# smallest enclosing sphere
# =================================================================================================
def brute_force(points: np.ndarray) -> float:
    """Radius of the smallest ball over all 1-4 point supports that encloses every point."""
    best = np.inf
    for s in range(1, 5):
        for sub in itertools.combinations(range(len(points)), s):
            c, r = circumsphere(points[list(sub)])
            if np.all(np.linalg.norm(points - c, axis=1) <= r * (1 + 1e-9) + 1e-12):
                best = min(best, r)
    return best


@pytest.mark.parametrize("seed", range(12))
def test_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(int(rng.integers(2, 9)), 3)) * rng.uniform(0.1, 10)
    c, r = smallest_enclosing_sphere(pts)
    assert r == pytest.approx(brute_force(pts), rel=1e-9)
    assert np.all(np.linalg.norm(pts - c, axis=1) <= r * (1 + 1e-12))


def test_two_points() -> None:
    c, r = smallest_enclosing_sphere([[1.0, 2.0, 3.0], [3.0, 2.0, 3.0]])
    np.testing.assert_allclose(c, [2.0, 2.0, 3.0])
    assert r == pytest.approx(1.0)


def test_single_point_and_duplicates() -> None:
    c, r = smallest_enclosing_sphere([[1.0, 1.0, 1.0]] * 5)
    np.testing.assert_allclose(c, [1.0, 1.0, 1.0])
    assert r == 0.0


def test_regular_tetrahedron() -> None:
    a = 2.0
    pts = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * a / (2 * np.sqrt(2))
    pts += [0.3, -1.0, 5.0]
    c, r = smallest_enclosing_sphere(pts)
    np.testing.assert_allclose(c, [0.3, -1.0, 5.0], atol=1e-12)
    assert r == pytest.approx(a * np.sqrt(6) / 4)


def test_points_on_a_sphere() -> None:
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(200, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs = np.vstack([dirs, np.eye(3), -np.eye(3)])          # cover the whole sphere
    center = np.array([-2.0, 0.5, 7.0])
    c, r = smallest_enclosing_sphere(center + 3.0 * dirs)
    np.testing.assert_allclose(c, center, atol=1e-9)
    assert r == pytest.approx(3.0, rel=1e-9)


def test_interior_points_do_not_matter() -> None:
    rng = np.random.default_rng(5)
    cube = np.array(list(itertools.product([0.0, 1.0], repeat=3)))
    inner = rng.uniform(0.2, 0.8, size=(50, 3))
    c, r = smallest_enclosing_sphere(np.vstack([inner, cube]))
    np.testing.assert_allclose(c, [0.5, 0.5, 0.5], atol=1e-12)
    assert r == pytest.approx(np.sqrt(3) / 2)


def test_coplanar_and_collinear_sets() -> None:
    ring = np.c_[np.cos(np.linspace(0, 2 * np.pi, 30, endpoint=False)),
                 np.sin(np.linspace(0, 2 * np.pi, 30, endpoint=False)), np.zeros(30)]
    c, r = smallest_enclosing_sphere(ring * 2.0)
    np.testing.assert_allclose(c, 0.0, atol=1e-12)
    assert r == pytest.approx(2.0)
    line = np.c_[np.linspace(-1, 4, 20), np.zeros(20), np.zeros(20)]
    c, r = smallest_enclosing_sphere(line)
    np.testing.assert_allclose(c, [1.5, 0, 0], atol=1e-12)
    assert r == pytest.approx(2.5)


def test_order_independent_and_input_untouched() -> None:
    rng = np.random.default_rng(9)
    pts = rng.normal(size=(80, 3))
    before = pts.copy()
    c1, r1 = smallest_enclosing_sphere(pts)
    c2, r2 = smallest_enclosing_sphere(pts[rng.permutation(80)])
    np.testing.assert_array_equal(pts, before)
    np.testing.assert_allclose(c1, c2, atol=1e-12)
    assert r1 == pytest.approx(r2, rel=1e-12)
    c3, r3 = smallest_enclosing_sphere(pts)
    np.testing.assert_array_equal(c1, c3)                    # deterministic
    assert r1 == r3


@pytest.mark.parametrize("bad, match", [
    (np.zeros((0, 3)), "at least one point"),
    (np.zeros((4, 2)), r"shape \(p, 3\)"),
    (np.zeros(3), r"shape \(p, 3\)"),
    (np.array([[0.0, np.nan, 0.0]]), "finite"),
    ([["a", "b", "c"]], "numbers"),
])
def test_bad_input(bad: object, match: str) -> None:
    with pytest.raises(InvalidMeshError, match=match):
        smallest_enclosing_sphere(bad)


# =================================================================================================
# decomposition tree
# =================================================================================================
def grid_mesh(nx: int, ny: int, width: float, height: float) -> Mesh:
    """A flat triangulated rectangle [0, width] x [0, height] with nx x ny cells."""
    xs, ys = np.linspace(0, width, nx + 1), np.linspace(0, height, ny + 1)
    vx, vy = np.meshgrid(xs, ys, indexing="ij")
    verts = np.c_[vx.ravel(), vy.ravel(), np.zeros(vx.size)]
    idx = np.arange(vx.size).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return Mesh(verts, np.r_[np.c_[a, b, c], np.c_[a, c, d]])


def nearest_vertices(mesh: Mesh, points: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(mesh.vertices[None] - points[:, None], axis=-1)
    return np.unique(np.argmin(d, axis=1))


def euclidean(mesh: Mesh, kv: np.ndarray) -> np.ndarray:
    p = mesh.vertices[kv]
    return np.linalg.norm(p[:, None] - p[None], axis=-1)   # geodesics on a flat convex sheet


def check_invariants(tree: DecompositionTree, mesh: Mesh, k: int) -> None:
    """Structural invariants every tree must satisfy."""
    root = tree.root
    assert root.parent == -1 and root.level == 0 and root.area == 1.0
    np.testing.assert_array_equal(root.keypoints, np.arange(k))
    levels = [n.level for n in tree]
    assert levels == sorted(levels)                          # breadth-first order
    for n in tree:
        assert n.medoid in set(n.keypoints.tolist())
        assert 0.0 <= n.area <= 1.0 + 1e-12
        kids = tree.children(n)
        assert n.child_distances.shape == (len(kids), len(kids))
        if kids:
            np.testing.assert_allclose(n.child_distances, n.child_distances.T)
            np.testing.assert_allclose(np.diag(n.child_distances), 0.0)
        seen: set[int] = set()
        for c in kids:
            assert c.parent == n.id and c.level == n.level + 1
            kp = set(c.keypoints.tolist())
            assert kp <= set(n.keypoints.tolist())           # subset of the parent's
            assert not (kp & seen)                           # siblings disjoint
            seen |= kp
            assert c.area <= n.area + 1e-9
            assert set(c.patch_faces.tolist()) <= set(n.patch_faces.tolist())
            assert c.patch_faces.size and c.patch_faces.max() < mesh.n_faces
    for lvl, nodes in enumerate(tree.levels()):
        assert all(n.level == lvl for n in nodes)
    lines = tree.summary().splitlines()
    for n in tree:  # the summary says how many of an internal node's keypoints no child holds
        line = next(x for x in lines if x.startswith(f"  node {n.id:3d} "))
        held = set().union(*(set(c.keypoints.tolist()) for c in tree.children(n)))
        missing = 0 if n.is_leaf else n.keypoints.size - len(held)
        assert (f"({missing} keypoints in none of them)" in line) == (missing > 0), line
    again = DecompositionTree.from_dict(json.loads(json.dumps(tree.to_dict())))
    assert again.summary() == tree.summary()
    for a, b in zip(tree, again):
        np.testing.assert_array_equal(a.keypoints, b.keypoints)
        np.testing.assert_array_equal(a.patch_faces, b.patch_faces)
        np.testing.assert_allclose(a.child_distances, b.child_distances)
        np.testing.assert_allclose(a.descriptor, b.descriptor)


@pytest.fixture(scope="module")
def strip() -> Mesh:
    return grid_mesh(90, 10, 9.0, 1.0)                       # area 9, sqrt(area) 3


def three_groups(mesh: Mesh, seed: int = 0) -> tuple[np.ndarray, list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    groups = []
    for x in (0.5, 4.5, 8.5):
        pts = np.c_[rng.uniform(x - 0.35, x + 0.35, 40), rng.uniform(0.15, 0.85, 40), np.zeros(40)]
        groups.append(nearest_vertices(mesh, pts)[:15])
    return np.concatenate(groups), groups


def test_three_separated_groups_give_three_leaf_children(strip: Mesh) -> None:
    kv, groups = three_groups(strip)
    desc = np.repeat(np.arange(3.0), 15)[:, None] * [1.0, -1.0]
    tree = build_tree(strip, kv, euclidean(strip, kv), desc, AdaptiveMedoid())
    check_invariants(tree, strip, kv.size)
    kids = tree.children(tree.root)
    assert len(kids) == 3 and len(tree) == 4 and all(c.is_leaf for c in kids)
    got = sorted(tuple(sorted(kv[c.keypoints].tolist())) for c in kids)
    assert got == sorted(tuple(sorted(g.tolist())) for g in groups)
    for c in kids:
        g = int(kv[c.keypoints[0]] in groups[1]) + 2 * int(kv[c.keypoints[0]] in groups[2])
        np.testing.assert_allclose(c.descriptor, [g, -g])    # Eq. 7: mean of the cluster's
        # the patch covers the cluster and lies in its sphere (enlarged a little)
        fv = np.unique(strip.faces[c.patch_faces])
        assert np.linalg.norm(strip.vertices[fv] - c.center, axis=1).max() <= c.radius * 1.05 + 0.11
        assert c.area == pytest.approx(strip.face_areas[c.patch_faces].sum() / 9.0)
        assert 0.005 < c.area < 0.1
    # Eq. 8: medoid distances over sqrt(area); the groups' centres are 4 apart
    meds = [c.medoid for c in kids]
    np.testing.assert_allclose(tree.root.child_distances,
                               euclidean(strip, kv)[np.ix_(meds, meds)] / 3.0)
    assert tree.root.child_distances[tree.root.child_distances > 0].min() == pytest.approx(4 / 3, abs=0.15)


def test_single_tight_group_makes_the_root_a_leaf(strip: Mesh) -> None:
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(4.2, 4.8, 60), rng.uniform(0.2, 0.8, 60), np.zeros(60)]
    kv = nearest_vertices(strip, pts)[:30]
    tree = build_tree(strip, kv, euclidean(strip, kv), np.ones((30, 2)), AdaptiveMedoid())
    assert len(tree) == 1 and tree.root.is_leaf
    assert tree.root.patch_faces.size == strip.n_faces
    assert tree.root.medoid == cluster_medoid(euclidean(strip, kv), np.arange(30))


def test_leaf_area_and_max_depth_stop_the_recursion(strip: Mesh) -> None:
    kv, _ = three_groups(strip)
    g = euclidean(strip, kv)
    assert len(build_tree(strip, kv, g, np.ones((45, 1)), AdaptiveMedoid(), max_depth=0)) == 1
    assert len(build_tree(strip, kv, g, np.ones((45, 1)), AdaptiveMedoid(), leaf_area=1.0)) == 4
    deep = build_tree(strip, kv, g, np.ones((45, 1)), KMedoids(min_cluster_size=2), leaf_area=0.001,
                      max_depth=2)
    assert deep.depth == 2
    check_invariants(deep, strip, kv.size)


def test_dropped_keypoints_are_in_no_child(strip: Mesh) -> None:
    class Half:
        name = "half"

        def cluster(self, distances: np.ndarray, area_ratio: float) -> list[np.ndarray]:
            k = distances.shape[0]
            return [np.arange(0, k // 3), np.arange(k // 3, 2 * (k // 3))] if k > 20 else []

    kv, _ = three_groups(strip)
    tree = build_tree(strip, kv, euclidean(strip, kv), np.ones((45, 1)), Half())
    kids = tree.children(tree.root)
    assert [c.keypoints.size for c in kids] == [15, 15]
    assert set(np.concatenate([c.keypoints for c in kids]).tolist()) == set(range(30))
    check_invariants(tree, strip, kv.size)


def test_inputs_are_not_modified(strip: Mesh) -> None:
    kv, _ = three_groups(strip)
    g, desc = euclidean(strip, kv), np.random.default_rng(0).normal(size=(45, 4))
    copies = kv.copy(), g.copy(), desc.copy()
    build_tree(strip, kv, g, desc, AdaptiveMedoid())
    for a, b in zip((kv, g, desc), copies):
        np.testing.assert_array_equal(a, b)


def test_grow_patch_falls_back_when_the_sphere_cuts_the_path() -> None:
    # a U-shaped strip: the two arm tips are close in space, far along the surface
    full = grid_mesh(30, 30, 3.0, 3.0)
    keep = ~((full.vertices[:, 0] > 1.05) & (full.vertices[:, 0] < 1.95) & (full.vertices[:, 1] > 0.95))
    fkeep = keep[full.faces].all(axis=1)
    remap = np.cumsum(keep) - 1
    u = Mesh(full.vertices[keep], remap[full.faces[fkeep]])
    a = nearest_vertices(u, np.array([[0.5, 2.9, 0.0]]))[0]
    b = nearest_vertices(u, np.array([[2.5, 2.9, 0.0]]))[0]
    c, r = smallest_enclosing_sphere(u.vertices[[a, b]])
    verts, faces, mode = grow_patch(u, int(a), np.array([b]), c, r)
    assert mode == "mesh"                                    # restricted growth could not reach b
    assert b in set(verts.tolist()) and faces.size > 0
    verts2, _, mode2 = grow_patch(u, int(a), np.array([a]), c, r)
    assert mode2 == "sphere" and verts2.tolist() == [a]


@pytest.mark.parametrize("kwargs, match", [
    ({"leaf_area": 0.0}, "'leaf_area'"),
    ({"leaf_area": 1.5}, "'leaf_area'"),
    ({"max_depth": -1}, "'max_depth'"),
    ({"sphere_margin": -0.1}, "'sphere_margin'"),
])
def test_bad_parameters(strip: Mesh, kwargs: dict, match: str) -> None:
    kv, _ = three_groups(strip)
    with pytest.raises(ConfigError, match=match):
        build_tree(strip, kv, euclidean(strip, kv), np.ones((45, 1)), AdaptiveMedoid(), **kwargs)


def test_bad_arrays(strip: Mesh) -> None:
    kv, _ = three_groups(strip)
    g, desc = euclidean(strip, kv), np.ones((45, 2))
    cases = [
        ((kv.astype(float), g, desc), "integer"),
        ((np.zeros(0, np.int64), g, desc), "non-empty"),
        ((kv + strip.n_vertices, g, desc), "must lie in"),
        ((kv, g[:-1], desc), r"shape \(45, 45\)"),
        ((kv, np.where(g > 1, np.inf, g), desc), "finite"),
        ((kv, g + np.triu(g), desc), "symmetric"),
        ((kv, g, desc[:-1]), r"shape \(45, d\)"),
        ((kv, g, desc * np.nan), "finite"),
    ]
    for args, match in cases:
        with pytest.raises(InvalidMeshError, match=match):
            build_tree(strip, *args, AdaptiveMedoid())


@pytest.mark.parametrize("answer, match", [
    ("no list", "list of index arrays"),
    ([np.array([0, 1]), np.array([1, 2])], "disjoint"),
    ([np.array([0, 99])], "outside"),
    ([np.array([], dtype=np.int64)], "non-empty"),
    ([np.array([0.5])], "integer"),
])
def test_misbehaving_clusterer(strip: Mesh, answer: object, match: str) -> None:
    class Bad:
        name = "bad"

        def cluster(self, distances: np.ndarray, area_ratio: float) -> object:
            return answer

    kv, _ = three_groups(strip)
    with pytest.raises(PluginError, match=match):
        build_tree(strip, kv, euclidean(strip, kv), np.ones((45, 1)), Bad())


# -- a real shape ----------------------------------------------------------------------------------
def read_off(path: Path) -> tuple[np.ndarray, np.ndarray]:
    tokens = [ln.split("#")[0] for ln in path.read_text().splitlines()]
    words = " ".join(tokens).split()
    assert words[0] == "OFF"
    nv, nf = int(words[1]), int(words[2])
    nums = np.asarray(words[4:4 + 3 * nv + 4 * nf], dtype=float)
    return nums[:3 * nv].reshape(nv, 3), nums[3 * nv:].reshape(nf, 4)[:, 1:].astype(np.int64)


@pytest.fixture(scope="module")
def wolf() -> tuple[Mesh, np.ndarray, np.ndarray]:
    path = DATA / "meshes" / "tosca" / "wolf0.off"
    if not path.exists():
        pytest.skip(f"real-shape data not found at {path} (set HIERCORR_DATA)")
    v, f = read_off(path)
    mesh = Mesh(v / np.sqrt(Mesh(v, f).area), f)             # unit area
    chosen = [0]
    dist = dijkstra(mesh.adjacency, indices=0)
    for _ in range(99):                                       # farthest point sampling
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, dijkstra(mesh.adjacency, indices=chosen[-1]))
    kv = np.asarray(chosen, dtype=np.int64)
    g = dijkstra(mesh.adjacency, indices=kv)[:, kv]
    return mesh, kv, 0.5 * (g + g.T)


def test_real_shape_tree(wolf: tuple[Mesh, np.ndarray, np.ndarray]) -> None:
    mesh, kv, g = wolf
    assert mesh.area == pytest.approx(1.0)
    tree = build_tree(mesh, kv, g, mesh.vertices[kv], AdaptiveMedoid(min_cluster_size=10))  # the paper's
    check_invariants(tree, mesh, kv.size)
    assert tree.depth >= 1 and len(tree.levels()) >= 2
    assert 2 <= len(tree.root.children) <= 8
    kept = sum(c.keypoints.size for c in tree.children(tree.root))
    assert kept >= 80                                         # few keypoints dropped at the root
    for leaf in tree.leaves():
        assert leaf.keypoints.size >= 10
        assert 0.02 < leaf.area < 0.6


def test_real_shape_tree_with_kmedoids_is_deeper(wolf: tuple[Mesh, np.ndarray, np.ndarray]) -> None:
    mesh, kv, g = wolf
    tree = build_tree(mesh, kv, g, mesh.vertices[kv], KMedoids())
    check_invariants(tree, mesh, kv.size)
    assert tree.depth >= 2
    assert all(leaf.keypoints.size >= 10 for leaf in tree.leaves())
