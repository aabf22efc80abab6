"""Spike vertices (outliers of a scan, SHREC'10's shot noise) moved back before preparation."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import data_path

from hiercorr import Mesh
from hiercorr.bench.perturb import perturb
from hiercorr.config import CORE_DEFAULTS
from hiercorr.errors import ConfigError
from hiercorr.meshfiles import read_mesh
from hiercorr.pipeline import Pipeline
from hiercorr.spikes import SPIKE_RATIO, remove_spikes, spike_ratios


def _spiked(mesh: Mesh, ids, amount: float) -> Mesh:
    v = np.array(mesh.vertices)
    v[ids] += amount * mesh.vertex_normals[ids]
    return Mesh(v, mesh.faces)


def _edge(mesh: Mesh) -> float:
    return float(mesh.edge_lengths.mean())


def test_a_smooth_mesh_is_left_as_it_is(sphere):
    assert spike_ratios(sphere).max() < 0.5  # a smooth surface: near its neighbours' mean
    out = remove_spikes(sphere)
    assert out.mesh is sphere and out.report == {"spike_vertices": 0}
    np.testing.assert_array_equal(out.to_input, np.arange(sphere.n_vertices))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_isolated_and_adjacent_spikes_go_back_to_the_surface(sphere, sign):
    h = _edge(sphere)
    a, b = 10, int(sphere.edges[sphere.edges[:, 0] == 200][0, 1])  # b is a neighbour of 200
    ids = np.array([a, 200, b, 400])
    spiked = _spiked(sphere, ids, sign * 5.0 * h)
    assert spike_ratios(spiked)[[a, 400]].min() > SPIKE_RATIO
    out = remove_spikes(spiked)
    assert out.report["spike_vertices"] == ids.size  # the pair beside each other too
    err = np.linalg.norm(out.mesh.vertices - sphere.vertices, axis=1)
    assert err[ids].max() < 0.3 * h  # back near the surface (a 5 h spike; the ring mean lies inside a sphere)
    others = np.setdiff1d(np.arange(sphere.n_vertices), ids)
    np.testing.assert_array_equal(out.mesh.vertices[others], spiked.vertices[others])  # nothing else moved
    np.testing.assert_array_equal(out.mesh.faces, spiked.faces)
    assert np.linalg.norm(spiked.vertices[ids] - sphere.vertices[ids], axis=1).min() > 4 * h  # input untouched


def test_a_small_bump_and_a_boundary_corner_are_not_spikes(sphere):
    h = _edge(sphere)
    bumped = _spiked(sphere, [10], 1.0 * h)  # a bump of one edge length: a feature, not an outlier
    assert remove_spikes(bumped).report["spike_vertices"] == 0
    keep = np.ones(sphere.n_faces, dtype=bool)
    keep[np.flatnonzero((sphere.faces == 0).any(axis=1))[1:]] = False  # vertex 0 on a boundary, one face left
    used = np.unique(sphere.faces[keep])
    remap = np.full(sphere.n_vertices, -1)
    remap[used] = np.arange(used.size)
    opened = Mesh(sphere.vertices[used], remap[sphere.faces[keep]])
    corner = int(remap[0])
    lifted = _spiked(opened, [corner], 5.0 * h)
    assert spike_ratios(lifted)[corner] > SPIKE_RATIO  # far off, but on the boundary
    assert remove_spikes(lifted).report["spike_vertices"] == 0


def test_shot_noise_of_a_real_shape_is_mostly_removed():
    null = read_mesh(data_path("meshes", "tosca", "cat0.off"))
    shot = perturb(null, "shot_noise", 3, seed=0)
    moved = np.linalg.norm(shot.mesh.vertices - null.vertices[shot.ground_truth], axis=1) > 0
    out = remove_spikes(shot.mesh)
    left = np.linalg.norm(out.mesh.vertices - null.vertices[shot.ground_truth], axis=1) > 0.01 * np.sqrt(null.area)
    assert left.sum() < 0.25 * moved.sum()  # at least three quarters of the spikes found
    assert out.report["spike_vertices"] < 1.1 * moved.sum()  # and hardly any other vertex
    assert remove_spikes(null).report["spike_vertices"] == 0  # the clean cat: nothing


def test_the_pipeline_removes_spikes_and_says_so(sphere):
    assert CORE_DEFAULTS["preprocess"]["spike_ratio"] == SPIKE_RATIO
    fast = {"preprocess": {"target_vertices": 3000}, "spectrum": {"n_eigenpairs": 30, "refine_eigenpairs": 0},
            "keypoints": {"n_points": 40}}
    spiked = _spiked(sphere, [10, 300], 5.0 * _edge(sphere))
    shape = Pipeline(fast).prepare(spiked)
    assert any("2 spike vertices" in w for w in shape.warnings)
    np.testing.assert_array_equal(shape.original.vertices, spiked.vertices)  # the user's mesh as given
    off = Pipeline({**fast, "preprocess": {**fast["preprocess"], "spike_ratio": 0.0}}).prepare(spiked)
    assert not any("spike" in w for w in off.warnings)
    with pytest.raises(ConfigError, match="spike_ratio"):
        Pipeline({"preprocess": {"spike_ratio": -1.0}})
    for bad in ({"threshold": 0.0}, {"threshold": float("nan")}, {"passes": 0}):
        with pytest.raises(ConfigError, match="remove_spikes"):
            remove_spikes(sphere, **bad)
