"""The refine stage (issue 12): functional-map numerics, the refiners, the dense map in the
pipeline, its file format, evaluation, pictures, CLI and bench."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from hiercorr import Pipeline
from hiercorr.conformance import ConformanceError, check_refiner, refiner_fixture
from hiercorr.errors import ConfigError, HiercorrError, RefinementError
from hiercorr.evaluation import EvaluationError, dense_sample, evaluate_dense
from hiercorr.fmap import (
    FunctionalMapError,
    candidate_lists,
    fit_functional_map,
    grid_sample,
    local_nearest_rows,
    nearest_rows,
    sample_spacing,
    uncovered_share,
    zoomout,
)
from hiercorr.registry import make_registry
from hiercorr.results import Correspondences, KeypointMatches, MatchResult


@pytest.fixture(scope="module")
def fixture():
    return refiner_fixture()


# -- numerics --------------------------------------------------------------------------------
def test_nearest_rows_is_exact():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    q, b = rng.standard_normal((3000, 12)), rng.standard_normal((700, 12))
    _, want = cKDTree(b).query(q)
    assert np.array_equal(nearest_rows(q, b), want)


def test_nearest_rows_rejects_mismatched_dimensions():
    with pytest.raises(FunctionalMapError, match="query"):
        nearest_rows(np.zeros((3, 4)), np.zeros((5, 3)))


def test_grid_sample_is_spread_distinct_and_near_the_size():
    rng = np.random.default_rng(1)
    p = rng.standard_normal((20000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    s = grid_sample(p, 1000)
    assert np.unique(s).size == s.size
    assert abs(s.size - 1000) <= 150
    assert np.array_equal(s, grid_sample(p, 1000))
    assert np.array_equal(grid_sample(p[:50], 100), np.arange(50))


def test_local_search_with_every_candidate_equals_the_global_search():
    rng = np.random.default_rng(2)
    q, b = rng.standard_normal((200, 5)), rng.standard_normal((60, 5))
    cand = np.arange(60)[None, :]
    assert np.array_equal(local_nearest_rows(q, b, cand, np.zeros(200, np.int64)), nearest_rows(q, b))


def test_local_search_groups_queries_by_list_and_the_start_skips_the_coarse_search():
    from hiercorr.fmap import sampled_pointwise_map

    rng = np.random.default_rng(5)
    pts = rng.standard_normal((400, 3))
    phi_a, phi_b = rng.standard_normal((300, 6)), rng.standard_normal((400, 6))
    samples = grid_sample(pts, 60)
    cand = candidate_lists(pts, samples, 4)
    c = np.eye(6)
    start = rng.integers(0, samples.size, size=300)
    got = local_nearest_rows(phi_a, phi_b, cand, start)
    for i in range(0, 300, 37):  # one query at a time, by brute force over its own list
        row = cand[start[i]][cand[start[i]] >= 0]
        assert got[i] == row[np.argmin(np.sum((phi_b[row] - phi_a[i]) ** 2, axis=1))]
    coarse = nearest_rows(phi_a, phi_b[samples])
    assert np.array_equal(sampled_pointwise_map(c, phi_a, phi_b, samples, cand, start=coarse),
                          sampled_pointwise_map(c, phi_a, phi_b, samples, cand))


def test_candidate_lists_cover_every_point():
    rng = np.random.default_rng(3)
    p = rng.random((2000, 3))
    samples = grid_sample(p, 100)
    cand = candidate_lists(p, samples, 1)
    assert set(cand[cand >= 0].tolist()) == set(range(2000)) or cand.shape[1] < np.bincount(
        np.argmin(((p[:, None] - p[samples][None]) ** 2).sum(-1), axis=1)).max()


def test_fit_recovers_a_known_map():
    rng = np.random.default_rng(4)
    k, d = 10, 40
    q, _ = np.linalg.qr(rng.standard_normal((k, k)))
    lam = np.sort(rng.random(k))
    b = rng.standard_normal((k, d))
    c = fit_functional_map(q @ b, b, lam, lam, w_lap=0.0)
    assert np.allclose(c, q, atol=1e-6)


def test_stacked_fits_are_the_fits_one_by_one():
    rng = np.random.default_rng(5)
    la, lb = np.sort(rng.random(12)), np.sort(rng.random(12))
    a, b = rng.standard_normal((9, 12, 8)), rng.standard_normal((9, 12, 8))
    stacked = fit_functional_map(a, b, la, lb, w_lap=1.0)
    assert stacked.shape == (9, 12, 12)
    for r in range(9):
        assert np.allclose(stacked[r], fit_functional_map(a[r], b[r], la, lb, w_lap=1.0), rtol=0, atol=1e-12)
    with pytest.raises(FunctionalMapError, match="stacked"):
        fit_functional_map(a, b[0], la, lb, w_lap=1.0)


def test_weighted_fit_counts_a_row_of_weight_two_as_two_rows():
    from hiercorr.fmap import functional_map_from_pointwise

    rng = np.random.default_rng(7)
    a, b = rng.standard_normal((50, 6)), rng.standard_normal((50, 6))
    w = np.ones(50)
    w[:10] = 2.0
    twice = functional_map_from_pointwise(np.concatenate([a, a[:10]]), np.concatenate([b, b[:10]]))
    assert np.allclose(functional_map_from_pointwise(a, b, w), twice, rtol=0, atol=1e-12)
    assert not np.allclose(functional_map_from_pointwise(a, b), twice, rtol=0, atol=1e-6)


def test_nearest_rows_of_float32_rows_and_one_base_row():
    rng = np.random.default_rng(6)
    q = rng.standard_normal((2500, 30)).astype(np.float32)
    b = rng.standard_normal((400, 30)).astype(np.float32)
    want = np.argmin(((q[:, None, :].astype(np.float64) - b[None].astype(np.float64)) ** 2).sum(-1), axis=1)
    assert np.mean(nearest_rows(q, b) == want) > 0.999  # float32 rounding of near-ties only
    assert np.array_equal(nearest_rows(q, b[:1]), np.zeros(2500, dtype=np.int64))


def test_zoomout_keeps_the_identity_of_a_shape_with_itself(fixture):
    a = fixture[1]
    phi = a.spectrum.eigenvectors
    s = grid_sample(a.mesh.vertices, 400)
    c = zoomout(np.eye(10), phi[s], phi[s], 30, 5)
    assert c.shape == (30, 30)
    assert np.allclose(np.abs(np.diag(c)), 1.0, atol=0.05)
    with pytest.raises(FunctionalMapError, match="exceeds"):
        zoomout(np.eye(10), phi[s], phi[s], 500, 5)


# -- refiners --------------------------------------------------------------------------------
def test_every_registered_refiner_conforms(fixture):
    reg = make_registry()
    assert {"none", "fmap"} <= set(reg.available("refiner"))
    for name in reg.available("refiner"):
        check_refiner(reg.create("refiner", name), fixture=fixture)


def test_fmap_refiner_maps_the_isometric_twin_closely(fixture):
    from hiercorr.conformance import _seed

    a, b, truth = fixture
    out = make_registry().create("refiner", "fmap", {"pin_landmarks": False}).refine(
        a, b, _seed(a, b, truth, len(a.keypoints), wrong=False, seed=0))
    err = np.linalg.norm(b.mesh.vertices[out] - b.mesh.vertices[truth], axis=1)
    assert err.mean() < 0.03  # unit area; the twin is bent, and 1,500 vertices are coarse
    assert np.median(err) < 0.03


def test_the_two_starts_on_two_threads_give_the_map_of_one_thread(fixture, monkeypatch):
    """The starts are independent: the map is the same to the bit on one or two threads (and on
    a machine of one core, where the refiner runs them one after the other)."""
    from hiercorr.conformance import _seed
    from hiercorr.plugins.refiners import FunctionalMapRefiner, landmark_vertices

    a, b, truth = fixture
    seed = _seed(a, b, truth, len(a.keypoints), wrong=True, seed=1)
    pa, pb = landmark_vertices(a, b, seed)
    assert not np.array_equal(FunctionalMapRefiner(snap_radius=0.06)._snapped(a, b, pa, pb), pb)  # two starts
    one = FunctionalMapRefiner(threads=1, snap_radius=0.06).refine(a, b, seed)
    assert np.array_equal(FunctionalMapRefiner(threads=2, snap_radius=0.06).refine(a, b, seed), one)
    monkeypatch.setattr("os.cpu_count", lambda: 1)
    assert np.array_equal(FunctionalMapRefiner(threads=2, snap_radius=0.06).refine(a, b, seed), one)
    with pytest.raises(ConfigError, match="threads"):
        FunctionalMapRefiner(threads=0)


def test_conformance_catches_a_broken_refiner(fixture):
    @dataclass(frozen=True, kw_only=True)
    class ShortMap:
        """A refiner that forgets vertices."""

        name: ClassVar[str] = "short"

        def refine(self, source, target, matches):
            return np.zeros(source.mesh.n_vertices - 1, dtype=np.int64)

    @dataclass(frozen=True, kw_only=True)
    class Crashes:
        """A refiner that fails on an empty seed with a bare error."""

        name: ClassVar[str] = "crashes"

        def refine(self, source, target, matches):
            if len(matches.pairs) == 0:
                raise IndexError("no pairs")
            return np.asarray(target.from_original[:0].tolist() + [0] * source.mesh.n_vertices)[
                : source.mesh.n_vertices]

    with pytest.raises(ConformanceError, match="must return None"):
        check_refiner(ShortMap(), fixture=fixture)
    with pytest.raises(ConformanceError):
        check_refiner(Crashes(), fixture=fixture)


def test_fmap_parameters_are_validated():
    reg = make_registry()
    with pytest.raises(ConfigError, match="k_final"):
        reg.create("refiner", "fmap", {"k_init": 30, "k_final": 20})
    with pytest.raises(ConfigError):
        reg.create("refiner", "fmap", {"sample": 2})


def test_fmap_refiner_without_seed_raises_its_error(fixture):
    from hiercorr.conformance import _seed

    a, b, truth = fixture
    with pytest.raises(RefinementError, match="at least one"):
        make_registry().create("refiner", "fmap").refine(a, b, _seed(a, b, truth, 0, wrong=False, seed=0))


# -- the pipeline's dense map ------------------------------------------------------------------
@pytest.fixture(scope="module")
def matched(fixture):
    a, b, _ = fixture
    dense = Pipeline({"preprocess": {"target_vertices": 15000}}).match(a, b)
    sparse = Pipeline({"refine": "none", "preprocess": {"target_vertices": 15000}}).match(a, b)
    return a, b, dense, sparse


def test_dense_map_covers_every_original_source_vertex(matched):
    a, b, dense, sparse = matched
    d = dense.dense
    assert d.shape == (a.original.n_vertices,) and d.dtype == np.int64 and not d.flags.writeable
    assert d.min() >= 0 and d.max() < b.original.n_vertices
    c = dense.correspondences
    assert np.array_equal(c.target, d[c.source])  # the sparse pairs re-read from the dense map
    kp = dense.keypoint_pairs  # the seed is the matcher's pairs (the matcher itself may vary
    # from run to run under its solver time limit, so compare within one result)
    assert np.array_equal(dense.seed.source, a.keypoint_vertices_original[kp[:, 0]])
    assert np.array_equal(dense.seed.target, b.keypoint_vertices_original[kp[:, 1]])
    assert np.array_equal(c.source, dense.seed.source)
    assert "refine" in dense.timings
    assert sparse.dense is None and sparse.seed is None


def test_dense_map_is_about_as_accurate_as_its_seed_on_the_demo_pair(matched, fixture):
    from hiercorr.bench.demo import demo_pair
    from hiercorr.evaluation import evaluate

    a, b, dense, _ = matched
    pair = demo_pair(resolution=1500)
    rep = evaluate_dense(b.original, dense.dense, pair.ground_truth, target_symmetry=pair.symmetry, sample=0)
    seed = evaluate(b.original, dense.seed.source, dense.seed.target, pair.ground_truth,
                    target_symmetry=pair.symmetry)
    assert rep.n_pairs == a.original.n_vertices
    # at 1,500 vertices the matcher's seed is poor (0.17 x sqrt(area)); the dense map of every
    # vertex must not be much worse than the seed's pairs
    assert rep.mean_error_normalized < 1.3 * seed.mean_error_normalized + 0.02


def test_match_result_rejects_a_bad_dense_map():
    with pytest.raises(HiercorrError, match="dense"):
        MatchResult(Correspondences.empty(), np.zeros((0, 2)), dense=np.array([0.5, 1.0]))


# -- evaluation --------------------------------------------------------------------------------
def test_dense_sample_is_fixed_and_sorted():
    s = dense_sample(10000, 500, 0)
    assert s.size == 500 and np.all(np.diff(s) > 0)
    assert np.array_equal(s, dense_sample(10000, 500, 0))
    assert not np.array_equal(s, dense_sample(10000, 500, 1))
    assert np.array_equal(dense_sample(20, 500), np.arange(20))


def test_evaluate_dense_of_the_true_map_is_zero(fixture):
    b = fixture[1].original
    n = b.n_vertices
    rep = evaluate_dense(b, np.arange(n), np.arange(n), sample=100)
    assert rep.mean_error == 0.0 and rep.n_pairs == 100
    with pytest.raises(EvaluationError, match="one entry per source vertex"):
        evaluate_dense(b, np.arange(n - 1), np.arange(n))


# -- files, pictures, CLI ----------------------------------------------------------------------
def test_dense_map_file_round_trip(matched, tmp_path):
    from hiercorr.mapfiles import read_vertex_map, write_vertex_map

    d = matched[2].dense
    write_vertex_map(d, tmp_path / "map.txt", header="dense")
    assert np.array_equal(read_vertex_map(tmp_path / "map.txt", n_vertices=d.size), d)


def test_colour_transfer_pictures(matched, tmp_path):
    a, b, dense, _ = matched
    png = dense.plot(a, b, tmp_path / "dense.png", html=tmp_path / "dense.html")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "vertexcolor" in (tmp_path / "dense.html").read_text()[:3_000_000] or \
        (tmp_path / "dense.html").stat().st_size > 100_000


def test_cli_writes_the_dense_map(tmp_path, capsys):
    from hiercorr import cli
    from hiercorr.bench.demo import demo_pair_files
    from hiercorr.mapfiles import read_vertex_map
    from hiercorr.meshfiles import read_mesh

    files = demo_pair_files(tmp_path / "pair", resolution=800)
    src, tgt = str(files["source"]), str(files["target"])
    out = tmp_path / "map.txt"
    code = cli.main(["match", src, tgt, "--dense", str(out), "-o", str(tmp_path / "r.json"),
                     "--ground-truth", str(files["ground_truth"])])
    text = capsys.readouterr().out
    assert code == 0 and "dense map" in text
    d = read_vertex_map(out)
    assert d.size == read_mesh(src).n_vertices
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["dense"] == d.tolist() and "dense_error" in doc
    cfg = tmp_path / "none.toml"
    cfg.write_text('refine = "none"\n')
    code = cli.main(["match", src, tgt, "--config", str(cfg), "--dense", str(tmp_path / "m2.txt")])
    assert code != 0
    assert "dense map" in capsys.readouterr().err


# -- bench ----------------------------------------------------------------------------------
def test_bench_skips_pyfm_when_missing(monkeypatch, tmp_path):
    from hiercorr.bench import peers
    from hiercorr.bench import runner as bench

    monkeypatch.setattr(peers, "pyfm_available", lambda: False)
    said = []
    rows = bench.run_peers([], ["pyfm"], tmp_path, executor=None, echo=said.append)
    assert rows == [] and any("pyFM is not installed" in s for s in said)


def test_bench_report_has_dense_columns(tmp_path):
    from hiercorr.bench.report import COLUMNS, table_by_manifest, write_reports

    assert {"dense_error_normalised", "seed_error_normalised", "refine_s"} <= set(COLUMNS)
    rows = [{"method": "hierarchical", "manifest": "m", "source": "a", "target": "b", "transformation": "iso",
             "strength": None, "status": "ok", "M": 3, "error_normalised": 0.02, "seed_error_normalised": 0.02,
             "dense_error_normalised": 0.01, "refine": 0.4},
            {"method": "pyfm", "manifest": "m", "source": "a", "target": "b", "transformation": "iso",
             "strength": None, "status": "ok", "M": 0, "dense_error_normalised": 0.03, "refine": 2.0}]
    h, body = table_by_manifest(rows)
    assert [r[1] for r in body] == ["hierarchical", "pyfm"] and body[0][4] == 0.01
    write_reports(rows, tmp_path)
    assert "dense" in (tmp_path / "summary.md").read_text()


def test_the_plugin_authors_refiner_example_conforms(fixture):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "plugin-authors.md").read_text()
    code = text.split("## A third-party refiner")[1].split("```python")[1].split("```")[0]
    ns: dict = {}
    exec(compile(code, "plugin-authors.md", "exec", dont_inherit=True), ns)
    check_refiner(ns["HeatSignatureRefiner"](), fixture=fixture)


def test_bench_runs_ours_and_pyfm_side_by_side(tmp_path):
    pytest.importorskip("pyFM")
    from hiercorr.bench.demo import demo_pair_files
    from hiercorr.bench.runner import run_bench

    files = demo_pair_files(tmp_path, resolution=800)
    manifest = tmp_path / "demo.json"
    manifest.write_text(json.dumps({
        "name": "demo", "shapes": {"s": {"mesh": files["source"].name}, "t": {"mesh": files["target"].name}},
        "pairs": [{"source": "s", "target": "t", "ground_truth": files["ground_truth"].name,
                   "transformation": "isometry"}]}))
    out = run_bench([str(manifest)], tmp_path / "out", methods=["hierarchical", "pyfm"])
    rows = {r["method"]: r for r in map(json.loads, (out / "results.jsonl").read_text().splitlines())}
    assert rows["hierarchical"]["status"] == "ok" and rows["pyfm"]["status"] == "ok"
    for r in rows.values():
        assert 0.0 <= r["dense_error_normalised"] < 1.0 and r["dense_n_evaluated"] == 500
    assert rows["pyfm"]["peer_timings"]["zoomout"] > 0
    assert "pyfm" in (out / "summary.md").read_text()


def test_grid_sample_is_invariant_to_rigid_motion_scale_and_permutation():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(3000, 3)) * np.array([3.0, 1.5, 0.5])
    p[:, 0] += 0.3 * p[:, 1] ** 2  # no symmetry, so the principal frame is well defined
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    moved = 7.5 * p @ q.T + np.array([10.0, -3.0, 2.0])
    perm = rng.permutation(len(p))
    assert np.array_equal(grid_sample(p, 400), grid_sample(moved, 400))
    assert np.array_equal(np.sort(perm[grid_sample(p[perm], 400)]), grid_sample(p, 400))


def test_orientation_rounds_repair_a_map_half_sent_to_the_mirror_twin(fixture):
    """Half the seed pairs sent to their mirror twins and no consensus to drop them: the fitted
    map reverses a region; the orientation rounds restart it from the part that keeps the
    orientation and bring it back towards the true map."""
    from scipy.spatial import cKDTree

    a, b, truth = fixture
    xb = b.mesh.vertices
    twin = cKDTree(xb).query(xb * np.array([-1.0, 1.0, 1.0]))[1]  # the demo figure is mirror-symmetric
    images = truth[a.keypoints.indices]
    images = np.where(xb[images, 0] < 0, twin[images], images)
    tgt = np.asarray(cKDTree(xb[b.keypoints.indices]).query(xb[images])[1], dtype=np.int64)
    z = np.zeros(tgt.size)
    seed = KeypointMatches(Correspondences(np.arange(tgt.size), tgt, z.astype(np.int64), z))
    reg = make_registry()
    errors = {}
    for rounds in (0, 2):
        out = reg.create("refiner", "fmap", {"consensus": 0, "pin_landmarks": False,
                                             "orientation_rounds": rounds}).refine(a, b, seed)
        errors[rounds] = float(np.linalg.norm(xb[out] - xb[truth], axis=1).mean())
    assert errors[2] < 0.7 * errors[0]


def test_uncovered_share_sees_a_map_that_is_not_onto(fixture):
    b = fixture[1]
    pts = b.mesh.vertices
    samples = grid_sample(pts, 500)
    assert uncovered_share(pts, samples, samples) == 0.0
    half = samples[pts[samples, 0] > np.median(pts[samples, 0])]
    folded = np.where(pts[samples, 0] > np.median(pts[samples, 0]), samples, half[0])
    assert 0.4 < uncovered_share(pts, samples, folded) < 0.6
    spacing = sample_spacing(pts, samples)
    assert 0.5 * np.sqrt(b.mesh.area / samples.size) < spacing < 2.0 * np.sqrt(b.mesh.area / samples.size)
    assert uncovered_share(pts, samples, folded, spacing) == uncovered_share(pts, samples, folded)
    with pytest.raises(FunctionalMapError, match="target samples"):
        uncovered_share(pts, samples[:1], samples)
    with pytest.raises(FunctionalMapError, match="sample spacing"):
        sample_spacing(pts, samples[:1])


def test_the_adjoint_and_direct_forms_agree_for_an_orthogonal_map_only():
    from hiercorr.fmap import pointwise_map

    rng = np.random.default_rng(4)
    phi_a, phi_b = rng.standard_normal((300, 8)), rng.standard_normal((200, 8))
    q, _ = np.linalg.qr(rng.standard_normal((8, 8)))
    assert np.array_equal(pointwise_map(q, phi_a, phi_b), pointwise_map(q, phi_a, phi_b, adjoint=False))
    slanted = q @ np.diag(np.linspace(0.2, 1.0, 8))  # a partial shape's map shrinks directions
    assert np.array_equal(pointwise_map(slanted, phi_a, phi_b, adjoint=False), nearest_rows(phi_a @ slanted, phi_b))
    assert not np.array_equal(pointwise_map(slanted, phi_a, phi_b), pointwise_map(slanted, phi_a, phi_b, adjoint=False))



def _symmetric_bumped_ellipsoid():
    """A mesh symmetric under x -> -x with no other symmetry, and each vertex's mirror twin."""
    from types import SimpleNamespace

    from scipy.spatial import cKDTree

    from hiercorr.conformance import icosphere
    from hiercorr.mesh import Mesh

    sph = icosphere(4)
    u = sph.vertices / np.linalg.norm(sph.vertices, axis=1, keepdims=True)
    bumps = np.array([[0.6, 0.5, 0.5], [0.5, -0.6, 0.2], [0.3, 0.1, -0.9], [0.1, 0.9, -0.3], [0.1, -0.7, 0.6]])
    bumps /= np.linalg.norm(bumps, axis=1, keepdims=True)
    bumps = np.vstack([bumps, bumps * np.array([-1.0, 1.0, 1.0])])
    heights = np.tile([0.5, 0.35, 0.45, 0.3, 0.25], 2)
    r = 1.0 + (heights * np.exp(-np.sum((u[:, None] - bumps[None]) ** 2, axis=2) / 0.08)).sum(axis=1)
    v = u * r[:, None] * np.array([1.0, 1.6, 0.8])
    twin = np.asarray(cKDTree(v).query(v * np.array([-1.0, 1.0, 1.0]))[1], dtype=np.int64)
    return SimpleNamespace(mesh=Mesh(v, sph.faces)), twin


def test_mirror_restarts_prefer_a_clean_mirror_map_to_one_half_on_each_side():
    """The judge of the orientation rounds: a map half on each side of a symmetric shape is
    worse than the clean whole-shape mirror (the symmetric ambiguity SHREC'10 accepts); with
    ``mirror_restarts`` the rounds try the reversed part as a seed and keep the mirror, without
    it they keep the mixed map (no orientation-keeping restart is better here)."""
    from hiercorr.plugins.refiners import FunctionalMapRefiner

    shape, twin = _symmetric_bumped_ellipsoid()
    x = shape.mesh.vertices
    samples = grid_sample(x, 600)
    mixed = np.where(x[samples, 1] > 0, samples, twin[samples])  # one half direct, the other mirrored
    tried = []

    def restart(images, trusted, k):
        """Seeded by the mirrored half only: the clean mirror (marked by C = 1); else the mixed map."""
        from_mirror = bool(np.all(x[samples[trusted], 1] <= 0.05))
        tried.append(from_mirror)
        return np.full((k, k), float(from_mirror)), twin[samples] if from_mirror else mixed

    def finish(c):
        return np.full((80, 80), c[0, 0]), twin[samples] if c[0, 0] == 1.0 else mixed

    for mirror in (False, True):
        tried.clear()
        ref = FunctionalMapRefiner(mirror_restarts=mirror, restart_k=(4,))
        judge = ref._judge(shape, shape, samples, samples)
        c, restarted, defect, score = ref._orientation_rounds(judge, judge(mixed), samples, np.full((80, 80), 2.0),
                                                              mixed, restart, finish)
        assert restarted is mirror and any(tried) is mirror
        assert defect == (judge(twin[samples])[0] if mirror else judge(mixed)[0])
        assert np.array_equal(score, judge(twin[samples] if mirror else mixed)[2])  # the kept map's own scores
        assert c[0, 0] == (1.0 if mirror else 2.0)


def test_polish_steps_on_the_dense_map_sharpen_it(fixture):
    """ZoomOut steps on every source vertex beyond k_final bring a map from exact seeds closer
    to the truth than the sampled ZoomOut alone; () is the third session's refiner."""
    from hiercorr.conformance import _seed

    a, b, truth = fixture
    xb = b.mesh.vertices
    seed = _seed(a, b, truth, 40, wrong=False, seed=0)
    reg = make_registry()
    err = {pk: float(np.linalg.norm(xb[reg.create("refiner", "fmap", {"polish_k": list(pk)}).refine(a, b, seed)]
                                    - xb[truth], axis=1).mean()) for pk in ((), (90, 100))}
    assert err[(90, 100)] < err[()]
    uniform = reg.create("refiner", "fmap", {"polish_area_weights": False}).refine(a, b, seed)
    weighted = reg.create("refiner", "fmap").refine(a, b, seed)  # the default: fits weighted by vertex areas
    assert not np.array_equal(uniform, weighted)
    for out in (uniform, weighted):
        assert float(np.linalg.norm(xb[out] - xb[truth], axis=1).mean()) < 0.03
    with pytest.raises(ConfigError, match="polish_area_weights"):
        reg.create("refiner", "fmap", {"polish_area_weights": "yes"})
    with pytest.raises(ConfigError, match="polish_k"):
        reg.create("refiner", "fmap", {"polish_k": [1]})
