"""The Pipeline: preparation, saving and loading, matching from meshes, paths and prepared shapes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hiercorr import MatchResult, PreparedShape, __version__
from hiercorr.errors import OutputExistsError, PreparedShapeError, TooFewKeypointsError
from hiercorr.pipeline import Pipeline

FAST = {"preprocess": {"target_vertices": 3000}, "spectrum": {"n_eigenpairs": 40, "refine_eigenpairs": 50},
        "keypoints": {"n_points": 60}}


@pytest.fixture(scope="module")
def demo():
    from hiercorr.bench.demo import demo_pair

    return demo_pair()


@pytest.fixture(scope="module")
def pipe():
    return Pipeline(FAST)


@pytest.fixture(scope="module")
def prepared(pipe, demo):
    return pipe.prepare(demo.target)


def test_prepare_fills_every_stage(prepared, demo):
    k = len(prepared.keypoints)
    assert prepared.original is demo.target
    assert prepared.mesh.n_vertices <= 3300
    assert abs(prepared.mesh.area - 1.0) < 1e-9  # working mesh scaled to unit area
    assert prepared.scale == pytest.approx(np.sqrt(demo.target.area), rel=0.05)
    assert 4 <= k <= prepared.n_detected == 60
    assert prepared.geodesics.shape == (k, k) and np.allclose(prepared.geodesics, prepared.geodesics.T)
    assert prepared.region_descriptors.values.shape[0] == k and prepared.region_descriptors.name == "hks"
    assert prepared.point_descriptors.values.shape[0] == k and prepared.point_descriptors.name == "wks"
    assert prepared.tree.root.keypoints.size <= k
    assert prepared.spectrum.k == prepared.descriptor_spectrum.k == prepared.n_descriptor_eigenpairs == 40
    assert prepared.refine_eigenpairs == 50  # the refiners' basis: computed when a refiner asks
    assert set(prepared.timings) >= {"spectrum", "keypoints", "geodesics", "descriptors", "tree"}
    # keypoints map back onto original vertices near them
    orig = demo.target.vertices[prepared.keypoint_vertices_original]
    work = prepared.mesh.vertices[prepared.keypoints.indices] * prepared.scale + demo.target.vertices.mean(0)
    assert np.median(np.linalg.norm(orig - work, axis=1)) < 0.05 * prepared.scale


def test_inputs_are_not_modified(pipe, demo):
    before = demo.target.vertices.copy()
    pipe.prepare(demo.target)
    assert np.array_equal(before, demo.target.vertices)


def test_save_load_round_trip(prepared, pipe, tmp_path):
    path = prepared.save(tmp_path / "shape.npz")
    again = PreparedShape.load(path, expect_version=__version__, expect_config_digest=pipe.prepare_digest)
    assert np.array_equal(again.keypoints.indices, prepared.keypoints.indices)
    assert np.allclose(again.geodesics, prepared.geodesics)
    assert np.allclose(again.point_descriptors.values, prepared.point_descriptors.values)
    assert again.tree.summary() == prepared.tree.summary()
    assert again.spectrum.k == again.descriptor_spectrum.k == 40 and again.refine_eigenpairs == 50
    assert again.area_scale == prepared.area_scale > 0 and again.comparable_scale == prepared.area_scale
    assert pipe.prepare(path).config_digest == prepared.config_digest


def test_refine_eigenpairs_extend_the_basis_without_changing_descriptors(prepared, demo):
    """The refiner's extra eigenpairs come from a second solve (extend_spectrum): the descriptors,
    the keypoints and the tree are those of a preparation without them, to the last bit."""
    alone = Pipeline({**FAST, "spectrum": {"n_eigenpairs": 40, "refine_eigenpairs": 0}}).prepare(demo.target)
    assert alone.spectrum.k == alone.descriptor_spectrum.k == 40
    assert alone.refine_spectrum is alone.spectrum  # 0: no extension
    assert np.array_equal(alone.spectrum.eigenvectors, prepared.descriptor_spectrum.eigenvectors)
    assert prepared.refine_spectrum.k == 50
    assert np.array_equal(prepared.descriptor_spectrum.eigenvectors, prepared.refine_spectrum.eigenvectors[:, :40])
    assert np.array_equal(alone.region_descriptors.values, prepared.region_descriptors.values)
    assert np.array_equal(alone.point_descriptors.values, prepared.point_descriptors.values)
    assert alone.tree.summary() == prepared.tree.summary()


def test_load_refuses_other_version_config_and_corrupt_files(prepared, tmp_path):
    path = prepared.save(tmp_path / "shape.npz")
    with pytest.raises(PreparedShapeError, match="made by hiercorr"):
        PreparedShape.load(path, expect_version="0.0.0")
    with pytest.raises(PreparedShapeError, match="another configuration"):
        PreparedShape.load(path, expect_config_digest="0" * 16)
    with pytest.raises(PreparedShapeError, match="another configuration"):
        Pipeline({**FAST, "keypoints": {"n_points": 61}}).prepare(path)
    broken = tmp_path / "broken.npz"
    broken.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(PreparedShapeError, match="not a readable prepared shape"):
        PreparedShape.load(broken)
    with pytest.raises(PreparedShapeError, match="no prepared shape"):
        PreparedShape.load(tmp_path / "missing.npz")


def test_match_accepts_meshes_paths_and_prepared(pipe, demo, prepared, tmp_path):
    from hiercorr.meshfiles import write_mesh

    src_path = write_mesh(demo.source, tmp_path / "source.off")
    tgt_path = prepared.save(tmp_path / "target.npz")
    r1 = pipe.match(demo.source, prepared)
    r2 = pipe.match(src_path, tgt_path)
    assert isinstance(r1, MatchResult) and len(r1) > 0
    assert np.array_equal(r1.correspondences.source, r2.correspondences.source)
    assert np.array_equal(r1.correspondences.target, r2.correspondences.target)
    c = r1.correspondences
    assert c.source.max() < demo.source.n_vertices and c.target.max() < demo.target.n_vertices
    assert r1.config["keypoints"]["n_points"] == 60
    assert r1.plugin_versions["keypoints:harris3d"] == f"hiercorr {__version__}"
    assert r1.timings["matching"] > 0
    json.dumps(r1.config)  # the resolved config is plain data


def test_cache_reuses_and_rebuilds(demo, tmp_path, monkeypatch):
    pipe = Pipeline(FAST, cache_dir=tmp_path)
    built = []
    real = Pipeline._prepare_mesh

    def counting(self, mesh):  # type: ignore[no-untyped-def]
        built.append(mesh.n_vertices)
        return real(self, mesh)

    monkeypatch.setattr(Pipeline, "_prepare_mesh", counting)
    first = pipe.prepare(demo.target)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1 and len(built) == 1
    second = pipe.prepare(demo.target)
    assert len(built) == 1, "a cache hit must not prepare the shape again"
    assert np.array_equal(first.keypoints.indices, second.keypoints.indices)
    files[0].write_bytes(b"garbage")  # a corrupt entry is rebuilt, not trusted
    third = pipe.prepare(demo.target)
    assert len(built) == 2, "a corrupt entry must be rebuilt"
    assert np.array_equal(first.keypoints.indices, third.keypoints.indices)
    assert PreparedShape.load(files[0]).n_detected == first.n_detected


def test_too_few_keypoints_is_a_clear_error(demo):
    with pytest.raises(TooFewKeypointsError, match="at least 4"):
        Pipeline({**FAST, "keypoints": {"n_points": 3}}).prepare(demo.target)


def test_result_saves_as_csv_and_json_from_python(demo, tmp_path):
    from hiercorr.evaluation import evaluate
    from hiercorr.resultio import read_result

    result = Pipeline({**FAST, "refine": "none"}).match(demo.source, demo.target)
    csv_path = result.save(tmp_path / "pairs.csv")
    src, tgt = read_result(csv_path)
    np.testing.assert_array_equal(src, result.correspondences.source)
    np.testing.assert_array_equal(tgt, result.correspondences.target)
    report = evaluate(demo.target, src, tgt, demo.ground_truth, target_symmetry=demo.symmetry)
    doc = json.loads(result.save(tmp_path / "all.json", report=report).read_text())
    assert doc["error"] == report.to_dict() and len(doc["correspondences"]) == len(result)
    assert report.describe().startswith("geodesic error (Eq. 14)")
    with pytest.raises(OutputExistsError):
        result.save(csv_path)
    with pytest.raises(ValueError, match=".csv or .json"):
        result.save(tmp_path / "pairs.txt")
