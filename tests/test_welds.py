"""Glued contacts as handles (hiercorr.welds): genus, handle loops, cuts, and the pipeline's use."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from conftest import DATA, icosphere

from hiercorr import ConfigError, Mesh, Pipeline
from hiercorr.bench.perturb import perturb
from hiercorr.bench.perturb_ops import graph_distances
from hiercorr.welds import cut_handles, cut_prepared, handle_loops, surface_genus

WOLF = DATA / "meshes" / "tosca" / "wolf0.off"


def torus(n_major: int = 40, n_minor: int = 16, r_major: float = 3.0, r_minor: float = 1.0) -> Mesh:
    """A closed triangulated torus (genus 1)."""
    u, v = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a, b = 2 * np.pi * u.ravel() / n_major, 2 * np.pi * v.ravel() / n_minor
    pts = np.column_stack([(r_major + r_minor * np.cos(b)) * np.cos(a),
                           (r_major + r_minor * np.cos(b)) * np.sin(a), r_minor * np.sin(b)])
    idx = lambda i, j: (i % n_major) * n_minor + (j % n_minor)  # noqa: E731
    faces = []
    for i in range(n_major):
        for j in range(n_minor):
            faces += [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)), (idx(i, j), idx(i + 1, j + 1), idx(i, j + 1))]
    return Mesh(pts, np.asarray(faces))


@cache
def _wolf_topology(k: int) -> tuple[Mesh, Mesh]:
    if not WOLF.exists():
        pytest.skip(f"shared data not found at {WOLF}")
    from hiercorr.meshfiles import read_mesh

    null = read_mesh(WOLF)
    return null, perturb(null, "topology", k, seed=0).mesh


def test_genus_of_closed_and_open_surfaces() -> None:
    assert surface_genus(icosphere(2)) == 0
    assert surface_genus(torus()) == 1
    sphere = icosphere(2)  # a hole (boundary loop) is not a handle
    holed = Mesh(sphere.vertices, sphere.faces[1:])
    assert surface_genus(holed) == 0


def test_torus_loops_and_cut() -> None:
    t = torus()
    loops, lengths = handle_loops(t, 0)
    assert len(loops) == 2  # 2g generators
    # the shorter goes around the tube (circumference 2 pi r_minor ~ 6.28), the other around the hole
    assert lengths.min() < 7.0 < lengths.max()
    cut = cut_handles(t, 0)
    assert cut.genus_before == 1 and cut.genus_after == 0 and len(cut.loops) == 1
    assert cut.lengths[0] < 7.0
    assert surface_genus(cut.mesh) == 0 and cut.mesh.n_components == 1
    np.testing.assert_array_equal(cut.mesh.vertices, t.vertices[cut.to_input])
    assert cut_handles(t, 1).loops == ()  # already at the requested genus: nothing cut


def test_a_cut_is_kept_by_mesh_content() -> None:
    from hiercorr.welds import CUT_CACHE_SIZE

    first = cut_handles(torus(), 0)
    assert cut_handles(torus(), 0) is first  # another Mesh object, the same content: no second cut
    assert cut_handles(torus(), 1) is not first  # other arguments: cut (here: nothing) on their own
    other = cut_handles(torus(n_major=36), 0)
    assert other is not first and other.mesh.n_vertices != first.mesh.n_vertices
    for n in range(CUT_CACHE_SIZE + 1):  # older entries fall out, results stay the same
        cut_handles(torus(n_major=30 + n), 0)
    again = cut_handles(torus(), 0)
    assert again is not first and np.array_equal(again.to_input, first.to_input)
    assert not first.loops[0].flags.writeable and not first.to_input.flags.writeable


def test_cut_undoes_generated_welds() -> None:
    """The SHREC'10-style topology transformation glues far parts with bridges; cutting the
    handles the null shape lacks restores its genus and the long surface distances."""
    null, glued = _wolf_topology(3)
    assert surface_genus(glued) > surface_genus(null) == 0
    cut = cut_handles(glued, surface_genus(null))
    assert cut.genus_after == 0 and len(cut.loops) == surface_genus(glued)
    L = np.sqrt(null.area)
    assert cut.mesh.n_vertices > 0.99 * null.n_vertices  # thin bands only
    old = {tuple(sorted(g)) for g in null.faces.tolist()}
    bridges = np.asarray([f for f in glued.faces.tolist() if tuple(sorted(f)) not in old])
    where = np.full(glued.n_vertices, -1)
    where[cut.to_input] = np.arange(cut.to_input.size)
    kept = np.flatnonzero(where >= 0)
    for f in bridges[::6]:  # one face per weld: its vertices lie on both glued parts
        d_null = np.ravel(graph_distances(null, f[:1]))[f]
        far = f[int(np.argmax(d_null))]
        assert d_null.max() >= 0.15 * L and np.ravel(graph_distances(glued, f[:1]))[far] < 0.05 * L
        # kept vertices near each end on the null shape, so that the band the cut removed does not matter
        near0 = kept[np.ravel(graph_distances(null, f[:1]))[kept] < 0.03 * L]
        near1 = kept[np.ravel(graph_distances(null, np.array([far])))[kept] < 0.03 * L]
        d_cut = np.ravel(graph_distances(cut.mesh, where[near0]))[where[near1]]  # nearest of the sources
        assert d_cut.min() > 0.08 * L  # the short-cut is gone


def test_cut_prepared_only_when_the_source_has_more_handles() -> None:
    null, glued = _wolf_topology(3)
    pipe = Pipeline({"keypoints": {"n_points": 40}, "preprocess": {"target_vertices": 3000}})
    a, b = pipe.prepare(glued), pipe.prepare(null)
    solver, clustering = pipe.plugin("geodesics"), pipe.plugin("clustering")
    same, none = cut_prepared(b, b, solver, clustering, leaf_area=0.1, max_depth=6)
    assert same is b and none is None
    cut_a, cut = cut_prepared(a, b, solver, clustering, leaf_area=0.1, max_depth=6)
    assert cut is not None and cut.genus_after == 0
    assert cut_a.geodesics.shape == a.geodesics.shape
    assert np.all(cut_a.geodesics >= a.geodesics - 0.02)  # a cut can only lengthen paths (up to solver noise)
    assert np.max(cut_a.geodesics - a.geodesics) > 0.1  # unit-area units: paths through a weld are long again


def test_weld_cut_config() -> None:
    with pytest.raises(ConfigError, match="weld_cut"):
        Pipeline({"partial": {"enabled": True, "weld_cut": "yes"}})
    assert Pipeline({"partial": {"enabled": True}}).config["partial"]["weld_cut"] is True


def test_partial_mode_cuts_and_reports() -> None:
    null, glued = _wolf_topology(3)
    small = {"keypoints": {"n_points": 40}, "preprocess": {"target_vertices": 3000}}
    plain = Pipeline(small)
    a, b = plain.prepare(glued), plain.prepare(null)
    on = Pipeline({**small, "partial": {"enabled": True}}).match(a, b)
    assert any(w.startswith("source: 4 handles the other shape lacks were cut") for w in on.warnings)
    off = Pipeline({**small, "partial": {"enabled": True, "weld_cut": False}}).match(a, b)
    assert not any("handles" in w for w in off.warnings)
    back = Pipeline({**small, "partial": {"enabled": True}}).match(b, a)  # the glued shape as the target
    assert any(w.startswith("target: 4 handles the other shape lacks were cut") for w in back.warnings)
    assert not any(w.startswith("source: 4 handles") for w in back.warnings)


def test_spectral_distances_skip_the_cut_with_a_warning() -> None:
    null, glued = _wolf_topology(3)
    cfg = {"keypoints": {"n_points": 40}, "preprocess": {"target_vertices": 3000},
           "geodesics": {"use": "spectral"}, "partial": {"enabled": True}}
    result = Pipeline(cfg).match(glued, null)
    assert any(w.startswith("weld cut skipped") for w in result.warnings)


def test_no_orientation_vote_where_welds_were_cut(monkeypatch: pytest.MonkeyPatch) -> None:
    """The tangent frames follow the glued mesh's geodesics, so the partial filter does not
    judge orientation on a pair whose welds were cut; without weld cuts it does."""
    import hiercorr.partial as partial

    seen: list[object] = []
    real = partial.filter_matches
    monkeypatch.setattr(partial, "filter_matches", lambda *a, **k: seen.append(k["triples"]) or real(*a, **k))
    null, glued = _wolf_topology(3)
    small = {"keypoints": {"n_points": 40}, "preprocess": {"target_vertices": 3000}, "refine": {"use": "none"}}
    plain = Pipeline(small)
    a, b = plain.prepare(glued), plain.prepare(null)
    # the wolf stays whole when glued, so the filter runs on its welded pair only when asked
    Pipeline({**small, "partial": {"enabled": True, "glued_whole_filter": True}}).match(a, b)
    Pipeline({**small, "partial": {"enabled": True, "weld_cut": False}}).match(a, b)
    assert seen[0] is None and seen[1] is not None


def test_a_glued_whole_pair_keeps_the_matchers_pairs(monkeypatch: pytest.MonkeyPatch) -> None:
    """A glued pair that is still whole is not a part: every keypoint has a counterpart, so the
    partial filter (made for parts) is skipped and the matcher's own pairs are the answer, unless
    ``glued_whole_filter`` asks for the filter."""
    import hiercorr.partial as partial

    calls: list[int] = []
    real = partial.filter_matches
    monkeypatch.setattr(partial, "filter_matches", lambda *a, **k: calls.append(1) or real(*a, **k))
    null, glued = _wolf_topology(3)
    small = {"keypoints": {"n_points": 40}, "preprocess": {"target_vertices": 3000}, "refine": {"use": "none"}}
    plain = Pipeline(small)
    a, b = plain.prepare(glued), plain.prepare(null)
    pipe = Pipeline({**small, "partial": {"enabled": True}})
    matcher = pipe.plugin("matching")
    found: list[np.ndarray] = []
    real_match = type(matcher).match
    monkeypatch.setattr(type(matcher), "match",
                        lambda self, *x, **k: found.append(np.column_stack([(r := real_match(self, *x, **k)).pairs.source,
                                                                            r.pairs.target])) or r)
    r = pipe.match(a, b)
    assert not calls and len(found) == 1
    assert np.array_equal(r.keypoint_pairs, found[0])
    assert any("kept unfiltered" in w for w in r.warnings)
    back = pipe.match(b, a)  # the glued shape as the target: whole either way round
    assert len(calls) == 0 and any("kept unfiltered" in w for w in back.warnings)
    Pipeline({**small, "partial": {"enabled": True, "glued_whole_filter": True}}).match(a, b)
    assert len(calls) == 1
    with pytest.raises(ConfigError, match="glued_whole_filter"):
        Pipeline({"partial": {"glued_whole_filter": "no"}})
