"""Orientation frames: gradients, tangent directions, triple orientations, reflection vs rotation."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from hiercorr import Mesh
from hiercorr.errors import OrientationError
from hiercorr.orientation import (
    face_gradients,
    keypoint_frames,
    map_orientation,
    orientation_channels,
    outward_sign,
    pair_orientation,
    sample_triangles,
    triple_orientation,
    triple_table,
)


def _sphere_fields(v, kp):
    """Exact geodesic distance fields of the unit sphere (angles) from the keypoints."""
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    return np.arccos(np.clip(u[kp] @ u.T, -1.0, 1.0))


def _sphere_frames(v, f, kp, radius=0.3, fields=None):
    """Frames on a (possibly bumped, moved) sphere with the sphere's geodesic fields."""
    return keypoint_frames(v, f, _sphere_fields(v, kp) if fields is None else fields, kp, radius)


@pytest.fixture(scope="module")
def sphere_kp():
    mesh = icosphere(3)
    v = mesh.vertices
    # keypoints near +z (north), +x and +y: seen from outside at the north pole, +x then +y is
    # counter-clockwise (x cross y = z, the outward normal there)
    kp = np.array([int(np.argmax(v @ d)) for d in ([0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 1, 1], [1, -1, 1])])
    return mesh, kp


def test_gradient_of_a_linear_field_is_exact():
    v = np.array([[0.0, 0, 0], [2, 0, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2]])
    field = v @ np.array([3.0, -2.0, 5.0])  # the z part is normal to the triangle
    g = face_gradients(v, f, field[None, :])
    np.testing.assert_allclose(g[0, 0], [3.0, -2.0, 0.0], atol=1e-12)


def test_outward_sign_follows_the_winding():
    mesh = icosphere(1)
    assert outward_sign(mesh.vertices, mesh.faces) == 1.0
    assert outward_sign(mesh.vertices, mesh.faces[:, ::-1]) == -1.0


def test_frames_are_unit_tangent_and_outward(sphere_kp):
    mesh, kp = sphere_kp
    g, n = _sphere_frames(mesh.vertices, mesh.faces, kp)
    p = mesh.vertices[kp]
    assert np.all(np.einsum("ki,ki->k", n, p) > 0.99)  # outward normals of a unit sphere
    off = ~np.eye(kp.size, dtype=bool)
    np.testing.assert_allclose(np.linalg.norm(g[off], axis=1), 1.0, atol=1e-9)
    assert np.abs(np.einsum("pqi,pi->pq", g, n)[off]).max() < 1e-9  # tangent
    np.testing.assert_array_equal(g[np.arange(kp.size), np.arange(kp.size)], 0.0)
    # from the north pole, the direction towards +x is about +x
    assert g[0, 1] @ np.array([1.0, 0, 0]) > 0.95


def test_triple_orientation_sign_and_symmetries(sphere_kp):
    mesh, kp = sphere_kp
    g, n = _sphere_frames(mesh.vertices, mesh.faces, kp)
    assert pair_orientation(g, n, 0, 1, 2) > 0.9  # x then y around +z: counter-clockwise
    t = triple_orientation(g, n, 0, 1, 2)
    assert t > 0.5
    assert triple_orientation(g, n, 1, 2, 0) == pytest.approx(t)  # cyclic
    assert triple_orientation(g, n, 0, 2, 1) == pytest.approx(-t)  # antisymmetric
    assert triple_orientation(g, n, 0, 1, 1) == pytest.approx(0.0)
    ch = orientation_channels(g, n, [0, 1], [1, 2, 3, 4])
    assert ch.shape == (2, 4, 4)
    np.testing.assert_allclose(ch, -np.swapaxes(ch, 1, 2), atol=1e-12)


def test_a_reflection_flips_and_a_rotation_keeps_every_orientation(sphere_kp):
    mesh, kp = sphere_kp
    # an irregular surface: the sphere bumped, so that nothing here is special to a sphere
    rng = np.random.default_rng(3)
    bump = 1.0 + 0.05 * rng.standard_normal(mesh.n_vertices)
    v = mesh.vertices * bump[:, None]
    g, n = _sphere_frames(v, mesh.faces, kp)
    tri = np.array([(a, b, c) for a in range(5) for b in range(5) for c in range(5) if a < b < c]).T
    t0 = triple_orientation(g, n, *tri)
    assert np.abs(t0).max() > 0.9 and np.sum(np.abs(t0) > 0.2) >= 6
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    rot = q * np.sign(np.linalg.det(q))  # a proper rotation
    fields = _sphere_fields(v, kp)  # intrinsic: the same on the moved copies
    g_r, n_r = _sphere_frames(v @ rot.T + 7.0, mesh.faces, kp, fields=fields)
    np.testing.assert_allclose(triple_orientation(g_r, n_r, *tri), t0, atol=1e-9)
    mirror = v * np.array([-1.0, 1.0, 1.0])
    g_m, n_m = _sphere_frames(mirror, mesh.faces, kp, fields=fields)  # same faces: wound inwards
    np.testing.assert_allclose(triple_orientation(g_m, n_m, *tri), -t0, atol=1e-9)
    g_w, n_w = _sphere_frames(mirror, mesh.faces[:, ::-1], kp, fields=fields)  # re-wound outwards
    np.testing.assert_allclose(triple_orientation(g_w, n_w, *tri), -t0, atol=1e-9)


def test_bad_inputs_are_orientation_errors():
    mesh = icosphere(1)
    kp = np.array([0, 1, 2])
    fields = np.ones((3, mesh.n_vertices))
    with pytest.raises(OrientationError, match="expected distance fields"):
        keypoint_frames(mesh.vertices, mesh.faces, fields[:2], kp)
    bad = fields.copy()
    bad[0, 0] = np.nan
    with pytest.raises(OrientationError, match="finite"):
        keypoint_frames(mesh.vertices, mesh.faces, bad, kp)
    with pytest.raises(OrientationError, match="radius"):
        keypoint_frames(mesh.vertices, mesh.faces, fields, kp, radius=0.0)
    with pytest.raises(OrientationError, match="vertex ids"):
        keypoint_frames(mesh.vertices, mesh.faces, fields, np.array([0, 1, mesh.n_vertices]))
    assert issubclass(OrientationError, ValueError)


def test_inputs_are_not_mutated(sphere_kp):
    mesh, kp = sphere_kp
    v = np.array(mesh.vertices)
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    fields = np.arccos(np.clip(u[kp] @ u.T, -1.0, 1.0))
    before = fields.copy()
    keypoint_frames(v, mesh.faces, fields, kp, 0.3)
    np.testing.assert_array_equal(fields, before)
    assert isinstance(Mesh(v, mesh.faces), Mesh)


def test_prepared_shape_carries_frames_through_save_and_load(tmp_path):
    from dataclasses import replace

    from hiercorr import PreparedShape
    from hiercorr.bench.demo import demo_pair
    from hiercorr.errors import PreparedShapeError
    from hiercorr.pipeline import Pipeline

    pipe = Pipeline({"preprocess": {"target_vertices": 2000}, "spectrum": {"n_eigenpairs": 30},
                     "keypoints": {"n_points": 30}})
    shape = pipe.prepare(demo_pair(resolution=2000).target)
    k = len(shape.keypoints)
    assert shape.has_orientation and shape.directions.shape == (k, k, 3) and shape.normals.shape == (k, 3)
    assert not shape.directions.flags.writeable
    again = PreparedShape.load(shape.save(tmp_path / "s.npz"))
    np.testing.assert_array_equal(again.directions, shape.directions)
    np.testing.assert_array_equal(again.normals, shape.normals)
    with pytest.raises(PreparedShapeError, match="directions must be"):
        replace(shape, directions=shape.directions[:-1], normals=shape.normals[:-1])
    with pytest.raises(PreparedShapeError, match="together"):
        replace(shape, normals=None)
    bare = replace(shape, directions=None, normals=None)  # a shape without frames still works
    assert not bare.has_orientation


def test_map_orientation_keeps_an_isometry_and_flips_a_mirror_twin():
    mesh = icosphere(3)
    rng = np.random.default_rng(5)
    v = mesh.vertices * (1.0 + 0.05 * rng.standard_normal(mesh.n_vertices))[:, None]
    bumped = Mesh(v, mesh.faces)
    normals = bumped.vertex_normals * outward_sign(v, mesh.faces)
    samples = np.arange(0, mesh.n_vertices, 2)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    moved = v @ rot.T + 3.0
    moved_normals = Mesh(moved, mesh.faces).vertex_normals * outward_sign(moved, mesh.faces)
    kept = map_orientation(v, normals, moved, moved_normals, samples, samples)
    assert kept.min() > 0.9
    mirror = v * np.array([-1.0, 1.0, 1.0])
    faces = mesh.faces[:, ::-1]  # re-wound outwards: a proper mesh of the mirror twin
    mirror_normals = Mesh(mirror, faces).vertex_normals * outward_sign(mirror, faces)
    flipped = map_orientation(v, normals, mirror, mirror_normals, samples, samples)
    assert flipped.max() < -0.9
    # on the round sphere, a map that is the identity on x > 0 and the mirror x -> -x on x < 0
    # reverses the samples of the mirrored half (away from the seam) and keeps the others
    from scipy.spatial import cKDTree

    u = mesh.vertices
    twin = cKDTree(u).query(u * np.array([-1.0, 1.0, 1.0]))[1]
    images = np.where(u[samples, 0] > 0, samples, twin[samples])
    n_u = mesh.vertex_normals * outward_sign(u, mesh.faces)
    score = map_orientation(u, n_u, u, n_u, samples, images)
    x = u[samples, 0]
    assert np.all(score[x > 0.3] > 0.9) and np.all(score[x < -0.3] < -0.9)
    with pytest.raises(OrientationError, match="equal length"):
        map_orientation(v, normals, moved, moved_normals, samples, samples[:-1])
    # the source side computed once scores every map exactly as computing it each time
    side = sample_triangles(u, n_u, samples)
    assert np.array_equal(map_orientation(u, n_u, u, n_u, samples, images, source_side=side), score)
    assert np.array_equal(map_orientation(v, normals, mirror, mirror_normals, samples, samples,
                                          source_side=sample_triangles(v, normals, samples)), flipped)
    with pytest.raises(OrientationError, match="source_side is for"):
        map_orientation(u, n_u, u, n_u, samples[:-1], images[:-1], source_side=side)


def test_triple_table_is_every_triple_orientation(sphere_kp):
    mesh, kp = sphere_kp
    g, n = _sphere_frames(mesh.vertices, mesh.faces, kp)
    tab = triple_table(g, n)
    i = np.arange(kp.size)
    np.testing.assert_allclose(tab, triple_orientation(g, n, i[:, None, None], i[None, :, None], i[None, None, :]),
                               atol=1e-14)
    assert tab[0, 1, 2] > 0.5  # the counter-clockwise triangle of the test above
    np.testing.assert_allclose(tab, -tab.transpose(0, 2, 1), atol=1e-14)  # antisymmetric
    np.testing.assert_allclose(tab, tab.transpose(1, 2, 0), atol=1e-14)  # cyclic


def test_prepared_shape_triples_are_its_table_computed_by_prepare(tmp_path):
    from dataclasses import replace

    from hiercorr import PreparedShape
    from hiercorr.bench.demo import demo_pair
    from hiercorr.consistency import triple_tables
    from hiercorr.errors import SolverError
    from hiercorr.pipeline import Pipeline

    pipe = Pipeline({"preprocess": {"target_vertices": 2000}, "spectrum": {"n_eigenpairs": 30},
                     "keypoints": {"n_points": 30}, "refine": "none"})
    pair = demo_pair(resolution=2000)
    shape = pipe.prepare(pair.target)
    assert "triples" in shape.__dict__  # prepare computed it: no match pays it
    k = len(shape.keypoints)
    tab = shape.triples
    assert tab.shape == (k, k, k) and not tab.flags.writeable and shape.triples is tab
    np.testing.assert_array_equal(tab, triple_table(shape.directions, shape.normals))
    again = PreparedShape.load(shape.save(tmp_path / "s.npz"))  # not saved: computed on first use
    assert "triples" not in again.__dict__
    np.testing.assert_array_equal(again.triples, tab)
    fresh = PreparedShape.load(tmp_path / "s.npz")
    assert "triples" not in pipe.prepare(fresh, for_matching=False).__dict__  # a prepare-only job
    assert "triples" in pipe.prepare(again).__dict__
    assert replace(shape, directions=None, normals=None).triples is None
    # the matcher reads the shapes' tables (a loaded shape's on first use); the same pairs
    source = pipe.prepare(pair.source)
    m, s = pipe.plugin("matching"), pipe.plugin("solver")
    bare_s = PreparedShape.load(source.save(tmp_path / "a.npz"))
    first, second = m.match(source, shape, s).pairs, m.match(bare_s, again, s).pairs
    assert "triples" in bare_s.__dict__
    np.testing.assert_array_equal(first.source, second.source)
    np.testing.assert_array_equal(first.target, second.target)
    frames = (shape.directions, shape.normals)
    with pytest.raises(SolverError, match=r"source's triple table must be"):
        triple_tables(frames, frames, (tab[:-1, :-1, :-1], tab))


def test_prepare_skips_the_triples_for_a_matcher_that_never_reads_them():
    from hiercorr.bench.demo import demo_pair
    from hiercorr.pipeline import Pipeline

    base = {"preprocess": {"target_vertices": 2000}, "spectrum": {"n_eigenpairs": 30},
            "keypoints": {"n_points": 30}, "refine": "none"}
    paper = Pipeline({**base, "matching": {"orientation_weight": 0.0, "consistency": False}})
    assert not paper.plugin("matching").reads_triples
    pair = demo_pair(resolution=2000)
    a, b = paper.prepare(pair.source), paper.prepare(pair.target)
    assert a.has_orientation and "triples" not in a.__dict__
    paper.match(a, b)
    assert "triples" not in a.__dict__ and "triples" not in b.__dict__  # nor did its match
    flat = Pipeline({**base, "matching": {"use": "flat"}})
    assert flat.plugin("matching").reads_triples and "triples" in flat.prepare(a).__dict__
