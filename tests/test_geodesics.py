"""Geodesic solvers against exact great-circle distances on the unit sphere, and their contract."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from hiercorr.errors import ConfigError, InvalidMeshError
from hiercorr.mesh import Mesh
from hiercorr.plugins import geodesics
from hiercorr.plugins.geodesics import (
    DijkstraGeodesics,
    FastMarchingGeodesics,
    HeatGeodesics,
    InvalidSourcesError,
    check_sources,
)

SOLVERS = [FastMarchingGeodesics(), HeatGeodesics(), DijkstraGeodesics()]
# Mean relative error measured on the 2,562-vertex icosphere with 20 sources:
# fast marching 1.2 %, heat 1.0 %, Dijkstra 7.0 %; the bounds sit a little above.
MEAN_REL_BOUND = {"fast_marching": 0.015, "heat": 0.015, "dijkstra": 0.085}


@pytest.fixture(scope="module")
def sphere() -> Mesh:
    return icosphere(4)  # 2,562 vertices


@pytest.fixture(scope="module")
def sources(sphere: Mesh) -> np.ndarray:
    return np.random.default_rng(1).choice(sphere.n_vertices, 20, replace=False)


@pytest.mark.parametrize("solver", SOLVERS, ids=lambda s: s.name)
def test_sphere_great_circle(solver, sphere, sources):
    d = solver.distances(sphere, sources)
    assert d.shape == (sources.size, sphere.n_vertices)
    assert d.dtype == np.float64
    v = sphere.vertices
    exact = np.arccos(np.clip(v[sources] @ v.T, -1.0, 1.0))
    mask = exact > 1e-9
    rel = np.abs(d - exact)[mask] / exact[mask]
    assert rel.mean() < MEAN_REL_BOUND[solver.name]
    np.testing.assert_array_equal(d[np.arange(sources.size), sources], 0.0)
    assert np.all(np.isfinite(d)) and np.all(d >= 0)


@pytest.mark.parametrize("solver", SOLVERS, ids=lambda s: s.name)
def test_symmetric_enough(solver, sphere, sources):
    d = solver.distances(sphere, sources)[:, sources]
    asym = np.abs(d - d.T)[~np.eye(sources.size, dtype=bool)] / np.maximum(d, d.T)[~np.eye(sources.size, dtype=bool)]
    assert asym.max() < 0.05
    assert asym.mean() < 0.01


def test_dijkstra_edge_paths(sphere, sources):
    """Edge paths are never shorter than the straight chord, and equal it along one edge."""
    v = sphere.vertices
    d = DijkstraGeodesics().distances(sphere, sources)
    chord = np.linalg.norm(v[sources][:, None, :] - v[None, :, :], axis=2)
    assert np.all(d >= chord - 1e-12)
    adj = sphere.adjacency[sources[0]]
    np.testing.assert_allclose(d[0, adj.indices], adj.data)


@pytest.mark.parametrize("solver", SOLVERS, ids=lambda s: s.name)
def test_other_component_is_inf(solver, sphere):
    n = sphere.n_vertices
    two = Mesh(np.vstack([sphere.vertices, sphere.vertices + 3.0, [[9.0, 9.0, 9.0]]]),
               np.vstack([sphere.faces, sphere.faces + n]))
    src = np.array([0, n + 7, 2 * n])
    d = solver.distances(two, src)
    assert np.isinf(d[0, n:]).all() and np.isfinite(d[0, :n]).all()
    assert np.isinf(d[1, :n]).all() and np.isfinite(d[1, n:2 * n]).all()
    assert d[2, 2 * n] == 0.0 and np.isinf(d[2, : 2 * n]).all()
    # the second sphere is a translated copy: the same distances as on the first
    ref = solver.distances(sphere, np.array([7]))
    np.testing.assert_allclose(d[1, n:2 * n], ref[0], atol=1e-9)


def test_does_not_mutate_sources(sphere):
    src = np.array([3, 1, 2])
    HeatGeodesics().distances(sphere, src)
    np.testing.assert_array_equal(src, [3, 1, 2])


@pytest.mark.parametrize("bad, match", [
    (np.array([[0, 1]]), "1-d"),
    (np.array([0.5, 1.0]), "integer"),
    (np.array([-1, 2]), r"\[0, 2561\]"),
    (np.array([0, 2562]), r"got values in \[0, 2562\]"),
])
@pytest.mark.parametrize("solver", SOLVERS, ids=lambda s: s.name)
def test_bad_sources(solver, sphere, bad, match):
    with pytest.raises(InvalidSourcesError, match=match):
        solver.distances(sphere, bad)
    with pytest.raises(ValueError):
        solver.distances(sphere, bad)


def test_empty_sources(sphere):
    assert check_sources(np.array([], dtype=np.int64), 5).shape == (0,)
    for s in SOLVERS:
        assert s.distances(sphere, np.zeros(0, dtype=np.int64)).shape == (0, sphere.n_vertices)


def test_fast_marching_rejects_nonmanifold():
    # three triangles on one edge: non-manifold
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(InvalidMeshError, match="manifold"):
        FastMarchingGeodesics().distances(Mesh(v, f), np.array([0]))


@pytest.mark.parametrize("params", [{"t_coef": 0.0}, {"t_coef": -1.0}, {"use_robust": 1}])
def test_heat_bad_params(params):
    with pytest.raises(ConfigError):
        HeatGeodesics(**params)


def test_registered_through_hook():
    names = []
    geodesics.hiercorr_register_geodesic_solvers(register=lambda cls: names.append(cls.name))
    assert names == ["fast_marching", "heat", "dijkstra", "spectral"]


# -- spectral distances (issue 15) -------------------------------------------------------------
def _small_sphere() -> Mesh:
    return icosphere(2)  # 162 vertices: the pipeline's dense eigensolver gives every eigenpair


def _full_spectrum(mesh: Mesh):
    """Every eigenpair of L phi = lambda M phi (dense), M-orthonormal."""
    import scipy.linalg

    from hiercorr.results import Spectrum
    from hiercorr.spectral import cotangent_laplacian, mass_matrix

    mass = mass_matrix(mesh.vertices, mesh.faces)
    lam, phi = scipy.linalg.eigh(cotangent_laplacian(mesh.vertices, mesh.faces).toarray(), np.diag(mass))
    return Spectrum(np.maximum(lam, 0.0), phi, mass)


@pytest.mark.parametrize("kind,power", [("biharmonic", 2), ("commute_time", 1)])
def test_spectral_distances_equal_the_green_function_formula(kind, power):
    """With every eigenpair, d(x, y)^2 = G_xx + G_yy - 2 G_xy, G = M^-1/2 (A^+)^p M^-1/2,
    A = M^-1/2 L M^-1/2 (p = 2 biharmonic, 1 commute time)."""
    from hiercorr.spectral import cotangent_laplacian, mass_matrix
    from hiercorr.spectral_distances import spectral_distances

    m = _small_sphere()
    spec = _full_spectrum(m)
    L = cotangent_laplacian(m.vertices, m.faces).toarray()
    s = 1.0 / np.sqrt(mass_matrix(m.vertices, m.faces))
    A_pinv = np.linalg.pinv(s[:, None] * L * s[None, :], hermitian=True)
    G = s[:, None] * np.linalg.matrix_power(A_pinv, power) * s[None, :]
    src = np.array([0, 7, 50])
    want = np.sqrt(np.maximum(np.diag(G)[src, None] + np.diag(G)[None, :] - 2 * G[src], 0))
    got = spectral_distances(spec.eigenvalues, spec.eigenvectors, src, kind=kind)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-8)


def test_spectral_plugin_uses_the_given_spectrum_or_computes_it():
    from hiercorr.plugins.geodesics import SPECTRAL_SCALES, SpectralDistances
    from hiercorr.spectral import eigenpairs

    m = _small_sphere()
    src = np.array([0, 3])
    spec = eigenpairs(m.vertices, m.faces, 40)
    plug = SpectralDistances(n_eigenpairs=40)
    a = plug.distances(m, src, spectrum=spec)
    b = plug.distances(m, src)
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-9)
    assert a.shape == (2, m.n_vertices) and (a >= 0).all() and a[0, 0] == 0.0 and a[1, 3] == 0.0
    assert SpectralDistances.uses_spectrum and set(SPECTRAL_SCALES) == {"biharmonic", "commute_time"}
    # monotone in the geodesic distance on the sphere for nearby points, like a geodesic
    gc = np.arccos(np.clip(m.vertices @ m.vertices[0], -1, 1))
    near = np.argsort(gc)[1:30]
    assert np.corrcoef(gc[near], a[0, near])[0, 1] > 0.9
    d = SpectralDistances(kind="diffusion", t=0.5).distances(m, src, spectrum=spec)
    assert np.isfinite(d).all() and d[0, 0] == 0.0


def test_spectral_plugin_bad_input():
    from hiercorr.plugins.geodesics import SpectralDistances
    from hiercorr.spectral_distances import SpectralDistanceError, spectral_distances

    with pytest.raises(ConfigError):
        SpectralDistances(kind="geodesic")
    with pytest.raises(ConfigError):
        SpectralDistances(t=0.0)
    with pytest.raises(ConfigError):
        SpectralDistances(n_eigenpairs=1)
    m = _small_sphere()
    two = Mesh(np.vstack([m.vertices, m.vertices + 5]), np.vstack([m.faces, m.faces + m.n_vertices]))
    with pytest.raises(InvalidMeshError, match="connected"):
        SpectralDistances().distances(two, np.array([0]))
    with pytest.raises(SpectralDistanceError):
        spectral_distances(np.array([0.0, 1.0]), np.ones((3, 2)), np.array([5]))
    with pytest.raises(SpectralDistanceError):
        spectral_distances(np.array([0.0, 0.0]), np.ones((3, 2)), np.array([0]))
    with pytest.raises(SpectralDistanceError):
        spectral_distances(np.array([0.0, 1.0]), np.ones((3, 2)), np.array([0]), kind="diffusion", t=-1)


def test_pipeline_hands_the_prepared_spectrum_to_spectral_solvers(monkeypatch):
    from hiercorr import Pipeline
    from hiercorr.bench.demo import demo_pair
    from hiercorr.plugins.geodesics import SpectralDistances

    seen = []
    original = SpectralDistances.distances

    def spy(self, mesh, sources, spectrum=None):
        seen.append(spectrum)
        return original(self, mesh, sources, spectrum=spectrum)

    monkeypatch.setattr(SpectralDistances, "distances", spy)
    shape = Pipeline({"geodesics": "spectral", "keypoints": {"n_points": 30}}).prepare(demo_pair(resolution=2000).target)
    assert len(seen) == 1 and np.array_equal(seen[0].eigenvectors, shape.descriptor_spectrum.eigenvectors)
    assert seen[0].k == shape.n_descriptor_eigenpairs == 100 == shape.spectrum.k < shape.refine_spectrum.k  # not the refiners' basis
    assert shape.geodesics.shape[0] == len(shape.keypoints)
