"""SHREC'10-style perturbations: validity, exactness of the ground truth, monotone strengths."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from conftest import DATA, icosphere

from hiercorr import ConfigError, InvalidMeshError, Mesh
from hiercorr.bench.perturb import (
    ALL_GENERATED,
    GENERATED_TRANSFORMATIONS,
    LEVELS,
    PARTIAL_TRANSFORMATIONS,
    TRANSFORMATIONS,
    Perturbed,
    perturb,
)
from hiercorr.bench.perturb_ops import bridge_faces, degenerate_faces, graph_distances, local_scale_weights

WOLF = DATA / "meshes" / "tosca" / "wolf0.off"


@cache
def _mesh(which: str) -> Mesh:
    if which == "sphere":
        return icosphere(3)
    if not WOLF.exists():
        pytest.skip(f"shared data not found at {WOLF} (set HIERCORR_DATA to the data folder)")
    from hiercorr.meshfiles import read_mesh

    return read_mesh(WOLF)


@cache
def _perturbed(which: str, t: str, k: int, seed: int = 0) -> Perturbed:
    return perturb(_mesh(which), t, k, seed=seed)


def _h(mesh: Mesh) -> float:
    return float(mesh.edge_lengths.mean())


def test_names() -> None:
    assert TRANSFORMATIONS[0] == "isometry" and len(TRANSFORMATIONS) == 9
    assert set(GENERATED_TRANSFORMATIONS) == set(TRANSFORMATIONS) - {"isometry"}
    assert set(LEVELS) == set(ALL_GENERATED) == set(GENERATED_TRANSFORMATIONS) | set(PARTIAL_TRANSFORMATIONS)
    assert all(len(v) == 5 for lv in LEVELS.values() for v in lv.values())


@pytest.mark.parametrize("which", ["sphere", "wolf"])
@pytest.mark.parametrize("t", GENERATED_TRANSFORMATIONS)
@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_every_level_is_a_valid_mesh(which: str, t: str, k: int) -> None:
    if which == "sphere" and t == "topology":
        pytest.skip("a sphere has no parts to glue (tested in test_topology_on_a_convex_shape)")
    null = _mesh(which)
    p = _perturbed(which, t, k)
    m = p.mesh
    assert isinstance(m, Mesh) and np.all(np.isfinite(m.vertices))
    assert not degenerate_faces(m.vertices, m.faces).any()
    assert m.n_components == 1
    assert p.ground_truth.shape == (m.n_vertices,) and p.ground_truth.dtype == np.int64
    assert p.ground_truth.min() >= 0 and p.ground_truth.max() < null.n_vertices
    assert p.transformation == t and p.strength == k and p.note
    assert p.exact == (t != "sampling")
    if p.exact:  # kept vertices: each original vertex at most once
        assert np.unique(p.ground_truth).size == m.n_vertices


def test_noise_moves_along_normals_by_sigma() -> None:
    null = _mesh("wolf")
    ones = None
    for k in range(1, 6):
        p = _perturbed("wolf", "noise", k)
        assert np.array_equal(p.ground_truth, np.arange(null.n_vertices))
        assert np.array_equal(p.mesh.faces, null.faces)
        d = p.mesh.vertices - null.vertices
        along = np.einsum("ij,ij->i", d, null.vertex_normals)
        np.testing.assert_allclose(d, along[:, None] * null.vertex_normals, atol=1e-9)
        sigma = LEVELS["noise"]["sigma_h"][k - 1] * _h(null)
        assert abs(along.std() / sigma - 1) < 0.05
        if ones is None:
            ones = along / k
        np.testing.assert_allclose(along, k * ones, atol=1e-9)  # nested: same draws, larger sigma


def test_shot_noise_moves_a_growing_share_by_the_amplitude() -> None:
    null = _mesh("wolf")
    moved_before: set[int] = set()
    for k in range(1, 6):
        p = _perturbed("wolf", "shot_noise", k)
        dist = np.linalg.norm(p.mesh.vertices - null.vertices, axis=1)
        moved = np.flatnonzero(dist > 0)
        assert moved.size == round(LEVELS["shot_noise"]["share"][k - 1] * null.n_vertices)
        np.testing.assert_allclose(dist[moved], 0.05 * np.sqrt(null.area), rtol=1e-9)
        assert moved_before <= set(moved.tolist())
        moved_before = set(moved.tolist())


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_scale_is_a_uniform_scaling(k: int) -> None:
    null = _mesh("sphere")
    p = _perturbed("sphere", "scale", k)
    f = LEVELS["scale"]["factor"][k - 1]
    c = (null.vertex_areas[:, None] * null.vertices).sum(0) / null.area
    np.testing.assert_allclose(p.mesh.vertices, c + f * (null.vertices - c), atol=1e-12)
    assert p.mesh.area == pytest.approx(f * f * null.area, rel=1e-12)
    devs = [abs(np.log(x)) for x in LEVELS["scale"]["factor"]]
    assert devs == sorted(devs)


def test_local_scale_moves_only_the_ball_and_more_at_higher_strength() -> None:
    null = _mesh("wolf")
    biggest = []
    for k in range(1, 6):
        p = _perturbed("wolf", "local_scale", k)
        d = np.linalg.norm(p.mesh.vertices - null.vertices, axis=1)
        moved = d > 0
        assert 0 < moved.sum() < 0.5 * null.n_vertices
        seed_v = int(p.note.split("around vertex ")[1].split()[0])
        g = graph_distances(null, np.array([seed_v]))
        assert g[moved].max() < LEVELS["local_scale"]["radius_L"][k - 1] * np.sqrt(null.area)
        biggest.append(d.max())
        assert p.mesh.area > null.area
    assert biggest == sorted(biggest) and biggest[0] < biggest[-1]


@pytest.mark.parametrize("t", ["holes", "micro_holes"])
@pytest.mark.parametrize("which", ["sphere", "wolf"])
def test_holes_keep_surviving_vertices_exactly_and_grow(t: str, which: str) -> None:
    null = _mesh(which)
    orig_faces = {tuple(sorted(f)) for f in null.faces.tolist()}
    kept_before = set(range(null.n_vertices))
    areas = []
    for k in range(1, 6):
        p = _perturbed(which, t, k)
        gt = p.ground_truth
        np.testing.assert_array_equal(p.mesh.vertices, null.vertices[gt])
        mapped = {tuple(sorted(f)) for f in gt[p.mesh.faces].tolist()}
        assert mapped <= orig_faces  # every face is an original face
        assert p.mesh.n_vertices < null.n_vertices
        kept = set(gt.tolist())
        assert kept <= kept_before  # level k+1 removes what level k removed, and more
        kept_before = kept
        areas.append(p.mesh.area)
        assert p.mesh.edge_face_counts.min() == 1  # it has a border now
    assert all(a > b for a, b in zip(areas, areas[1:]))


def test_sampling_is_approximate_and_reduces_the_vertex_count() -> None:
    null = _mesh("wolf")
    counts = []
    for k in range(1, 6):
        p = _perturbed("wolf", "sampling", k)
        assert not p.exact and "APPROXIMATE" in p.note
        target = LEVELS["sampling"]["keep"][k - 1] * null.n_vertices
        assert abs(p.mesh.n_vertices - target) <= 0.03 * target
        err = np.linalg.norm(p.mesh.vertices - null.vertices[p.ground_truth], axis=1)
        assert err.mean() < 0.5 * _h(null)
        counts.append(p.mesh.n_vertices)
    assert all(a > b for a, b in zip(counts, counts[1:]))


def test_topology_glues_far_parts_with_handles() -> None:
    null = _mesh("wolf")
    L = np.sqrt(null.area)
    prev_faces: set[tuple[int, ...]] | None = None
    orig = {tuple(sorted(g)) for g in null.faces.tolist()}
    for k in (1, 3, 5):
        p = _perturbed("wolf", "topology", k)
        m = p.mesh
        welds = LEVELS["topology"]["welds"][k - 1]
        assert p.exact and np.array_equal(p.ground_truth, np.arange(null.n_vertices))
        np.testing.assert_array_equal(m.vertices, null.vertices)
        assert m.n_faces == null.n_faces + 4 * welds
        chi = m.n_vertices - m.edges.shape[0] + m.n_faces
        assert chi == 2 - 2 * welds  # one handle per weld
        assert m.edge_face_counts.min() == 2 and m.edge_face_counts.max() == 2
        # orientation stays consistent: every directed edge occurs once
        he = np.concatenate([m.faces[:, [0, 1]], m.faces[:, [1, 2]], m.faces[:, [2, 0]]])
        assert np.unique(he, axis=0).shape[0] == he.shape[0]
        # the new faces short-cut the surface: their ends were far apart before
        new = m.faces[[i for i, f in enumerate(m.faces.tolist()) if tuple(sorted(f)) not in orig]]
        assert new.shape[0] == 6 * welds
        before = graph_distances(null, new[:1, 0])[new[0]].max()
        after = graph_distances(m, new[:1, 0])[new[0]].max()
        assert before >= 0.15 * L and after < 0.05 * L
        faces = {tuple(sorted(f)) for f in m.faces.tolist()}
        if prev_faces is not None:
            assert len(prev_faces - faces) <= 2 * welds  # earlier handles kept (nested)
        prev_faces = faces


def test_topology_on_a_convex_shape() -> None:
    with pytest.raises(InvalidMeshError, match="close in space but far along the surface"):
        perturb(_mesh("sphere"), "topology", 1)


@pytest.mark.parametrize("t", ["noise", "shot_noise", "local_scale", "holes", "micro_holes"])
def test_seeded(t: str) -> None:
    a, b = perturb(_mesh("sphere"), t, 3, seed=7), perturb(_mesh("sphere"), t, 3, seed=7)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.ground_truth, b.ground_truth)
    assert a.note == b.note
    c = perturb(_mesh("sphere"), t, 3, seed=8)
    assert (c.mesh.vertices.shape != a.mesh.vertices.shape
            or not np.array_equal(c.mesh.vertices, a.mesh.vertices))


def test_input_not_modified() -> None:
    m = icosphere(2)
    h = m.content_hash
    for t in ("noise", "holes", "scale", "sampling"):
        perturb(m, t, 5)
    assert m.content_hash == h


@pytest.mark.parametrize(
    "args, match",
    [
        (("isometry", 1), "isometry"),
        (("twist", 1), "transformation"),
        (("noise", 0), "strength"),
        (("noise", 6), "strength"),
        (("noise", 2.0), "strength"),
        (("noise", True), "strength"),
    ],
)
def test_bad_arguments(args: tuple, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        perturb(_mesh("sphere"), *args)


def test_bad_seed_and_mesh() -> None:
    with pytest.raises(ConfigError, match="seed"):
        perturb(_mesh("sphere"), "noise", 1, seed=-1)
    with pytest.raises(InvalidMeshError, match="Mesh"):
        perturb(np.zeros((3, 3)), "noise", 1)  # type: ignore[arg-type]


def test_perturbed_checks_its_ground_truth() -> None:
    m = icosphere(1)
    with pytest.raises(InvalidMeshError, match="shape"):
        Perturbed(mesh=m, ground_truth=np.arange(3), exact=True, note="")
    with pytest.raises(InvalidMeshError, match=">= -1"):
        Perturbed(mesh=m, ground_truth=np.full(m.n_vertices, -2), exact=True, note="")


def test_local_scale_weights_closed_form() -> None:
    w = local_scale_weights(np.array([0.0, 0.5, 1.0, 2.0, np.inf]), 1.0)
    np.testing.assert_allclose(w, [1.0, 0.75 ** 3, 0.0, 0.0, 0.0])


def test_bridge_faces_makes_a_handle_on_a_sphere() -> None:
    m = icosphere(2)
    c = m.vertices[m.faces].mean(axis=1)
    a = 0
    b = int(np.argmin(c @ c[a]))  # the antipodal face
    faces = bridge_faces(m.vertices, m.faces, np.array([[a, b]]))
    out = Mesh(m.vertices, faces)
    assert out.n_faces == m.n_faces + 4
    assert out.n_vertices - out.edges.shape[0] + out.n_faces == 0  # a torus
    assert out.edge_face_counts.min() == 2 and out.edge_face_counts.max() == 2
    he = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    assert np.unique(he, axis=0).shape[0] == he.shape[0]
    with pytest.raises(InvalidMeshError, match="once"):
        bridge_faces(m.vertices, m.faces, np.array([[a, b], [b, 5]]))


# -- partial shapes (issue 15) -----------------------------------------------------------------
@pytest.mark.parametrize("which", ["sphere", "wolf"])
@pytest.mark.parametrize("t", PARTIAL_TRANSFORMATIONS)
@pytest.mark.parametrize("k", [1, 3, 5])
def test_partial_removes_the_share_of_area_with_exact_ground_truth(which: str, t: str, k: int) -> None:
    null = _mesh(which)
    p = _perturbed(which, t, k)
    m = p.mesh
    share = LEVELS[t]["share"][k - 1]
    removed = 1.0 - m.area / null.area
    assert m.n_components == 1 and not degenerate_faces(m.vertices, m.faces).any()
    assert p.exact and p.ground_truth.min() >= 0
    np.testing.assert_array_equal(m.vertices, null.vertices[p.ground_truth])  # exact identity
    # the cut removes at least the share; the largest component may drop a little more
    # (on the wolf a ball at 40% can cut a leg off), never less than ~share
    assert removed >= share - 0.03, (removed, share)
    assert removed <= share + (0.2 if which == "wolf" else 0.05), (removed, share)


@pytest.mark.parametrize("t", ["partial", "partial_ball"])
def test_partial_levels_are_nested(t: str) -> None:
    kept = [set(_perturbed("sphere", t, k).ground_truth.tolist()) for k in (1, 2, 3, 4, 5)]
    assert all(b <= a for a, b in zip(kept, kept[1:]))


def test_partial_view_keeps_what_the_camera_sees() -> None:
    from hiercorr.bench.perturb_ops import visible_vertices

    s = _mesh("sphere")
    d = np.array([0.0, 0.0, 1.0])
    vis = visible_vertices(s, d, tolerance=0.5 * _h(s))
    z = s.vertices[:, 2] / np.linalg.norm(s.vertices, axis=1)
    assert vis[z > 0.2].all() and not vis[z < -0.2].any()


def test_partial_is_deterministic_and_seeded() -> None:
    a = perturb(_mesh("sphere"), "partial", 2, seed=3)
    b = perturb(_mesh("sphere"), "partial", 2, seed=3)
    c = perturb(_mesh("sphere"), "partial", 2, seed=4)
    np.testing.assert_array_equal(a.ground_truth, b.ground_truth)
    assert not np.array_equal(a.ground_truth, c.ground_truth)
