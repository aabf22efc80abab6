"""Tests of the spectral descriptor plugins hks, wks, sihks (hiercorr.plugins.spectral_descriptors)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from conftest import DATA
from conftest import icosphere as icosphere_mesh

from hiercorr.errors import ConfigError, DescriptorInputError
from hiercorr.mesh import Mesh
from hiercorr.plugins.spectral_descriptors import HeatKernelSignature, ScaleInvariantHKS, WaveKernelSignature
from hiercorr.registry import BUILTIN_MODULES, make_registry
from hiercorr.results import Descriptors, Spectrum
from hiercorr.signatures import heat_kernel_signature, hks_times, wave_kernel_signature, wks_energies
from hiercorr.spectral import eigenpairs

MODULE = "hiercorr.plugins.spectral_descriptors"
PLUGINS = (HeatKernelSignature, WaveKernelSignature, ScaleInvariantHKS)


def data_dir() -> Path:
    return DATA


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    m = icosphere_mesh(subdivisions)  # the one icosphere of conftest.py, as arrays
    return np.array(m.vertices), np.array(m.faces)


def unit_area(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    return v / math.sqrt(Mesh(v, f).area)


@pytest.fixture(scope="module")
def sphere() -> tuple[np.ndarray, np.ndarray, Spectrum]:
    v, f = icosphere(3)  # 642 vertices
    return v, f, eigenpairs(v, f, 25)  # l = 0..4, complete eigenspaces


@pytest.fixture(scope="module")
def bumpy() -> tuple[np.ndarray, np.ndarray, Spectrum]:
    """A unit-area sphere with bumps: no symmetry, so descriptors vary over the surface."""
    v, f = icosphere(3)
    r = 1.0 + 0.25 * np.sin(3 * v[:, 0]) * np.cos(2 * v[:, 1]) + 0.15 * v[:, 2] ** 3
    v = unit_area(v * r[:, None], f)
    return v, f, eigenpairs(v, f, 40)


# -- registration and parameters ---------------------------------------------------------------
def test_registered_through_the_hook() -> None:
    others = [m for m in BUILTIN_MODULES if m != MODULE]
    reg = make_registry(entry_points=False, blocked=others)
    assert reg.available("descriptor") == ["hks", "sihks", "wks"]
    for cls in PLUGINS:
        info = reg.get("descriptor", cls.name)
        assert info.cls is cls
        params = info.parameters()
        assert params and all(p.doc for p in params), f"{cls.name}: every parameter documented"
        assert isinstance(reg.create("descriptor", cls.name), cls)


def test_defaults_are_those_of_the_original_codes() -> None:
    assert HeatKernelSignature().n_times == 101          # Sun et al.: 100 log-steps
    assert WaveKernelSignature().n_energies == 100 and WaveKernelSignature().variance == 6.0
    si = ScaleInvariantHKS()
    assert si.base == 2.0 and si.tau_step == 1 / 16 and si.tau_max - si.tau_min == 24.0
    assert si.n_samples == 24 * 16 + 1
    np.testing.assert_allclose(si.taus[[0, -1]], [si.tau_min, si.tau_max])


@pytest.mark.parametrize(
    "cls, params, match",
    [
        (HeatKernelSignature, {"n_times": 0}, r"'n_times' parameter of hks must be an int in \[1, inf\)"),
        (HeatKernelSignature, {"n_times": 10.0}, "'n_times' parameter of hks"),
        (HeatKernelSignature, {"normalize": 1}, "'normalize' parameter of hks must be a bool"),
        (WaveKernelSignature, {"n_energies": 1}, r"'n_energies' parameter of wks must be an int in \[2, inf\)"),
        (WaveKernelSignature, {"variance": 0.0}, "'variance' parameter of wks"),
        (WaveKernelSignature, {"variance": float("nan")}, "'variance' parameter of wks"),
        (ScaleInvariantHKS, {"base": 1.0}, "'base' parameter of sihks"),
        (ScaleInvariantHKS, {"tau_max": -20.0}, "'tau_max' parameter of sihks"),
        (ScaleInvariantHKS, {"tau_step": 0.0}, "'tau_step' parameter of sihks"),
        (ScaleInvariantHKS, {"tau_step": 30.0}, "'tau_step' parameter of sihks"),
        (ScaleInvariantHKS, {"n_frequencies": 0}, "'n_frequencies' parameter of sihks"),
        (ScaleInvariantHKS, {"n_frequencies": 193}, r"'n_frequencies' parameter of sihks must be an int in \[1, 192\]"),
    ],
)
def test_bad_parameters_raise(cls: type, params: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        cls(**params)


# -- the pure functions: closed forms --------------------------------------------------------
def test_hks_of_one_eigenpair_closed_form() -> None:
    phi = np.array([[0.5], [-2.0]])
    t = np.array([0.1, 1.0])
    np.testing.assert_allclose(heat_kernel_signature([3.0], phi, t), np.outer(phi[:, 0] ** 2, np.exp(-3.0 * t)))
    np.testing.assert_allclose(heat_kernel_signature([3.0], phi, t, normalize=True),
                               np.outer(phi[:, 0] ** 2, [1.0, 1.0]))


def test_wks_of_one_eigenpair_is_phi_squared() -> None:
    phi = np.array([[0.5], [-2.0]])
    np.testing.assert_allclose(wave_kernel_signature([3.0], phi, [0.0, 1.0, 5.0], 0.7),
                               np.repeat(phi ** 2, 3, axis=1))


def test_time_and_energy_rules() -> None:
    lam = np.array([2.0, 5.0, 40.0, 400.0])
    t = hks_times(lam, 101)
    np.testing.assert_allclose(t[[0, -1]], [4 * math.log(10) / 400.0, 4 * math.log(10) / 2.0])
    np.testing.assert_allclose(np.diff(np.log(t)), np.log(t[1] / t[0]))  # log-spaced
    e, sigma = wks_energies(lam, 100, 6.0)
    np.testing.assert_allclose(e[[0, -1]], [math.log(2.0), math.log(400.0) / 1.02])
    assert sigma == pytest.approx(6.0 * (e[1] - e[0]))
    with pytest.raises(DescriptorInputError, match="log\\(lambda_max\\)/1.02"):
        wks_energies(np.array([10.0, 10.3]), 10, 6.0)  # log(10.3) / 1.02 < log(10)
    with pytest.raises(DescriptorInputError, match="positive eigenvalues"):
        hks_times(np.array([0.0, 1.0]), 5)


def test_sphere_hks_matches_closed_form(sphere) -> None:
    # on the unit sphere sum_m Y_lm(x)^2 = (2l+1) / (4 pi) at every x (addition theorem), so
    # hks_t(x) = sum_{l>=1} (2l+1) / (4 pi) exp(-l(l+1) t), the same at every vertex
    v, f, s = sphere
    d = HeatKernelSignature(normalize=False).compute(s, np.arange(len(v)))
    ref = sum((2 * l + 1) / (4 * np.pi) * np.exp(-l * (l + 1) * d.scales) for l in range(1, 5))
    np.testing.assert_allclose(d.values, np.broadcast_to(ref, d.values.shape), rtol=0.03)
    w = WaveKernelSignature().compute(s, np.arange(len(v))).values
    # constant over the sphere, up to the discretisation: the l = 4 eigenvalues of the 642-vertex
    # icosphere split by ~1%, and the narrow top-energy filters weigh the split cluster unevenly
    # (measured max deviation 5.2%; 0.9% at 2,562 vertices with 100 eigenpairs)
    np.testing.assert_allclose(w / w.mean(axis=0), 1.0, atol=0.08)
    np.testing.assert_allclose(w[:, :50] / w[:, :50].mean(axis=0), 1.0, atol=0.02)


@pytest.mark.parametrize("cls", [HeatKernelSignature, WaveKernelSignature])
def test_normalised_columns_integrate_to_one(bumpy, cls: type) -> None:
    # phi M-orthonormal: sum_i m_i phi_k(i)^2 = 1, so each normalised column integrates to 1
    v, f, s = bumpy
    d = cls().compute(s, np.arange(len(v)))  # hks: normalize=True by default
    np.testing.assert_allclose(s.mass @ d.values, 1.0, rtol=1e-9)


# -- the plugins ------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", PLUGINS)
def test_shapes_scales_positivity(bumpy, cls: type) -> None:
    v, f, s = bumpy
    plug = cls()
    pts = np.array([5, 0, 100, 5], dtype=np.int64)
    d = plug.compute(s, pts)
    assert isinstance(d, Descriptors) and d.name == cls.name
    n_cols = {"hks": plug.n_times if cls is HeatKernelSignature else 0,
              "wks": getattr(plug, "n_energies", 0), "sihks": getattr(plug, "n_frequencies", 0)}[cls.name]
    assert d.values.shape == (4, n_cols) and d.scales.shape == (n_cols,)
    assert np.all(np.isfinite(d.values))
    assert np.all(d.values > 0) if cls is not ScaleInvariantHKS else np.all(d.values >= 0)
    np.testing.assert_array_equal(d.values[0], d.values[3])  # same point, same row
    assert np.any(np.abs(d.values[0] - d.values[1]) > 1e-6 * np.abs(d.values).max())  # not constant
    assert np.all(np.diff(d.scales) > 0)
    assert plug.compute(s, np.zeros(0, dtype=np.int64)).values.shape == (0, n_cols)


@pytest.mark.parametrize("cls", PLUGINS)
@pytest.mark.parametrize("bad, match", [
    (np.array([0, 642]), r"vertex indices in \[0, 641\]"),
    (np.array([-1]), r"vertex indices in \[0, 641\]"),
    (np.array([0.0, 1.0]), "vertex indices"),
    (np.array([[0, 1]]), "1-d"),
])
def test_bad_points_raise(bumpy, cls: type, bad: np.ndarray, match: str) -> None:
    with pytest.raises(DescriptorInputError, match=match):
        cls().compute(bumpy[2], bad)


@pytest.mark.parametrize("cls", [HeatKernelSignature, WaveKernelSignature])
def test_disconnected_spectrum_raises(bumpy, cls: type) -> None:
    s = bumpy[2]
    lam = s.eigenvalues.copy()
    lam[1] = 0.0  # a second zero eigenvalue: two components
    with pytest.raises(DescriptorInputError, match="largest component"):
        cls().compute(Spectrum(lam, s.eigenvectors, s.mass), np.arange(3))


def test_truncated_spectrum_keeps_the_first_eigenpairs(bumpy) -> None:
    s = bumpy[2]
    three = s.truncated(3)
    assert three.k == 3 and np.array_equal(three.mass, s.mass)
    assert np.array_equal(three.eigenvalues, s.eigenvalues[:3]) and np.array_equal(three.eigenvectors, s.eigenvectors[:, :3])
    assert s.truncated(s.k) is s and s.truncated(s.k + 5) is s


def test_tiny_spectra(bumpy) -> None:
    s = bumpy[2]
    one, two = s.truncated(1), s.truncated(2)
    for cls in (HeatKernelSignature, WaveKernelSignature):
        with pytest.raises(DescriptorInputError, match="at least 2 eigenpairs"):
            cls().compute(one, np.arange(3))
    hks = HeatKernelSignature(normalize=False).compute(two, np.arange(3))  # one eigenpair: one time
    np.testing.assert_allclose(hks.values[:, 0], np.exp(-two.eigenvalues[1] * hks.scales[0]) * two.eigenvectors[:3, 1] ** 2)
    with pytest.raises(DescriptorInputError, match="WKS energies"):
        WaveKernelSignature().compute(two, np.arange(3))


def test_hks_is_covariant_under_scale(bumpy) -> None:
    # scaling by c: lambda -> lambda / c^2, phi^2 -> phi^2 / c^2, times -> c^2 t, so hks -> hks / c^2
    v, f, s = bumpy
    pts = np.arange(0, len(v), 5)
    for c in (0.5, 3.0):
        sc = eigenpairs(c * v, f, 40)
        for normalize in (True, False):
            plug = HeatKernelSignature(normalize=normalize)
            a, b = plug.compute(s, pts), plug.compute(sc, pts)
            np.testing.assert_allclose(b.scales, a.scales * c * c, rtol=1e-8)
            np.testing.assert_allclose(b.values * c * c, a.values, rtol=1e-7)


def test_sihks_is_invariant_to_scale(bumpy) -> None:
    # measured on wolf0 (100 eigenpairs), scale 0.5..2: max relative difference 0.27%
    v, f, s = bumpy
    pts = np.arange(0, len(v), 5)
    a = ScaleInvariantHKS().compute(s, pts).values
    for c in (0.5, 2.0):
        b = ScaleInvariantHKS().compute(eigenpairs(c * v, f, 40), pts).values
        rel = np.linalg.norm(a - b, axis=1) / np.linalg.norm(a, axis=1)
        assert rel.max() < 0.01
    # the plain HKS at the same fixed times is far from invariant (its times follow the spectrum)
    hks_fixed = heat_kernel_signature(s.eigenvalues, s.eigenvectors[pts], [0.01, 0.1])
    sc = eigenpairs(2.0 * v, f, 40)
    assert not np.allclose(heat_kernel_signature(sc.eigenvalues, sc.eigenvectors[pts], [0.01, 0.1]),
                           hks_fixed, rtol=0.1)


@pytest.mark.parametrize("cls", PLUGINS)
def test_invariant_to_uniform_scale_once_normalised(bumpy, cls: type) -> None:
    v, f, s = bumpy
    pts = np.arange(0, len(v), 3)
    scaled = unit_area(7.5 * v, f)  # what the pipeline does to a scaled input
    a = cls().compute(s, pts).values
    b = cls().compute(eigenpairs(scaled, f, 40), pts).values
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-9 * np.abs(a).max())


# -- real data: TOSCA wolf pose pair, identity ground truth -----------------------------------
RATIO_BOUND = 0.1
"""Bound on median(d(desc0[i], desc1[i])) / median(d(desc0[i], desc1[j])), j random.
Measured on wolf0/wolf1 (unit area, 100 eigenpairs): hks 0.019, wks 0.036, sihks 0.016; the
bound leaves about 3x margin over the worst. For scale: sihks with the paper's raw-unit window
(tau 1..25) gives 0.90 here, i.e. no information, so the bound does catch a wrong scale."""


@pytest.fixture(scope="module")
def wolves() -> tuple[Spectrum, Spectrum]:
    root = data_dir() / "meshes" / "tosca"
    paths = [root / "wolf0.off", root / "wolf1.off"]
    if not all(p.exists() for p in paths):
        pytest.skip(f"TOSCA wolf meshes not found under {root} (set HIERCORR_DATA)")
    out = []
    for p in paths:
        m = o3d.io.read_triangle_mesh(str(p))
        v, f = np.asarray(m.vertices), np.asarray(m.triangles).astype(np.int64)
        assert len(v) == 4344
        out.append(eigenpairs(unit_area(v, f), f, 100))
    return out[0], out[1]


@pytest.mark.parametrize("cls", PLUGINS)
def test_wolf_corresponding_vertices_have_close_descriptors(wolves, cls: type) -> None:
    s0, s1 = wolves
    n = s0.eigenvectors.shape[0]
    pts = np.arange(n)
    a = cls().compute(s0, pts).values
    b = cls().compute(s1, pts).values
    perm = np.random.default_rng(0).permutation(n)
    d_true = np.linalg.norm(a - b, axis=1)
    d_rand = np.linalg.norm(a - b[perm], axis=1)
    ratio = np.median(d_true) / np.median(d_rand)
    assert ratio < RATIO_BOUND, f"{cls.name}: median distance ratio {ratio:.3f}"
    assert np.mean(d_true < d_rand) > 0.95
