"""Tests of the Eq. 14 geodesic error and its SHREC'10 protocol."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from hiercorr import ConfigError, HiercorrError, Mesh
from hiercorr.evaluation import ErrorReport, EvaluationError, evaluate, geodesic_errors

DATA = Path(os.environ.get("HIERCORR_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def _antipodes(mesh: Mesh) -> np.ndarray:
    """The vertex at -v for each vertex v (an icosphere is centrally symmetric)."""
    d, idx = cKDTree(mesh.vertices).query(-mesh.vertices)
    assert d.max() < 1e-9
    return idx.astype(np.int64)


@pytest.mark.parametrize("method", ["fast_marching", "heat"])
def test_geodesics_on_the_unit_sphere(sphere, method):
    anti = _antipodes(sphere)
    src = np.arange(0, sphere.n_vertices, 37)
    d = geodesic_errors(sphere, src, anti[src], method=method)
    np.testing.assert_allclose(d, math.pi, rtol=0.06)  # antipodes are pi apart
    assert np.all(geodesic_errors(sphere, src, src, method=method) == 0.0)


def test_geodesic_errors_unknown_and_bad_input(sphere):
    d = geodesic_errors(sphere, [0, 1], [1, -1])
    assert np.isfinite(d[0]) and d[0] > 0 and np.isnan(d[1])
    with pytest.raises(EvaluationError, match="one length"):
        geodesic_errors(sphere, [0, 1], [1])
    with pytest.raises(EvaluationError, match=r"\[0, 641\]"):
        geodesic_errors(sphere, [0, 642], [1, 2])
    with pytest.raises(EvaluationError, match="integer"):
        geodesic_errors(sphere, [0.5], [1])
    with pytest.raises(EvaluationError, match="geodesic solver plugin"):
        geodesic_errors(sphere, [0], [1], method="nope")
    # any geodesic-solver plugin evaluates (the same registry as the pipeline's)
    fm, dj = (geodesic_errors(sphere, [0, 5], [300, 600], method=m) for m in ("fast_marching", "dijkstra"))
    np.testing.assert_allclose(dj, fm, rtol=0.15)


def test_perfect_matches_score_zero(sphere):
    n = sphere.n_vertices
    y = np.arange(0, n, 5)
    rep = evaluate(sphere, y, y, np.arange(n))
    assert isinstance(rep, ErrorReport)
    assert rep.mean_error == 0.0 and rep.mean_error_normalized == 0.0
    assert rep.n_pairs == rep.n_evaluated == y.size and not rep.flipped
    assert rep.sqrt_area == pytest.approx(math.sqrt(sphere.area))
    np.testing.assert_array_equal(rep.curve([0.0, 0.1]), [1.0, 1.0])


def test_symmetric_flip_scores_zero_when_the_symmetry_is_given(sphere):
    n = sphere.n_vertices
    anti = _antipodes(sphere)
    y = np.arange(0, n, 7)
    x = anti[y]                                  # every match is the "mirror" image
    plain = evaluate(sphere, y, x, np.arange(n))
    assert plain.mean_error == pytest.approx(math.pi, rel=0.06) and not plain.flipped
    assert plain.mean_error_normalized == pytest.approx(plain.mean_error / math.sqrt(sphere.area))
    via_target = evaluate(sphere, y, x, np.arange(n), target_symmetry=anti)
    assert via_target.flipped and via_target.mean_error == 0.0
    via_pairs = evaluate(sphere, y, x, np.arange(n), symmetric_ground_truth=anti)
    assert via_pairs.flipped and via_pairs.mean_error == 0.0
    # the per-source map takes precedence over the target's symmetry map
    both = evaluate(sphere, y, x, np.arange(n), symmetric_ground_truth=np.arange(n), target_symmetry=anti)
    assert not both.flipped and both.mean_error == pytest.approx(plain.mean_error)


def test_min_over_the_two_sums_not_per_pair(sphere):
    n = sphere.n_vertices
    anti = _antipodes(sphere)
    y = np.arange(0, 40)
    x = y.copy()
    x[:10] = anti[y[:10]]                        # 10 flipped, 30 right: the direct sum is smaller
    rep = evaluate(sphere, y, x, np.arange(n), target_symmetry=anti)
    assert not rep.flipped
    assert rep.mean_error == pytest.approx(10 * math.pi / 40, rel=0.06)  # not 0 (a per-pair min)
    assert rep.curve([0.01])[0] == pytest.approx(30 / 40)


def test_unknown_ground_truth_is_skipped(sphere):
    n = sphere.n_vertices
    gt = np.arange(n)
    gt[::2] = -1
    y = np.arange(10)
    x = (y + 1) % n
    rep = evaluate(sphere, y, x, gt)
    assert rep.n_pairs == 10 and rep.n_evaluated == 5
    assert np.isnan(rep.errors[::2]).all() and np.isfinite(rep.errors[1::2]).all()
    assert rep.mean_error == pytest.approx(np.mean(rep.errors[1::2]))
    none = evaluate(sphere, y[::2], x[::2], gt)
    assert none.n_evaluated == 0 and math.isnan(none.mean_error) and np.isnan(none.curve([1.0])).all()


def test_curve_is_monotone_and_reads_normalised_errors(sphere):
    n = sphere.n_vertices
    rng = np.random.default_rng(0)
    y = rng.choice(n, 30, replace=False)
    x = rng.choice(n, 30, replace=False)
    rep = evaluate(sphere, y, x, np.arange(n))
    th = np.linspace(0, 1, 11)
    c = rep.curve(th)
    assert c.shape == th.shape and np.all(np.diff(c) >= 0) and c[-1] == 1.0
    e = rep.errors_normalized
    assert c[5] == pytest.approx(np.mean(e <= 0.5))
    with pytest.raises(ValueError):
        rep.errors[0] = 1.0  # read-only


def test_evaluate_rejects_bad_input(sphere):
    n = sphere.n_vertices
    with pytest.raises(EvaluationError, match="one length"):
        evaluate(sphere, [0, 1], [0], np.arange(n))
    with pytest.raises(EvaluationError, match="source_vertices"):
        evaluate(sphere, [n + 5], [0], np.arange(n))
    with pytest.raises(EvaluationError, match="ground_truth"):
        evaluate(sphere, [0], [0], np.full(n, n + 1))
    with pytest.raises(EvaluationError, match="target_symmetry"):
        evaluate(sphere, [0], [0], np.arange(n), target_symmetry=np.arange(3))
    with pytest.raises(HiercorrError):
        evaluate(sphere, [0], [0], np.arange(n), symmetric_ground_truth=np.arange(n - 1))


def _read_off(path: Path) -> Mesh:
    import potpourri3d as pp3d

    v, f = pp3d.read_mesh(str(path))
    return Mesh(v, f)


def test_wolf_symmetry_flip_on_real_data():
    mesh_path = DATA / "meshes" / "tosca" / "wolf0.off"
    sym_path = DATA / "maps" / "tosca" / "wolf.sym.txt"
    if not (mesh_path.exists() and sym_path.exists()):
        pytest.skip(f"shared data not found at {DATA} (set HIERCORR_DATA to the data folder)")
    mesh = _read_off(mesh_path)
    sym = np.loadtxt(sym_path, comments="#", dtype=np.int64)
    n = mesh.n_vertices
    y = np.arange(0, n, 97)
    rep = evaluate(mesh, y, sym[y], np.arange(n), target_symmetry=sym)
    assert rep.flipped and rep.mean_error == 0.0
    plain = evaluate(mesh, y, sym[y], np.arange(n))
    # mirrored matches are far off without the flip: several percent of sqrt(area) on average
    assert not plain.flipped and plain.mean_error_normalized > 0.05


def test_geodesic_solver_is_built_once_and_honours_disabled_plugins(monkeypatch):
    from hiercorr.evaluation import geodesic_solver
    from hiercorr.registry import DISABLE_ENV

    assert geodesic_solver("heat") is geodesic_solver("heat")
    monkeypatch.setenv(DISABLE_ENV, "geodesic_solver:heat")
    with pytest.raises(ConfigError):
        geodesic_solver("heat")
    monkeypatch.delenv(DISABLE_ENV)
    assert geodesic_solver("heat").name == "heat"


def _bowtie(k: int = 9) -> tuple[Mesh, int, int, int]:
    """Two unit squares, [0,1]^2 and [-1,0]^2, sharing only the corner at the origin (a pinch).

    Returns the mesh, the pinch vertex and the far corners (1, 1) and (-1, -1).
    """
    t = np.linspace(0.0, 1.0, k)
    x, y = np.meshgrid(t, t, indexing="ij")
    quad = np.column_stack([x.ravel(), y.ravel(), np.zeros(k * k)])
    idx = np.arange(k * k).reshape(k, k)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    # the second square: the first turned by half a turn, its origin the first's vertex 0
    second = np.arange(k * k) + k * k - 1
    second[0] = 0
    vertices = np.vstack([quad, -quad[1:]])
    mesh = Mesh(vertices, np.vstack([faces, second[faces]]))
    return mesh, 0, int(idx[-1, -1]), int(second[idx[-1, -1]])


def test_geodesics_pass_through_a_pinch_vertex():
    """A piece hanging on one vertex stays reachable: the repair splits the vertex for the
    solver, the evaluation joins its copies again (each far corner is sqrt(2) from the pinch)."""
    mesh, pinch, far_a, far_b = _bowtie()
    from hiercorr.repair import manifold_report

    assert manifold_report(mesh)["nonmanifold_vertices"] == 1
    d = geodesic_errors(mesh, [far_a, far_a, pinch, far_b, far_a], [far_b, pinch, far_b, far_a, far_a])
    assert np.all(np.isfinite(d))
    assert d[0] == pytest.approx(2 * math.sqrt(2), rel=0.03)
    assert d[1] == pytest.approx(math.sqrt(2), rel=0.03) and d[2] == pytest.approx(math.sqrt(2), rel=0.03)
    assert d[3] == pytest.approx(d[0], rel=1e-6) and d[4] == 0.0
    # within one square the pinch changes nothing: the same distances as on that square alone
    k = 9
    half = Mesh(mesh.vertices[: k * k], mesh.faces[: mesh.n_faces // 2])
    inside = np.array([3, 17, 40, 80])
    assert np.allclose(geodesic_errors(mesh, inside, inside[::-1]), geodesic_errors(half, inside, inside[::-1]))
    rep = evaluate(mesh, [far_a], [far_b], np.arange(mesh.n_vertices))
    assert math.isfinite(rep.mean_error) and rep.mean_error == pytest.approx(2 * math.sqrt(2), rel=0.03)
