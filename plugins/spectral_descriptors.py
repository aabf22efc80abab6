"""Spectral point descriptors: HKS, WKS and scale-invariant HKS (kind "descriptor").

The maths are module-level pure functions on eigenvalue/eigenvector arrays; each plugin class
stores its parameters, picks its scales from the spectrum and calls them.

All three assume the spectrum of a working mesh scaled to unit area (as the pipeline makes
it): HKS and WKS choose their times and energies from the eigenvalues, so they adapt to any
scale; SI-HKS samples fixed times whose default window is placed for unit area.

References
----------
Sun, Ovsjanikov, Guibas 2009, "A concise and provably informative multi-scale signature based
on heat diffusion" (HKS). Aubry, Schlickewei, Cremers 2011, "The wave kernel signature: a
quantum mechanical approach to shape analysis" (WKS). Bronstein, Kokkinos 2010,
"Scale-invariant heat kernel signatures for non-rigid shape recognition" (SI-HKS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hiercorr.errors import DescriptorInputError
from hiercorr.hookspecs import Register, hookimpl
from hiercorr.params import check_bool, check_float, check_int
from hiercorr.results import Descriptors, Spectrum
from hiercorr.validation import check_vertex_indices

__all__ = [
    "DescriptorInputError",
    "heat_kernel_signature",
    "heat_trace",
    "hks_times",
    "wave_kernel_signature",
    "wks_energies",
    "scale_invariant_hks",
    "HeatKernelSignature",
    "WaveKernelSignature",
    "ScaleInvariantHKS",
]

LN10_4 = 4.0 * math.log(10.0)
"""``4 ln 10``: Sun et al.'s time range is ``[4 ln 10 / lambda_max, 4 ln 10 / lambda_1]``."""



# -- the maths ------------------------------------------------------------------------------------
def heat_trace(evals: ArrayLike, times: ArrayLike) -> NDArray[np.float64]:
    """Heat trace ``Z(t) = sum_k exp(-lambda_k t)`` over the given eigenvalues.

    Parameters
    ----------
    evals : (K,) array_like of float
        Eigenvalues.
    times : (T,) array_like of float
        Diffusion times.

    Returns
    -------
    (T,) float64
        With M-orthonormal eigenvectors this is the surface integral of the HKS at each time.
    """
    lam = np.asarray(evals, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    return np.exp(-np.outer(lam, t)).sum(axis=0)


def heat_kernel_signature(evals: ArrayLike, evecs: ArrayLike, times: ArrayLike,
                          normalize: bool = False) -> NDArray[np.float64]:
    """Heat kernel signature, Eq. 2-3: ``hks_t(x) = sum_k exp(-lambda_k t) phi_k(x)^2``.

    Parameters
    ----------
    evals : (K,) array_like of float
        Eigenvalues (pass only those to sum over, e.g. without the zero one).
    evecs : (p, K) array_like of float
        The matching eigenvectors at the ``p`` points of interest (rows).
    times : (T,) array_like of float
        Diffusion times.
    normalize : bool
        Divide each time column by the heat trace ``sum_k exp(-lambda_k t)`` of the same
        eigenvalues (Sun et al.'s "scaled HKS"): each column then has surface mean
        ``1 / area``, so that no time scale dominates a Euclidean distance.

    Returns
    -------
    (p, T) float64
        Positive where some ``phi_k(x) != 0``.
    """
    lam = np.asarray(evals, dtype=np.float64)
    phi = np.asarray(evecs, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    decay = np.exp(-np.outer(lam, t))                       # (K, T)
    hks = np.einsum("pk,kt->pt", phi * phi, decay)          # (p, K) x (K, T) -> (p, T)
    if normalize:
        hks = hks / decay.sum(axis=0)[None, :]
    return hks


def hks_times(evals: ArrayLike, n_times: int) -> NDArray[np.float64]:
    """Sun et al.'s times: log-spaced over ``[4 ln10 / lambda_max, 4 ln10 / lambda_min]``.

    Parameters
    ----------
    evals : (K,) array_like of float
        Positive eigenvalues (the zero eigenvalue already left out).
    n_times : int
        Number of times (Sun et al.'s code takes 100 log-steps, i.e. 101 times).

    Returns
    -------
    (n_times,) float64
        Ascending times.
    """
    lam = _positive(evals)
    return np.geomspace(LN10_4 / lam.max(), LN10_4 / lam.min(), n_times)


def wks_energies(evals: ArrayLike, n_energies: int, variance: float) -> tuple[NDArray[np.float64], float]:
    """Aubry et al.'s log-energies and filter width.

    Parameters
    ----------
    evals : (K,) array_like of float
        Positive eigenvalues (the zero eigenvalue already left out).
    n_energies : int
        Number of energies, >= 2.
    variance : float
        The width factor: ``sigma = variance * (e_2 - e_1)``.

    Returns
    -------
    energies : (n_energies,) float64
        ``linspace(log lambda_min, log lambda_max / 1.02, n_energies)``.
    sigma : float
        Standard deviation of the log-normal filters in log-energy.

    Raises
    ------
    DescriptorInputError
        If ``log lambda_max / 1.02 <= log lambda_min`` (too narrow a spectrum: the rule is
        meant for eigenvalues > 1, as on unit-area meshes).
    """
    lam = _positive(evals)
    lo, hi = math.log(lam.min()), math.log(lam.max()) / 1.02
    if not hi > lo:
        raise DescriptorInputError(
            f"WKS energies need log(lambda_max)/1.02 > log(lambda_min), got {hi:.4g} <= {lo:.4g} "
            f"(eigenvalues in [{lam.min():.4g}, {lam.max():.4g}]); scale the mesh to unit area "
            "or compute more eigenpairs"
        )
    e = np.linspace(lo, hi, n_energies)
    return e, float(variance * (e[1] - e[0]))


def wave_kernel_signature(evals: ArrayLike, evecs: ArrayLike, energies: ArrayLike,
                          sigma: float) -> NDArray[np.float64]:
    """Wave kernel signature, Eq. 4-5, with log-normal energy filters.

    ``wks_e(x) = sum_k f_e^2(lambda_k) phi_k(x)^2 / sum_k f_e^2(lambda_k)`` with
    ``f_e^2(lambda) = exp(-(e - log lambda)^2 / (2 sigma^2))``.

    Parameters
    ----------
    evals : (K,) array_like of float
        Positive eigenvalues.
    evecs : (p, K) array_like of float
        The matching eigenvectors at the ``p`` points of interest.
    energies : (E,) array_like of float
        Log-energies ``e``.
    sigma : float
        Filter width in log-energy, > 0.

    Returns
    -------
    (p, E) float64
        A weighted mean of the ``phi_k(x)^2``: positive, and of surface mean ``1 / area``.
    """
    lam = _positive(evals)
    phi = np.asarray(evecs, dtype=np.float64)
    e = np.asarray(energies, dtype=np.float64)
    f2 = np.exp(-((e[None, :] - np.log(lam)[:, None]) ** 2) / (2.0 * sigma * sigma))  # (K, E)
    wks = np.einsum("pk,ke->pe", phi * phi, f2)            # (p, K) x (K, E) -> (p, E)
    return wks / f2.sum(axis=0)[None, :]


def scale_invariant_hks(evals: ArrayLike, evecs: ArrayLike, base: float, taus: ArrayLike,
                        n_frequencies: int) -> NDArray[np.float64]:
    """Scale-invariant HKS (Bronstein & Kokkinos 2010).

    The HKS at times ``t = base ** tau``, its logarithm, the forward difference in ``tau``
    (which removes the amplitude factor of a global scaling), then the magnitude of the
    discrete Fourier transform (which removes the shift in ``tau``); the first
    ``n_frequencies`` magnitudes (from the zero frequency) are kept.

    Parameters
    ----------
    evals : (K,) array_like of float
        Eigenvalues, the zero one included: it keeps ``log h`` flat at large times, so that
        the derivative vanishes at both ends of the window.
    evecs : (p, K) array_like of float
        The matching eigenvectors at the ``p`` points of interest.
    base : float
        Base of the logarithmic time sampling, > 1.
    taus : (S,) array_like of float
        Evenly spaced exponents, ``S >= 2``.
    n_frequencies : int
        Number of Fourier magnitudes to keep, in [1, S // 2].

    Returns
    -------
    (p, n_frequencies) float64
        Non-negative.
    """
    tau = np.asarray(taus, dtype=np.float64)
    hks = heat_kernel_signature(evals, evecs, np.power(base, tau))      # (p, S)
    tiny = np.finfo(np.float64).tiny
    dlog = np.diff(np.log(np.maximum(hks, tiny)), axis=1)             # (p, S - 1)
    return np.abs(np.fft.rfft(dlog, axis=1))[:, :n_frequencies]


def _positive(evals: ArrayLike) -> NDArray[np.float64]:
    lam = np.asarray(evals, dtype=np.float64)
    if lam.ndim != 1 or lam.size == 0 or not np.all(lam > 0):
        raise DescriptorInputError(
            f"expected a non-empty 1-d array of positive eigenvalues, got shape {lam.shape} with "
            f"minimum {lam.min() if lam.size else 'n/a'} (a disconnected mesh has several zero "
            "eigenvalues; use its largest component)"
        )
    return lam


# -- shared plumbing ------------------------------------------------------------------------------
def _check_points(spectrum: Spectrum, points: ArrayLike, owner: str) -> NDArray[np.int64]:
    return check_vertex_indices(points, spectrum.eigenvectors.shape[0], f"{owner}: points",
                                error=DescriptorInputError)


def _without_zero(spectrum: Spectrum, owner: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenvalues and eigenvectors without the first (zero) eigenpair, as Sun's and Aubry's codes."""
    if spectrum.k < 2:
        raise DescriptorInputError(f"{owner} needs a spectrum of at least 2 eigenpairs, got {spectrum.k}")
    lam = spectrum.eigenvalues[1:]
    scale = float(spectrum.eigenvalues[-1])
    if not lam[0] > 1e-9 * scale:
        raise DescriptorInputError(
            f"{owner}: expected one zero eigenvalue (a connected mesh), got a second of {lam[0]:.3g}; "
            "compute the spectrum of the mesh's largest component"
        )
    return lam, spectrum.eigenvectors[:, 1:]


# -- plugins ------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class HeatKernelSignature:
    """Heat kernel signature, Eq. 2-3 (Sun, Ovsjanikov & Guibas 2009).

    Times are log-spaced over ``[4 ln10 / lambda_max, 4 ln10 / lambda_1]`` as in Sun et al.'s
    code; the zero eigenpair is left out.

    Parameters
    ----------
    n_times : int
        Number of diffusion times. Sun et al.'s code takes 100 log-steps, so 101 times.
    normalize : bool
        Divide each time column by the heat trace ``sum_k exp(-lambda_k t)`` (Sun et al.'s
        "scaled HKS"), so that every time scale weighs alike in a Euclidean distance; without
        it the smallest times, where the HKS is largest, dominate.
    """

    name: ClassVar[str] = "hks"
    n_times: int = 101
    normalize: bool = True

    def __post_init__(self) -> None:
        check_int(self.name, "n_times", self.n_times, low=1)
        check_bool(self.name, "normalize", self.normalize)

    def compute(self, spectrum: Spectrum, points: NDArray[np.int64]) -> Descriptors:
        """Return the HKS (k, n_times) at the vertices ``points`` (k,); scales are the times."""
        pts = _check_points(spectrum, points, self.name)
        lam, phi = _without_zero(spectrum, self.name)
        times = hks_times(lam, self.n_times)
        values = heat_kernel_signature(lam, phi[pts], times, normalize=self.normalize)
        return Descriptors(values=values, name=self.name, scales=times)


@dataclass(frozen=True, kw_only=True)
class WaveKernelSignature:
    """Wave kernel signature, Eq. 4-5 (Aubry, Schlickewei & Cremers 2011).

    Log-normal band-pass filters at energies evenly spaced over
    ``[log lambda_1, log lambda_max / 1.02]``, of width ``variance`` times the energy step;
    each energy is normalised by ``sum_k f_e^2(lambda_k)``, as in Aubry et al.'s code. The zero
    eigenpair is left out.

    Parameters
    ----------
    n_energies : int
        Number of energies (100 in Aubry et al.'s code).
    variance : float
        Filter width in units of the energy step (6 in Aubry et al.'s code).
    """

    name: ClassVar[str] = "wks"
    n_energies: int = 100
    variance: float = 6.0

    def __post_init__(self) -> None:
        check_int(self.name, "n_energies", self.n_energies, low=2)
        check_float(self.name, "variance", self.variance, low=0.0, closed="neither")

    def compute(self, spectrum: Spectrum, points: NDArray[np.int64]) -> Descriptors:
        """Return the WKS (k, n_energies) at ``points`` (k,); scales are the log-energies."""
        pts = _check_points(spectrum, points, self.name)
        lam, phi = _without_zero(spectrum, self.name)
        energies, sigma = wks_energies(lam, self.n_energies, self.variance)
        values = wave_kernel_signature(lam, phi[pts], energies, sigma)
        return Descriptors(values=values, name=self.name, scales=energies)


@dataclass(frozen=True, kw_only=True)
class ScaleInvariantHKS:
    """Scale-invariant heat kernel signature (Bronstein & Kokkinos 2010).

    HKS at times ``t = base ** tau`` for ``tau`` from ``tau_min`` to ``tau_max`` in steps of
    ``tau_step``, then log, derivative in ``tau`` and Fourier magnitude. Bronstein & Kokkinos
    use base 2 and tau 1 to 25 in steps of 1/16 on shapes in their raw units; the default
    window keeps their 24 octaves and step but starts at ``2**-18`` so that it spans the
    diffusion times of a unit-area mesh (``1/lambda_max`` ~ 1e-3 to ``1/lambda_1`` ~ 0.1 with
    100 eigenpairs). All eigenpairs are used, the zero one included.

    Parameters
    ----------
    base : float
        Base of the logarithmic time sampling.
    tau_min : float
        Smallest exponent.
    tau_max : float
        Largest exponent.
    tau_step : float
        Step of the exponent.
    n_frequencies : int
        Number of Fourier magnitudes kept, from the zero frequency up.
    """

    name: ClassVar[str] = "sihks"
    base: float = 2.0
    tau_min: float = -18.0
    tau_max: float = 6.0
    tau_step: float = 1.0 / 16.0
    n_frequencies: int = 6

    def __post_init__(self) -> None:
        check_float(self.name, "base", self.base, low=1.0, closed="neither")
        check_float(self.name, "tau_min", self.tau_min)
        check_float(self.name, "tau_max", self.tau_max, low=float(self.tau_min), closed="neither")
        check_float(self.name, "tau_step", self.tau_step, low=0.0, high=float(self.tau_max - self.tau_min),
                    closed="right")
        check_int(self.name, "n_frequencies", self.n_frequencies, low=1, high=self.n_samples // 2)

    @property
    def n_samples(self) -> int:
        """Number of time samples ``S`` (the derivative has ``S - 1``)."""
        return int(math.floor((self.tau_max - self.tau_min) / self.tau_step + 1e-9)) + 1

    @property
    def taus(self) -> NDArray[np.float64]:
        """(S,) float64: the exponents."""
        return np.asarray(self.tau_min + self.tau_step * np.arange(self.n_samples), dtype=np.float64)

    def compute(self, spectrum: Spectrum, points: NDArray[np.int64]) -> Descriptors:
        """Return the SI-HKS (k, n_frequencies) at ``points`` (k,); scales are frequency indices."""
        pts = _check_points(spectrum, points, self.name)
        values = scale_invariant_hks(spectrum.eigenvalues, spectrum.eigenvectors[pts], self.base,
                                     self.taus, self.n_frequencies)
        return Descriptors(values=values, name=self.name,
                           scales=np.arange(self.n_frequencies, dtype=np.float64))


@hookimpl
def hiercorr_register_descriptors(register: Register) -> None:
    """Register the built-in spectral descriptors: hks, wks, sihks."""
    register(HeatKernelSignature)
    register(WaveKernelSignature)
    register(ScaleInvariantHKS)
