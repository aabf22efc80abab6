"""A glued whole pair refined on its weld-cut meshes (hiercorr.weld_basis, [partial] glued_refiner)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_welds import _wolf_topology, torus

from hiercorr import ConfigError, Pipeline
from hiercorr.errors import InvalidMeshError
from hiercorr.evaluation import evaluate_dense
from hiercorr.weld_basis import GLUED_WHOLE_RATIO, cut_shape, kept_vertices
from hiercorr.welds import cut_handles, surface_genus

SMALL = {"keypoints": {"n_points": 40}, "preprocess": {"target_vertices": 3000}}


def test_kept_vertices_are_themselves_or_the_nearest_free_ones() -> None:
    t = torus()
    cut = cut_handles(t, 0)
    lost = cut.loops[0][:3]  # three vertices of the band the cut removed
    kept = cut.to_input[[5, 50, 500]]
    out = kept_vertices(t.vertices, cut, np.concatenate([kept, lost]))
    np.testing.assert_array_equal(cut.to_input[out[:3]], kept)
    assert np.unique(out).size == out.size
    tree = cKDTree(cut.mesh.vertices)
    for v, w in zip(lost, out[3:]):
        d_best = tree.query(t.vertices[v])[0]
        assert np.linalg.norm(cut.mesh.vertices[w] - t.vertices[v]) <= d_best + 0.5  # nearest, or a neighbour of it
    # a band vertex whose nearest kept vertex is taken by another keypoint gets the next nearest
    v = int(lost[0])
    nearest = int(tree.query(t.vertices[v])[1])
    two = kept_vertices(t.vertices, cut, np.array([cut.to_input[nearest], v]))
    assert two[0] == nearest and two[1] == int(tree.query(t.vertices[v], k=2)[1][1])


def test_cut_shape_is_the_cut_mesh_with_its_own_spectrum() -> None:
    null, glued = _wolf_topology(3)
    pipe = Pipeline(SMALL)
    a, b = pipe.prepare(glued), pipe.prepare(null)
    cut = cut_handles(a.mesh, surface_genus(b.mesh))
    c = cut_shape(a, cut)
    assert surface_genus(c.mesh) == 0 and c.mesh.n_vertices == cut.mesh.n_vertices
    assert c.spectrum.k == a.spectrum.k and c.spectrum.eigenvectors.shape == (c.mesh.n_vertices, a.spectrum.k)
    assert not np.allclose(c.spectrum.eigenvalues[1:6], a.spectrum.eigenvalues[1:6], rtol=1e-3)  # the weld is gone
    assert len(c.keypoints) == len(a.keypoints) and np.unique(c.keypoints.indices).size == len(a.keypoints)
    # each keypoint stays where it was (itself, or a neighbour when it lay on a cut band)
    moved = np.linalg.norm(c.mesh.vertices[c.keypoints.indices] - a.mesh.vertices[a.keypoints.indices], axis=1)
    assert moved.max() < 0.05
    np.testing.assert_array_equal(c.to_original, a.to_original[cut.to_input])
    assert c.from_original.shape == (glued.n_vertices,) and c.from_original.max() < c.mesh.n_vertices
    assert c.refine_spectrum.k == a.refine_eigenpairs  # extended on first use, on the cut mesh
    assert a.spectrum.eigenvectors.shape[0] == a.mesh.n_vertices  # the shape given is untouched
    with pytest.raises(InvalidMeshError, match="does not belong"):
        cut_shape(b, cut_handles(torus(), 0))


def _dense_error(result, null) -> float:
    truth = np.arange(null.n_vertices)  # the topology transformation keeps the null shape's vertex ids
    return evaluate_dense(null, result.dense[: null.n_vertices], truth, sample=300).mean_error_normalized


def test_a_glued_whole_pair_is_refined_on_the_cut_meshes() -> None:
    null, glued = _wolf_topology(3)
    pipe = Pipeline(SMALL)
    a, b = pipe.prepare(glued), pipe.prepare(null)
    new = pipe.match(a, b)
    note = [w for w in new.warnings if w.startswith("glued pair refined as a whole shape")]
    assert new.partial and len(note) == 1 and "'fmap'" in note[0]
    assert new.dense.shape == (glued.n_vertices,) and new.dense.max() < null.n_vertices
    assert new.timings["weld_basis"] > 0
    old = Pipeline({**SMALL, "partial": {"glued_refiner": ""}}).match(a, b)  # the eleventh session's refinement
    assert not any(w.startswith("glued pair") for w in old.warnings)
    np.testing.assert_array_equal(new.keypoint_pairs, old.keypoint_pairs)  # the matching is the same
    assert _dense_error(new, null) < _dense_error(old, null)
    assert any(w.startswith("the matcher's pairs kept unfiltered") for w in new.warnings)
    # "still whole" is read two ways (docs/calibration.md, "Nineteenth session"): for the refiner
    # the source keeps at least glued_whole_ratio of the target's area, a closed source (or a larger
    # one) counting as keeping all of it, ...
    strict = Pipeline({**SMALL, "partial": {"glued_whole_ratio": 1.0}})
    for x, y in ((a, b), (b, a)):  # the glued shape has 1.002 of the null shape's area
        out = strict.match(x, y)
        assert any(w.startswith("glued pair refined as a whole shape") for w in out.warnings)
        # ... for the partial filter the smaller shape keeps that much of the larger's (0.998 < 1: filtered)
        assert not any(w.startswith("the matcher's pairs kept unfiltered") for w in out.warnings)


def test_a_glued_target_is_cut_too() -> None:
    """Matched as given ([partial] swap_glued = false): the weld cuts are made on the target."""
    null, glued = _wolf_topology(3)
    pipe = Pipeline({**SMALL, "partial": {"swap_glued": False}})
    a, b = pipe.prepare(null), pipe.prepare(glued)
    back = pipe.match(a, b)
    assert not back.swapped and any(w.startswith("target: 4 handles") for w in back.warnings)
    assert any(w.startswith("glued pair refined as a whole shape") for w in back.warnings)
    assert back.dense.shape == (null.n_vertices,) and back.dense.max() < glued.n_vertices


def test_a_glued_target_is_matched_the_other_way_and_turned_back() -> None:
    """[partial] swap_glued: the glued shape as the source (the direction the glued pipeline is
    made for), the answer turned back (hiercorr.swap); the same pairs as that match, reversed."""
    null, glued = _wolf_topology(3)
    pipe = Pipeline({**SMALL, "partial": {"swap_glued": True}})
    a, b = pipe.prepare(null), pipe.prepare(glued)
    back, fwd = pipe.match(a, b), pipe.match(b, a)
    assert back.swapped and not fwd.swapped and back.partial
    assert back.warnings[0].startswith("the target has 4 handles the source lacks (genus 0 and 4")
    np.testing.assert_array_equal(np.asarray(back.keypoint_pairs), np.asarray(fwd.keypoint_pairs)[:, ::-1])
    assert back.dense.shape == (null.n_vertices,) and back.dense.max() < glued.n_vertices
    asis = Pipeline({**SMALL, "partial": {"swap_glued": False}}).match(a, b)
    assert not asis.swapped

    def error(result) -> float:  # the topology transformation keeps the null shape's vertex ids
        return evaluate_dense(glued, result.dense, np.arange(null.n_vertices), sample=300).mean_error_normalized

    assert error(back) < error(asis)  # 0.0036 against 0.0047


def test_glued_settings_are_validated() -> None:
    assert Pipeline().config["partial"]["glued_whole_ratio"] == GLUED_WHOLE_RATIO
    with pytest.raises(ConfigError, match="glued_refiner"):
        Pipeline({"partial": {"glued_refiner": 3}})
    with pytest.raises(ConfigError, match="glued_whole_ratio"):
        Pipeline({"partial": {"glued_whole_ratio": 1.5}})
    with pytest.raises(ConfigError, match="swap_glued"):
        Pipeline({"partial": {"swap_glued": "yes"}})
    with pytest.raises(ConfigError):
        Pipeline({"partial": {"glued_refiner": "no_such_refiner"}})
    with pytest.raises(ConfigError, match="glued_snap_radius"):
        Pipeline({"partial": {"glued_snap_radius": -1.0}})
    assert Pipeline()._glued_refiner.snap_radius == 0.0  # no WKS snapping on a cut mesh, by default
    assert Pipeline().plugin("refine").snap_radius > 0  # ... while the default refiner keeps its own
    assert Pipeline({"partial": {"glued_snap_radius": 0.02}})._glued_refiner.snap_radius == 0.02
    assert Pipeline({"refine": {"use": "none"}})._glued_refiner is None  # nothing to refine with
    assert Pipeline({"partial": {"enabled": False}})._glued_refiner is None
