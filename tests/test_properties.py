"""Property-based tests (hypothesis): only HiercorrError escapes, results are reproducible, and
rigid motion, uniform scale and vertex permutation give the same (permuted) correspondences."""

from __future__ import annotations

import io
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hiercorr import Mesh
from hiercorr.config import PLUGIN_STAGES, resolve_config
from hiercorr.errors import HiercorrError
from hiercorr.meshfiles import read_mesh
from hiercorr.pipeline import Pipeline
from hiercorr.preprocess import clean_mesh, largest_component
from hiercorr.registry import make_registry
from hiercorr.repair import make_manifold

FUZZ = int(os.environ.get("HIERCORR_FUZZ_EXAMPLES", "2500"))
# a generous time limit: every IQP is solved to proven optimality, so runs repeat exactly
FAST = {"spectrum": {"n_eigenpairs": 30}, "keypoints": {"n_points": 40}, "solver": {"use": "pulp", "time_limit": 60.0}}

coords = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def raw_meshes(draw):
    n = draw(st.integers(0, 30))
    v = draw(arrays(np.float64, (n, 3), elements=st.one_of(st.floats(-10, 10), coords)))
    m = draw(st.integers(0, 40))
    f = draw(arrays(np.int64, (m, 3), elements=st.integers(-2, max(n + 1, 1))))
    return v, f


@settings(max_examples=FUZZ, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw_meshes())
def test_mesh_construction_and_repair_raise_only_hiercorr_errors(data):
    v, f = data
    try:
        mesh = Mesh(v, f)
        for step in (clean_mesh, largest_component, make_manifold):
            mesh = step(mesh).mesh
    except HiercorrError:
        return
    assert np.all(np.isfinite(mesh.vertices))
    assert mesh.faces.min() >= 0 and mesh.faces.max() < mesh.n_vertices


@settings(max_examples=FUZZ, deadline=None)
@given(st.binary(max_size=400), st.sampled_from([".off", ".obj", ".ply", ".stl", ".off.gz"]))
def test_reading_any_bytes_raises_only_hiercorr_errors(tmp_path_factory, content, suffix):
    path = tmp_path_factory.mktemp("fuzz") / f"mesh{suffix}"
    path.write_bytes(content)
    try:
        mesh = read_mesh(path)
    except HiercorrError:
        return
    _check_valid_mesh(mesh)


@st.composite
def text_meshes(draw):
    n = draw(st.integers(0, 8))
    m = draw(st.integers(0, 6))
    lines = ["OFF", f"{n} {m} 0"]
    lines += [" ".join(draw(st.sampled_from(["0", "1", "-2.5", "nan", "1e400", "x"])) for _ in range(3))
              for _ in range(draw(st.integers(0, n + 1)))]
    lines += ["3 " + " ".join(str(draw(st.integers(-1, n + 1))) for _ in range(3))
              for _ in range(draw(st.integers(0, m + 1)))]
    return "\n".join(lines) + "\n"


@settings(max_examples=FUZZ, deadline=None)
@given(text_meshes())
def test_reading_off_like_text_raises_only_hiercorr_errors(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("off") / "m.off"
    path.write_text(text)
    try:
        mesh = read_mesh(path)
    except HiercorrError:
        return
    _check_valid_mesh(mesh)
    assert mesh.n_vertices <= int(text.splitlines()[1].split()[0])  # never more than declared


def _check_valid_mesh(mesh: Mesh) -> None:
    """What a successful read promises: a non-empty triangle mesh of finite float64 vertices
    whose faces index existing vertices (degenerate faces are kept as read; cleaning drops them)."""
    assert mesh.n_faces >= 1 and mesh.faces.shape[1] == 3
    assert mesh.vertices.dtype == np.float64 and np.all(np.isfinite(mesh.vertices))
    assert mesh.faces.min() >= 0 and mesh.faces.max() < mesh.n_vertices


REGISTRY = make_registry(entry_points=False)
values = st.one_of(st.none(), st.booleans(), st.integers(-5, 500), st.floats(allow_nan=True),
                   st.text(max_size=8), st.lists(st.integers(), max_size=2))


@st.composite
def configs(draw):
    cfg = {}
    for stage in draw(st.lists(st.sampled_from(["keypoints", "solver", "matching", "clustering", "spectrum",
                                                "preprocess", "density", "tree", "bogus"]), max_size=3)):
        section = {}
        if stage in ("keypoints", "solver", "matching", "clustering") and draw(st.booleans()):
            kind = {"keypoints": "keypoint_detector", "solver": "iqp_solver", "matching": "matcher",
                    "clustering": "clusterer"}[stage]
            name = draw(st.sampled_from(REGISTRY.available(kind) + ["nope"]))
            section["use"] = name
            if name != "nope":
                params = list(REGISTRY.get(kind, name).defaults())
                for p in draw(st.lists(st.sampled_from(params + ["zzz"]), max_size=2)):
                    section[p] = draw(values)
        else:
            section[draw(st.sampled_from(["target_vertices", "n_eigenpairs", "cutoff", "leaf_area", "clean"]))] = draw(values)
        cfg[stage] = section
    return cfg


@settings(max_examples=FUZZ, deadline=None)
@given(configs())
def test_any_config_resolves_or_raises_a_hiercorr_error(cfg):
    try:
        out = resolve_config(cfg, REGISTRY)
    except HiercorrError:
        return
    for stage, kind in PLUGIN_STAGES.items():  # every stage resolved to an available plugin
        assert out[stage]["use"] in REGISTRY.available(kind)
    assert resolve_config(out, REGISTRY) == out  # a resolved config is a fixed point


@st.composite
def small_shapes(draw):
    from conftest import icosphere

    base = icosphere(draw(st.integers(2, 3)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    stretch = rng.uniform(0.3, 3.0, size=3)
    v = base.vertices * stretch + rng.normal(scale=draw(st.floats(0, 0.05)), size=base.vertices.shape)
    keep = rng.random(base.n_faces) > draw(st.floats(0, 0.3))
    return Mesh(v, base.faces[keep])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_shapes(), st.sampled_from(["hierarchical", "flat"]), st.sampled_from(["pulp", "lap", "game"]))
def test_the_pipeline_on_random_shapes_raises_only_hiercorr_errors(mesh, matcher, solver):
    pipe = Pipeline({**FAST, "matching": matcher, "solver": solver})
    try:
        result = pipe.match(mesh, mesh)
    except HiercorrError:
        return
    c = result.correspondences
    assert len(c) >= 1 and c.source.shape == c.target.shape == c.cost.shape
    assert c.source.min() >= 0 and c.source.max() < mesh.n_vertices
    assert c.target.min() >= 0 and c.target.max() < mesh.n_vertices
    assert np.all(np.isfinite(c.cost))
    # each source keypoint is matched once (two keypoints may share an original vertex where
    # the repair split a non-manifold vertex)
    assert np.unique(result.keypoint_pairs[:, 0]).size == len(c)


# -- reproducibility and invariance (on the demo pair, no decimation) ------------------------
@pytest.fixture(scope="module")
def demo():
    from hiercorr.bench.demo import demo_pair

    return demo_pair()


@pytest.fixture(scope="module")
def reference(demo):
    return Pipeline(FAST).match(demo.source, demo.target)


def _csv(result) -> bytes:
    from hiercorr.resultio import correspondence_rows

    buf = io.StringIO()
    for r in correspondence_rows(result):
        buf.write(f"{r['source_vertex']},{r['target_vertex']},{r['level']},{r['cost']!r}\n")
    return buf.getvalue().encode()


def _pairs(result) -> set[tuple[int, int]]:
    c = result.correspondences
    return set(zip(c.source.tolist(), c.target.tolist()))


@pytest.mark.slow
def test_same_input_gives_byte_identical_output(demo, reference):
    again = Pipeline(FAST).match(demo.source, demo.target)
    assert _csv(again) == _csv(reference)


@pytest.mark.slow
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(-np.pi, np.pi), st.floats(0.01, 100.0), st.integers(0, 2**32 - 1))
def test_rigid_motion_and_scale_give_the_same_correspondences(demo, reference, angle, scale, seed):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    move = lambda m: Mesh(scale * m.vertices @ rot.T + rng.normal(size=3), m.faces)  # noqa: E731
    moved = Pipeline(FAST).match(move(demo.source), move(demo.target))
    assert _pairs(moved) == _pairs(reference)


@pytest.mark.slow
def test_vertex_permutation_gives_the_permuted_correspondences(demo, reference):
    rng = np.random.default_rng(11)
    perm = rng.permutation(demo.source.n_vertices)  # new vertex i is old vertex perm[i]
    inverse = np.argsort(perm)
    permuted = Mesh(demo.source.vertices[perm], inverse[demo.source.faces])
    result = Pipeline(FAST).match(permuted, demo.target)
    c = result.correspondences
    assert set(zip(perm[c.source].tolist(), c.target.tolist())) == _pairs(reference)
