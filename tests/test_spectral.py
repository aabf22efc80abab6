"""Tests of hiercorr.spectral: cotangent Laplacian, lumped mass, eigenpairs."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from conftest import icosphere as icosphere_mesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from hiercorr import spectral
from hiercorr.errors import ConfigError, InvalidMeshError
from hiercorr.mesh import Mesh
from hiercorr.spectral import SpectralError, cotangent_laplacian, eigenpairs, mass_matrix


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """The unit icosphere of conftest.py, as (vertices, faces) arrays."""
    m = icosphere_mesh(subdivisions)
    return np.array(m.vertices), np.array(m.faces)


def random_hull(seed: int, n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """A closed random triangulation (convex hull of random points; many obtuse triangles)."""
    rng = np.random.default_rng(seed)
    pts = rng.standard_normal((n, 3)) * rng.uniform(0.5, 2.0, size=3)
    hull = ConvexHull(pts)
    used = np.unique(hull.simplices)
    remap = np.full(n, -1)
    remap[used] = np.arange(used.size)
    return pts[used], remap[hull.simplices].astype(np.int64)


TETRA_V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


# -- cotangent Laplacian and mass: closed forms ------------------------------------------------
def test_laplacian_right_triangle_closed_form() -> None:
    # angles: 90 deg at v0, 45 at v1 and v2 -> w12 = cot90/2 = 0, w02 = w01 = cot45/2 = 1/2
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    L = cotangent_laplacian(v, np.array([[0, 1, 2]])).toarray()
    expected = np.array([[1.0, -0.5, -0.5], [-0.5, 0.5, 0.0], [-0.5, 0.0, 0.5]])
    np.testing.assert_allclose(L, expected, atol=1e-15)
    np.testing.assert_allclose(mass_matrix(v, np.array([[0, 1, 2]])), [1 / 6, 1 / 6, 1 / 6])


def test_laplacian_equilateral_triangle_closed_form() -> None:
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, np.sqrt(3) / 2, 0.0]])
    L = cotangent_laplacian(v, np.array([[0, 1, 2]])).toarray()
    w = 0.5 / np.sqrt(3.0)  # cot 60 / 2
    np.testing.assert_allclose(L, w * np.array([[2, -1, -1], [-1, 2, -1], [-1, -1, 2]]), atol=1e-15)


def test_laplacian_tetrahedron_closed_form() -> None:
    # corner tetrahedron: the three right-angled faces and the equilateral face of side sqrt(2)
    L = cotangent_laplacian(TETRA_V, TETRA_F).toarray()
    c60 = 1 / np.sqrt(3)
    # edge 0-1: opposite angles are 45 (face 0,1,2 at v2) and 45 (face 0,1,3 at v3)
    # edge 1-2: opposite angles 90 (at v0, face 0,1,2) and 60 (at v3, face 1,2,3)
    w01 = 0.5 * (1 + 1)
    w12 = 0.5 * (0 + c60)
    assert L[0, 1] == pytest.approx(-w01)
    assert L[1, 2] == pytest.approx(-w12)
    assert L[0, 0] == pytest.approx(3 * w01)
    assert L[1, 1] == pytest.approx(w01 + 2 * w12)


def test_degenerate_face_gets_zero_weight(caplog: pytest.LogCaptureFixture) -> None:
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]])
    f = np.array([[0, 1, 2], [0, 1, 3]])  # the second face is collinear
    with caplog.at_level(logging.WARNING, logger="hiercorr.spectral"):
        L = cotangent_laplacian(v, f)
    assert np.all(np.isfinite(L.toarray()))
    assert abs(L[3]).sum() == 0.0
    assert "degenerate" in caplog.text


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_laplacian_invariants_on_random_meshes(seed: int) -> None:
    v, f = random_hull(seed)
    L = cotangent_laplacian(v, f)
    assert sp.issparse(L) and L.format == "csr" and L.shape == (len(v), len(v))
    dense = L.toarray()
    scale = np.abs(dense).max()
    np.testing.assert_array_equal(dense, dense.T)                       # symmetric, exactly
    np.testing.assert_allclose(dense.sum(axis=1), 0.0, atol=1e-12 * scale)  # zero row sums
    assert np.linalg.eigvalsh(dense).min() >= -1e-10 * scale            # positive semi-definite
    mass = mass_matrix(v, f)
    assert np.all(mass > 0)
    assert mass.sum() == pytest.approx(Mesh(v, f).area, rel=1e-12)     # masses sum to the area


def test_mass_sums_to_area_on_sphere() -> None:
    v, f = icosphere(3)
    assert mass_matrix(v, f).sum() == pytest.approx(Mesh(v, f).area, rel=1e-12)


def test_inputs_are_not_modified() -> None:
    v, f = icosphere(1)
    v.flags.writeable = False
    f.flags.writeable = False
    v_copy, f_copy = v.copy(), f.copy()
    cotangent_laplacian(v, f)
    mass_matrix(v, f)
    eigenpairs(v, f, 5)
    np.testing.assert_array_equal(v, v_copy)
    np.testing.assert_array_equal(f, f_copy)


@pytest.mark.parametrize(
    "vertices, faces, match",
    [
        (np.zeros((4, 2)), TETRA_F, "shape"),
        (TETRA_V, TETRA_F[:, :2], "shape"),
        (TETRA_V, TETRA_F.astype(float), "integer"),
        (np.where(TETRA_V == 1, np.nan, TETRA_V), TETRA_F, "finite"),
        (TETRA_V, TETRA_F + 1, "lie in"),
        (np.zeros((0, 3)), TETRA_F, "shape"),
    ],
)
def test_bad_mesh_arrays_raise(vertices: np.ndarray, faces: np.ndarray, match: str) -> None:
    for fn in (cotangent_laplacian, mass_matrix):
        with pytest.raises(InvalidMeshError, match=match):
            fn(vertices, faces)
    with pytest.raises(InvalidMeshError, match=match):
        eigenpairs(vertices, faces, 2)


# -- eigenpairs --------------------------------------------------------------------------------
SPHERE_TOL = 0.01
"""Relative tolerance on the sphere eigenvalues at 2,562 vertices (measured max error 0.43%
at l = 3; the error falls 4x per subdivision, O(h^2))."""


@pytest.fixture(scope="module")
def sphere_spectrum():
    v, f = icosphere(4)  # 2,562 vertices: the sparse (ARPACK) path
    assert len(v) > spectral.DENSE_MAX_VERTICES
    return v, f, eigenpairs(v, f, 16)


def test_sphere_eigenvalues_are_l_l_plus_1(sphere_spectrum) -> None:
    _, _, s = sphere_spectrum
    lam = s.eigenvalues
    assert lam[0] == pytest.approx(0.0, abs=1e-8)
    start = 1
    for l in range(1, 4):
        block = lam[start:start + 2 * l + 1]        # multiplicity 2l + 1
        np.testing.assert_allclose(block, l * (l + 1), rtol=SPHERE_TOL)
        start += 2 * l + 1
    assert np.all(np.diff(lam) >= 0)


def test_sphere_eigenvectors_m_orthonormal_and_solve(sphere_spectrum) -> None:
    v, f, s = sphere_spectrum
    phi, mass, lam = s.eigenvectors, s.mass, s.eigenvalues
    np.testing.assert_allclose(phi.T @ (mass[:, None] * phi), np.eye(16), atol=1e-10)
    L = cotangent_laplacian(v, f)
    resid = L @ phi - (mass[:, None] * phi) * lam
    assert np.abs(resid).max() < 1e-8 * np.abs(L.diagonal()).max()
    np.testing.assert_allclose(mass, mass_matrix(v, f))
    # the first eigenvector is constant: 1 / sqrt(area)
    np.testing.assert_allclose(phi[:, 0], 1 / np.sqrt(mass.sum()), rtol=1e-8)


def test_eigenpairs_deterministic(sphere_spectrum) -> None:
    v, f, s = sphere_spectrum
    again = eigenpairs(v, f, 16)
    np.testing.assert_array_equal(again.eigenvalues, s.eigenvalues)
    np.testing.assert_array_equal(again.eigenvectors, s.eigenvectors)


def test_dense_and_sparse_paths_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    v, f = random_hull(7, n=300)
    dense = eigenpairs(v, f, 12)
    monkeypatch.setattr(spectral, "DENSE_MAX_VERTICES", 0)
    sparse = eigenpairs(v, f, 12)
    np.testing.assert_allclose(sparse.eigenvalues, dense.eigenvalues, rtol=1e-8, atol=1e-10)
    # eigenvectors agree up to sign (the values are simple on a random mesh); signs are fixed
    np.testing.assert_allclose(np.abs(sparse.eigenvectors[:, 1:]), np.abs(dense.eigenvectors[:, 1:]), atol=1e-6)


def test_eigenvalues_scale_inversely_with_area() -> None:
    v, f = random_hull(3, n=200)
    a = eigenpairs(v, f, 8).eigenvalues
    b = eigenpairs(3.0 * v, f, 8).eigenvalues
    np.testing.assert_allclose(b[1:], a[1:] / 9.0, rtol=1e-9)
    assert a[0] == 0.0 or a[0] == pytest.approx(0.0, abs=1e-9)


def test_k_clamped_to_n_minus_1_with_warning(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="hiercorr.spectral"):
        s = eigenpairs(TETRA_V, TETRA_F, 10)
    assert s.k == 3
    assert "k=10" in caplog.text
    assert np.all(s.eigenvalues >= 0)


def test_too_small_mesh_raises() -> None:
    with pytest.raises(SpectralError, match="at least 3 vertices"):
        eigenpairs(np.array([[0.0, 0, 0], [1, 0, 0]]), np.array([[0, 1, 1]]), 1)


def test_unreferenced_vertex_raises() -> None:
    v = np.vstack([TETRA_V, [[5.0, 5.0, 5.0]]])
    with pytest.raises(SpectralError, match="positive mass"):
        eigenpairs(v, TETRA_F, 2)


@pytest.mark.parametrize("k", [0, -3, 2.5, True, "10"])
def test_bad_k_raises(k: object) -> None:
    with pytest.raises(ConfigError, match="'k' parameter of eigenpairs"):
        eigenpairs(TETRA_V, TETRA_F, k)  # type: ignore[arg-type]


def test_no_convergence_becomes_spectral_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(*args, **kwargs):
        raise spla.ArpackNoConvergence("no convergence", np.zeros(2), np.zeros((5, 2)))

    monkeypatch.setattr(spectral.spla, "eigsh", fail)
    monkeypatch.setattr(spectral, "DENSE_MAX_VERTICES", 0)
    v, f = icosphere(1)
    with pytest.raises(SpectralError, match="did not converge: 2 of 6"):
        eigenpairs(v, f, 6)


def test_singular_factorisation_becomes_spectral_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(*args, **kwargs):
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(spectral.spla, "splu", fail)
    monkeypatch.setattr(spectral, "DENSE_MAX_VERTICES", 0)
    v, f = icosphere(1)
    with pytest.raises(SpectralError, match="could not be factorised"):
        eigenpairs(v, f, 6)


def test_tuned_arpack_settings_match_machine_precision_solve(sphere_spectrum) -> None:
    """The default basis size gives the eigenpairs of scipy's own default (ncv = 2k + 1), on a
    sphere whose repeated eigenvalues a loose tolerance would miss."""
    v, f, s = sphere_spectrum
    exact = eigenpairs(v, f, 16, ncv=33, tol=0.0)
    np.testing.assert_allclose(s.eigenvalues, exact.eigenvalues, rtol=1e-9, atol=1e-10)
    # the same subspaces: |phi_tuned^T M phi_exact| is orthogonal (eigenspaces may rotate)
    cross = s.eigenvectors.T @ (s.mass[:, None] * exact.eigenvectors)
    np.testing.assert_allclose(np.linalg.svd(cross, compute_uv=False), 1.0, atol=1e-8)
    assert spectral.default_ncv(100) == 151 and spectral.default_ncv(4) == 20


def test_bad_arpack_settings_raise() -> None:
    v, f = random_hull(3, n=200)
    for kwargs in ({"ncv": 1}, {"ncv": 2.5}, {"tol": -1.0}, {"tol": float("nan")}):
        with pytest.raises(ConfigError):
            eigenpairs(v, f, 4, **kwargs)


def _same_span(a: np.ndarray, b: np.ndarray, mass: np.ndarray) -> float:
    """Smallest cosine of the principal angles between two M-orthonormal bases of equal size."""
    return float(np.linalg.svd(a.T @ (mass[:, None] * b), compute_uv=False).min())


@pytest.mark.parametrize("k0, k", [(16, 30), (20, 40)])
def test_extend_spectrum_is_the_larger_solve(sphere_spectrum, k0: int, k: int) -> None:
    """Spectrum slicing gives the eigenpairs of one solve for k: the same eigenvalues, the same
    eigenspaces, the given eigenpairs untouched. On the sphere (multiplicities 2l + 1), k0 = 20
    cuts the l = 4 eigenvalue (indices 16-24) between the two solves."""
    v, f, _ = sphere_spectrum
    first = eigenpairs(v, f, k0)
    ext = spectral.extend_spectrum(v, f, first, k)
    full = eigenpairs(v, f, k)
    assert ext.k == k
    np.testing.assert_array_equal(ext.eigenvectors[:, :k0], first.eigenvectors)
    np.testing.assert_array_equal(ext.eigenvalues[:k0], first.eigenvalues)
    np.testing.assert_allclose(ext.eigenvalues, full.eigenvalues, rtol=1e-8, atol=1e-9)
    phi, mass = ext.eigenvectors, ext.mass
    np.testing.assert_allclose(phi.T @ (mass[:, None] * phi), np.eye(k), atol=1e-9)
    L = cotangent_laplacian(v, f)
    resid = L @ phi - (mass[:, None] * phi) * ext.eigenvalues
    assert np.abs(resid).max() < 1e-7 * np.abs(L.diagonal()).max()
    # whole eigenspaces: the extended basis spans what the single solve spans (l = 5 ends at 35)
    top = int(np.searchsorted(full.eigenvalues, full.eigenvalues[-1] * (1 - 1e-6)))
    assert _same_span(phi[:, :top], full.eigenvectors[:, :top], mass) > 1 - 1e-8


def test_extend_spectrum_edge_cases(sphere_spectrum) -> None:
    v, f, s = sphere_spectrum
    assert spectral.extend_spectrum(v, f, s, 10) is s and spectral.extend_spectrum(v, f, s, s.k) is s
    with pytest.raises(SpectralError, match="vertices"):
        spectral.extend_spectrum(*icosphere(3), s, 30)
    small_v, small_f = random_hull(5, n=200)       # the dense path
    few = eigenpairs(small_v, small_f, 6)
    more = spectral.extend_spectrum(small_v, small_f, few, 12)
    np.testing.assert_allclose(more.eigenvalues, eigenpairs(small_v, small_f, 12).eigenvalues, rtol=1e-8, atol=1e-10)
    np.testing.assert_array_equal(more.eigenvectors[:, :6], few.eigenvectors)


def test_extend_spectrum_falls_back_to_one_solve(sphere_spectrum, monkeypatch: pytest.MonkeyPatch) -> None:
    """When every window solve fails (a shift on an eigenvalue, no convergence), the eigenpairs
    come from one solve for k, still appended to the given ones."""
    v, f, s = sphere_spectrum
    calls = []

    def failing(*args, **kwargs):
        calls.append(args[2])
        raise SpectralError("singular")

    monkeypatch.setattr(spectral, "_eigsh_near", failing)
    ext = spectral.extend_spectrum(v, f, s, 30)
    assert len(calls) == 3 and len(set(calls)) == 3  # three shifts tried
    np.testing.assert_array_equal(ext.eigenvectors[:, :16], s.eigenvectors)
    np.testing.assert_allclose(ext.eigenvalues, eigenpairs(v, f, 30).eigenvalues, rtol=1e-8, atol=1e-9)
    phi, mass = ext.eigenvectors, ext.mass
    np.testing.assert_allclose(phi.T @ (mass[:, None] * phi), np.eye(30), atol=1e-9)
