"""The reflection of a symmetric shape, found from its spectrum, and the refiner that uses it to
turn a clean mirror answer into the direct one."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_refine import _symmetric_bumped_ellipsoid

from hiercorr.conformance import _seed, icosphere, refiner_fixture
from hiercorr.errors import ConfigError, OrientationError
from hiercorr.fmap import grid_sample
from hiercorr.orientation import outward_sign
from hiercorr.registry import make_registry
from hiercorr.results import Correspondences, KeypointMatches
from hiercorr.spectral import eigenpairs
from hiercorr.symmetry import reflection_map, signature_error


@pytest.fixture(scope="module")
def ellipsoid():
    shape, twin = _symmetric_bumped_ellipsoid()
    x, f = shape.mesh.vertices, shape.mesh.faces
    normals = shape.mesh.vertex_normals * outward_sign(x, f)
    samples = grid_sample(x, 600)
    spectrum = eigenpairs(x, f, 41)
    return x, normals, samples, spectrum.eigenvectors[samples], spectrum.eigenvalues, twin


@pytest.fixture(scope="module")
def ellipsoid_reflection(ellipsoid):
    """The ellipsoid's reflection, searched once for the tests that read it."""
    return reflection_map(*ellipsoid[:5])


def test_the_reflection_of_a_shape_symmetric_under_one_plane_is_found(ellipsoid, ellipsoid_reflection):
    x, normals, samples, rows, lam, twin = ellipsoid
    refl = ellipsoid_reflection
    assert refl.reversed_share > 0.9 and refl.uncovered < 0.1 and refl.score > 0.8
    assert refl.signature_error < 0.05  # the refiner's unmirror_signature
    err = np.linalg.norm(x[samples[refl.images]] - x[twin[samples]], axis=1)
    assert np.median(err) < 0.05 * np.ptp(x[:, 1])  # each sample onto its mirror twin
    assert min(refl.signs) < 0 and len(refl.signs) == 5  # not the identity
    again = reflection_map(x, normals, samples, rows, lam)
    assert np.array_equal(again.images, refl.images)  # deterministic


def test_a_shape_without_a_reflection_is_told_by_its_signature_error(ellipsoid_reflection):
    """A blob with bumps in general position still has an orientation-reversing self-map that
    covers it (its score is high), but not one that keeps the heat kernel signature."""
    from hiercorr.mesh import Mesh

    sph = icosphere(4)
    u = sph.vertices / np.linalg.norm(sph.vertices, axis=1, keepdims=True)
    bumps = np.array([[0.6, 0.5, 0.5], [0.5, -0.6, 0.2], [0.3, 0.1, -0.9], [0.1, 0.9, -0.3], [-0.7, -0.4, 0.6]])
    bumps /= np.linalg.norm(bumps, axis=1, keepdims=True)
    heights = np.array([0.5, 0.35, 0.45, 0.3, 0.25])
    r = 1.0 + (heights * np.exp(-np.sum((u[:, None] - bumps[None]) ** 2, axis=2) / 0.08)).sum(axis=1)
    v, f = u * r[:, None] * np.array([1.0, 1.6, 0.8]), sph.faces
    normals = Mesh(v, f).vertex_normals * outward_sign(v, f)
    samples = grid_sample(v, 600)
    spectrum = eigenpairs(v, f, 41)
    refl = reflection_map(v, normals, samples, spectrum.eigenvectors[samples], spectrum.eigenvalues)
    sym = ellipsoid_reflection
    assert refl.score > 0.8  # orientation and coverage alone would call it a reflection
    assert refl.signature_error > 0.1 > 0.05 > sym.signature_error  # the refiner's unmirror_signature


def test_the_signature_error_of_the_identity_is_zero_and_of_a_shuffle_about_one(ellipsoid):
    _, _, samples, rows, lam, _ = ellipsoid
    assert signature_error(rows, lam, np.arange(samples.size)) == 0.0
    shuffle = np.random.default_rng(5).permutation(samples.size)
    assert 0.7 < signature_error(rows, lam, shuffle) < 1.3
    with pytest.raises(OrientationError, match="eigenpairs"):
        signature_error(rows[:, :2], lam, shuffle)


def test_reflection_map_rejects_bad_sizes(ellipsoid):
    x, normals, samples, rows, lam, _ = ellipsoid
    with pytest.raises(OrientationError, match="samples"):
        reflection_map(x, normals, samples[:2], rows[:2], lam)
    with pytest.raises(OrientationError, match="basis size"):
        reflection_map(x, normals, samples, rows[:, :20], lam)
    with pytest.raises(OrientationError, match="basis size"):
        reflection_map(x, normals, samples, rows, lam, n_signs=10, k_probe=10)


@pytest.fixture(scope="module")
def fixture():
    return refiner_fixture()


def _mirrored_seed(a, b, truth):
    """Every seed pair sent to its mirror twin (the demo figure is symmetric under x -> -x)."""
    xb = b.mesh.vertices
    twin = np.asarray(cKDTree(xb).query(xb * np.array([-1.0, 1.0, 1.0]))[1], dtype=np.int64)
    images = twin[truth[a.keypoints.indices]]
    tgt = np.asarray(cKDTree(xb[b.keypoints.indices]).query(xb[images])[1], dtype=np.int64)
    z = np.zeros(tgt.size)
    return KeypointMatches(Correspondences(np.arange(tgt.size), tgt, z.astype(np.int64), z)), twin


def test_the_refiner_turns_a_clean_mirror_answer_direct(fixture):
    a, b, truth = fixture
    xb = b.mesh.vertices
    seed, twin = _mirrored_seed(a, b, truth)
    reg = make_registry()
    err = {}
    for unmirror in (False, True):
        out = reg.create("refiner", "fmap", {"unmirror": unmirror}).refine(a, b, seed)
        err[unmirror] = (float(np.linalg.norm(xb[out] - xb[truth], axis=1).mean()),
                         float(np.linalg.norm(xb[out] - xb[twin[truth]], axis=1).mean()))
    size = np.sqrt(b.mesh.area)
    assert err[False][1] < 0.03 * size < err[False][0]  # the paper's protocol would call it right
    assert err[True][0] < 0.03 * size < err[True][1]  # direct: left onto left
    # a direct answer is left alone: the same map with and without the check
    direct = _seed(a, b, truth, 40, wrong=False, seed=0)
    assert np.array_equal(reg.create("refiner", "fmap", {"unmirror": False}).refine(a, b, direct),
                          reg.create("refiner", "fmap").refine(a, b, direct))


def test_a_mirror_is_kept_when_the_reflection_is_not_clean_enough(fixture, caplog):
    a, b, truth = fixture
    seed, twin = _mirrored_seed(a, b, truth)
    reg = make_registry()
    mirror = reg.create("refiner", "fmap", {"unmirror": False}).refine(a, b, seed)
    for strict in ({"unmirror_score": 1.0}, {"unmirror_signature": 0.0}):
        caplog.clear()
        assert np.array_equal(reg.create("refiner", "fmap", strict).refine(a, b, seed), mirror)
        assert any(r.levelname == "WARNING" and "mirror image" in r.getMessage() for r in caplog.records)


def test_unmirror_parameters_are_validated():
    reg = make_registry()
    for bad in ({"unmirror": "yes"}, {"unmirror_score": 2.0}, {"unmirror_tolerance": -0.1},
                {"unmirror_signature": -1.0}, {"unmirror_k": 1}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            reg.create("refiner", "fmap", bad)


def test_the_reflection_is_found_once_per_target(fixture, monkeypatch):
    """A template met by many mirrored sources pays the reflection search once (it is kept
    beside the target's refine basis, for each sample size)."""
    import hiercorr.plugins.refiners as refiners

    a, b, truth = fixture
    seed, _ = _mirrored_seed(a, b, truth)
    calls = []
    search = refiners.reflection_map

    def counted(*args, **kwargs):
        calls.append(1)
        return search(*args, **kwargs)

    monkeypatch.setattr(refiners, "reflection_map", counted)
    ref = make_registry().create("refiner", "fmap", {"sample": 1500})  # a key no other test used
    first, second = ref.refine(a, b, seed), ref.refine(a, b, seed)
    assert len(calls) == 1 and np.array_equal(first, second)
