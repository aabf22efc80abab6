"""The bundled procedural demo pair: deterministic, exact ground truth, valid meshes."""

from __future__ import annotations

import numpy as np
import pytest

from hiercorr import ConfigError, OutputExistsError
from hiercorr.bench.demo import demo_pair, demo_pair_files, figure_field, pose_vertices, skinning_weights
from hiercorr.mapfiles import read_vertex_map
from hiercorr.meshfiles import read_mesh


@pytest.fixture(scope="module")
def pair():
    return demo_pair()


def test_meshes_are_closed_manifold_and_of_the_announced_size(pair):
    for m in (pair.source, pair.target):
        assert 5000 <= m.n_vertices <= 8000
        assert m.n_components == 1
        assert np.all(m.edge_face_counts == 2)  # closed, edge-manifold
        assert m.n_vertices - m.edges.shape[0] + m.n_faces == 2  # genus 0
        assert (m.face_areas > 0).all()
    assert pair.source.n_vertices == pair.target.n_vertices
    # outward orientation: positive enclosed volume
    p = pair.target.vertices[pair.target.faces]
    assert np.einsum("ij,ij->", p[:, 0], np.cross(p[:, 1], p[:, 2])) > 0


def test_target_lies_on_the_implicit_surface(pair):
    f = figure_field(pair.target.vertices)
    edge = np.median(pair.target.edge_lengths)
    assert np.abs(f).max() < 0.5 * edge


def test_ground_truth_is_exact_and_not_the_identity(pair):
    gt = pair.ground_truth
    n = pair.target.n_vertices
    assert np.array_equal(np.sort(gt), np.arange(n))  # a permutation
    assert (gt == np.arange(n)).mean() < 0.01
    posed = pose_vertices(pair.target.vertices)
    np.testing.assert_array_equal(pair.source.vertices, posed[gt])
    # the inverse permutation brings the source back onto the posed twin, faces included
    inverse = np.argsort(gt)
    np.testing.assert_array_equal(pair.source.vertices[inverse], posed)
    np.testing.assert_array_equal(gt[pair.source.faces], pair.target.faces)


def test_pose_is_a_real_deformation_but_nearly_isometric(pair):
    src, tgt, gt = pair.source, pair.target, pair.ground_truth
    moved = np.linalg.norm(src.vertices - tgt.vertices[gt], axis=1)
    assert np.quantile(moved, 0.5) > 0.05  # half the vertices moved by over 2 % of the height
    assert src.area == pytest.approx(tgt.area, rel=0.03)
    inverse = np.argsort(gt)
    e = tgt.edges
    ratio = np.linalg.norm(src.vertices[inverse[e[:, 0]]] - src.vertices[inverse[e[:, 1]]],
                           axis=1) / tgt.edge_lengths
    assert np.quantile(ratio, 0.01) > 0.6 and np.quantile(ratio, 0.99) < 1.6


def test_symmetry_is_the_mirror_map(pair):
    t = pair.target
    sym = pair.symmetry
    mirrored = t.vertices[sym] * np.array([-1.0, 1.0, 1.0])
    err = np.linalg.norm(mirrored - t.vertices, axis=1)
    edge = np.median(t.edge_lengths)
    assert err.mean() < edge and err.max() < 5 * edge
    assert (sym != np.arange(t.n_vertices)).mean() > 0.9  # most vertices have a distinct twin
    assert (sym[sym] == np.arange(t.n_vertices)).mean() > 0.5  # nearly an involution
    # no front/back symmetry: the mirror in z does not map the figure onto itself
    from scipy.spatial import cKDTree

    d_z, _ = cKDTree(t.vertices).query(t.vertices * np.array([1.0, 1.0, -1.0]))
    assert d_z.max() > 20 * edge


def test_skinning_weights_are_a_partition_of_unity(pair):
    w = skinning_weights(pair.target.vertices)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    assert (w >= 0).all()


def test_deterministic_and_seed_only_shuffles():
    a = demo_pair(resolution=2000, seed=3)
    b = demo_pair(resolution=2000, seed=3)
    c = demo_pair(resolution=2000, seed=4)
    np.testing.assert_array_equal(a.source.vertices, b.source.vertices)
    np.testing.assert_array_equal(a.source.faces, b.source.faces)
    np.testing.assert_array_equal(a.ground_truth, b.ground_truth)
    assert a.target.content_hash == c.target.content_hash  # geometry does not depend on seed
    assert not np.array_equal(a.ground_truth, c.ground_truth)
    assert abs(a.target.n_vertices - 2000) <= 200


def test_bad_parameters():
    with pytest.raises(ConfigError, match="'resolution' parameter of demo_pair"):
        demo_pair(resolution=10)
    with pytest.raises(ConfigError, match="'seed'"):
        demo_pair(seed=-1)


def test_demo_pair_files(tmp_path):
    paths = demo_pair_files(tmp_path, resolution=1000, seed=1)
    assert {p.name for p in paths.values()} == {"source.off", "target.off", "ground_truth.txt",
                                                "symmetry.txt"}
    src, tgt = read_mesh(paths["source"]), read_mesh(paths["target"])
    gt = read_vertex_map(paths["ground_truth"], n_vertices=src.n_vertices)
    sym = read_vertex_map(paths["symmetry"], n_vertices=tgt.n_vertices)
    pair = demo_pair(resolution=1000, seed=1)
    np.testing.assert_array_equal(src.vertices, pair.source.vertices)
    np.testing.assert_array_equal(gt, pair.ground_truth)
    np.testing.assert_array_equal(sym, pair.symmetry)
    before = paths["source"].read_bytes()
    with pytest.raises(OutputExistsError):
        demo_pair_files(tmp_path, resolution=1000, seed=2)
    assert paths["source"].read_bytes() == before
    demo_pair_files(tmp_path, resolution=1000, seed=2, force=True)
    assert paths["source"].read_bytes() != before
