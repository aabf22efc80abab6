"""Spectral point descriptors: HKS, WKS and scale-invariant HKS (kind "descriptor").

The maths are pure functions on eigenvalue/eigenvector arrays in :mod:`hiercorr.signatures`
(import them from there); each plugin class stores its parameters, picks its scales from the spectrum
and calls them.

All three assume the spectrum of a working mesh scaled to unit area (as the pipeline makes
it): HKS and WKS choose their times and energies from the eigenvalues, so they adapt to any
scale; SI-HKS samples fixed times whose default window is placed for unit area. The references
are in :mod:`hiercorr.signatures`.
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
from hiercorr.signatures import (
    heat_kernel_signature,
    hks_times,
    scale_invariant_hks,
    wave_kernel_signature,
    wks_energies,
)
from hiercorr.validation import check_vertex_indices

__all__ = ["HeatKernelSignature", "WaveKernelSignature", "ScaleInvariantHKS"]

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
