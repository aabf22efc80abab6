"""The refiners' basis (hiercorr.refine_basis): computed only when a refiner asks, once per
shape, kept beside the prepared-shape cache entry; old (format 2) files still load."""

from __future__ import annotations

import dataclasses
import io
import json
import logging
import pickle

import numpy as np
import pytest

from hiercorr import PreparedShape, spectral
from hiercorr.errors import InvalidMeshError, PreparedShapeError
from hiercorr.pipeline import Pipeline
from hiercorr.refine_basis import basis_path

FAST = {"preprocess": {"target_vertices": 3000}, "spectrum": {"n_eigenpairs": 40, "refine_eigenpairs": 50},
        "keypoints": {"n_points": 60}}
NONE = {**FAST, "refine": {"use": "none"}}


@pytest.fixture(scope="module")
def demo():
    from hiercorr.bench.demo import demo_pair

    return demo_pair()


@pytest.fixture(scope="module")
def basis_of_target(demo):
    """The target's basis computed the plain way: prepare, then extend_spectrum."""
    shape = Pipeline(FAST).prepare(demo.target)
    return spectral.extend_spectrum(shape.mesh.vertices, shape.mesh.faces, shape.spectrum, 50)


@pytest.fixture()
def no_extension(monkeypatch):
    """extend_spectrum made to fail: a test using it proves the basis was not computed."""
    def refuse(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise AssertionError("extend_spectrum must not run here")

    monkeypatch.setattr(spectral, "extend_spectrum", refuse)


def test_a_refine_none_run_never_computes_the_basis(demo, tmp_path, no_extension):
    pipe = Pipeline(NONE, cache_dir=tmp_path)
    a, b = pipe.prepare(demo.source), pipe.prepare(demo.target)
    result = pipe.match(a, b)
    assert result.dense is None and result.timings["refine_basis"] == 0.0
    assert not a.basis.ready and not b.basis.ready and a.basis.origin == b.basis.origin == ""
    assert a.spectrum.k == 40 and a.refine_eigenpairs == 50
    assert "refine_basis" not in a.timings  # no longer a preparation stage
    assert list(tmp_path.glob("*.basis")) == []


def test_cache_miss_computes_and_keeps_it_then_a_hit_reads_it(demo, tmp_path, basis_of_target, monkeypatch):
    first = Pipeline(FAST, cache_dir=tmp_path).match(demo.source, demo.target)
    files = sorted(tmp_path.glob("*.basis"))
    assert len(files) == 2 and first.dense is not None
    assert first.timings["refine_basis"] > 0.0 and first.timings["refine"] >= 0.0
    again = Pipeline(FAST, cache_dir=tmp_path)  # a fresh pipeline: nothing in memory
    monkeypatch.setattr(spectral, "extend_spectrum", lambda *a, **k: pytest.fail("a cache hit must not solve"))
    b = again.prepare(demo.target)
    got = b.refine_spectrum
    assert b.basis.origin == "file" and got.k == 50
    assert np.array_equal(got.eigenvectors, basis_of_target.eigenvectors)  # the same basis, to the bit
    assert np.array_equal(got.eigenvalues, basis_of_target.eigenvalues)
    second = again.match(demo.source, b)
    assert np.array_equal(second.dense, first.dense)


def test_the_basis_is_computed_once_per_shape(demo, monkeypatch):
    calls = []
    real = spectral.extend_spectrum

    def counting(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(spectral, "extend_spectrum", counting)
    shape = Pipeline(FAST).prepare(demo.target)
    assert shape.refine_spectrum is shape.refine_spectrum and len(calls) == 1
    copy = dataclasses.replace(shape, geodesics=shape.geodesics * 0.5)  # e.g. partial mode's rescaled copy
    assert copy.refine_spectrum is shape.refine_spectrum and len(calls) == 1
    assert shape.refine_spectrum.k == 50 and shape.basis.origin == "computed"
    assert np.array_equal(shape.refine_spectrum.eigenvectors[:, :40], shape.spectrum.eigenvectors)


def test_a_bad_basis_file_is_recomputed_with_a_warning(demo, tmp_path, basis_of_target, caplog):
    pipe = Pipeline(NONE, cache_dir=tmp_path)
    shape = pipe.prepare(demo.target)
    path = next(tmp_path.glob("*.npz"))
    assert shape.basis.path == basis_path(path)
    basis_path(path).write_bytes(b"garbage")
    with caplog.at_level(logging.WARNING, logger="hiercorr.refine_basis"):
        got = Pipeline(NONE, cache_dir=tmp_path).prepare(demo.target).refine_spectrum
    assert "not a readable basis file" in caplog.text
    assert np.array_equal(got.eigenvectors, basis_of_target.eigenvectors)
    other = Pipeline({**NONE, "spectrum": {"n_eigenpairs": 40, "refine_eigenpairs": 45}}, cache_dir=tmp_path)
    entry = other.prepare(demo.target)
    basis_path(path).replace(entry.basis.path)  # a 50-eigenpair basis where 45 are expected
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="hiercorr.refine_basis"):
        assert Pipeline(other.config, cache_dir=tmp_path).prepare(demo.target).refine_spectrum.k == 45
    assert "holds another basis" in caplog.text


def _as_format_2(shape: PreparedShape, path):  # type: ignore[no-untyped-def]
    """Save ``shape`` as session 5 did (format 2): the refiners' basis inside the spectrum."""
    shape.save(path)
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    meta = json.loads(bytes(data["meta"]).decode())
    meta["format"] = 2
    del meta["refine_eigenpairs"]
    full = shape.refine_spectrum
    data.update(meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
                eigenvalues=full.eigenvalues, eigenvectors=full.eigenvectors)
    buf = io.BytesIO()
    np.savez_compressed(buf, **data)
    path.write_bytes(buf.getvalue())
    return path


def test_a_format_2_file_loads_with_its_basis(demo, tmp_path, basis_of_target, monkeypatch):
    shape = Pipeline(FAST).prepare(demo.target)
    path = _as_format_2(shape, tmp_path / "old.npz")
    monkeypatch.setattr(spectral, "extend_spectrum", lambda *a, **k: pytest.fail("the old file holds the basis"))
    old = PreparedShape.load(path)
    assert old.spectrum.k == old.descriptor_spectrum.k == 40 and old.refine_eigenpairs == 50
    assert old.basis.origin == "given" and old.basis.ready
    assert np.array_equal(old.spectrum.eigenvectors, shape.spectrum.eigenvectors)
    assert np.array_equal(old.refine_spectrum.eigenvectors, basis_of_target.eigenvectors)
    assert np.array_equal(old.point_descriptors.values, shape.point_descriptors.values)


def test_other_formats_are_refused(demo, tmp_path):
    path = Pipeline(NONE).prepare(demo.target).save(tmp_path / "s.npz")
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    meta = json.loads(bytes(data["meta"]).decode())
    meta["format"] = 1
    data["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(path, **data)
    with pytest.raises(PreparedShapeError, match=r"file format 1; this hiercorr reads formats \[2, 3\]"):
        PreparedShape.load(path)


def test_refine_eigenpairs_0_means_the_prepared_spectrum(demo, no_extension):
    shape = Pipeline({**FAST, "spectrum": {"n_eigenpairs": 40, "refine_eigenpairs": 0}}).prepare(demo.target)
    assert shape.refine_spectrum is shape.spectrum and shape.basis.origin == "prepared"


def test_a_prepared_shape_pickles_with_its_basis_slot(demo):
    shape = Pipeline(NONE).prepare(demo.target)
    back = pickle.loads(pickle.dumps(shape))
    assert back.refine_eigenpairs == 50 and not back.basis.ready
    assert np.array_equal(back.refine_spectrum.eigenvectors, shape.refine_spectrum.eigenvectors)


def test_eigenpairs_take_the_laplacian_built_once(sphere):
    v, f = sphere.vertices, sphere.faces
    lap = spectral.cotangent_laplacian(v, f)
    plain, given = spectral.eigenpairs(v, f, 20), spectral.eigenpairs(v, f, 20, laplacian=lap)
    assert np.array_equal(plain.eigenvectors, given.eigenvectors)
    more = spectral.extend_spectrum(v, f, given, 30, laplacian=lap)
    assert np.array_equal(more.eigenvectors, spectral.extend_spectrum(v, f, plain, 30).eigenvectors)
    with pytest.raises(InvalidMeshError, match=r"sparse \(642, 642\) matrix, got csr_matrix \(641, 641\)"):
        spectral.eigenpairs(v, f, 20, laplacian=lap[:-1, :-1])
    with pytest.raises(InvalidMeshError, match="got ndarray"):
        spectral.extend_spectrum(v, f, given, 30, laplacian=lap.toarray())


def test_bench_rows_report_the_basis_as_its_own_stage():
    from hiercorr.bench.report import COLUMNS, table_by_manifest

    assert "refine_basis_s" in COLUMNS
    rows = [{"method": "h", "manifest": "m", "status": "ok", "refine": 0.5, "refine_basis": r} for r in (1.5, 0.0, 2.0)]
    header, body = table_by_manifest(rows)
    assert body[0][header.index("refine_basis s")] == 3.5 and body[0][header.index("refine s")] == 0.5
