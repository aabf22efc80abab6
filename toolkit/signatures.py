"""Spectral point signatures: HKS, WKS and scale-invariant HKS, as pure functions on eigenpairs.

The descriptor plugins (:mod:`hiercorr.plugins.spectral_descriptors`) pick their scales from a
shape's spectrum and call these; the ``fmap`` refiner's seed snapping (:mod:`hiercorr.seeds`)
and the partial mode's rescaled descriptors (:mod:`hiercorr.partial_scale`) call them too.

References
----------
Sun, Ovsjanikov, Guibas 2009, "A concise and provably informative multi-scale signature based
on heat diffusion" (HKS). Aubry, Schlickewei, Cremers 2011, "The wave kernel signature: a
quantum mechanical approach to shape analysis" (WKS). Bronstein, Kokkinos 2010,
"Scale-invariant heat kernel signatures for non-rigid shape recognition" (SI-HKS).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DescriptorInputError

__all__ = [
    "LN10_4",
    "heat_kernel_signature",
    "heat_trace",
    "hks_times",
    "wave_kernel_signature",
    "wks_energies",
    "scale_invariant_hks",
]

LN10_4 = 4.0 * math.log(10.0)
"""``4 ln 10``: Sun et al.'s time range is ``[4 ln 10 / lambda_max, 4 ln 10 / lambda_1]``."""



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


