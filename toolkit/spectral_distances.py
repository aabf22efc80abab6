"""Spectral distances from Laplace-Beltrami eigenpairs: biharmonic, commute-time, diffusion.

Each is the Euclidean distance between spectral embeddings
``F(x) = (w(lambda_k)^(1/2) phi_k(x))_k`` over the non-zero eigenpairs, with

- biharmonic (Lipman, Rustamov, Funkhouser 2010): ``w = 1 / lambda^2``;
- commute-time: ``w = 1 / lambda``;
- diffusion at time ``t`` (Coifman and Lafon 2006): ``w = exp(-2 t lambda)``.

They integrate over all paths rather than follow the shortest one, so a thin glued bridge
between two parts shortens them less than it shortens a geodesic. The raw values are not in
geodesic units; :func:`spectral_distances` multiplies them by ``scale`` (the pipeline's
plugin calibrates it so that keypoint distances are comparable to geodesics on unit-area
shapes, which the clustering radii R/S and the matching costs assume).

These are pure functions on arrays; the plugin in :mod:`hiercorr.plugins.geodesics` reads the
spectrum the pipeline has prepared, so no second eigensolve is needed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import SpectralDistanceError

__all__ = ["SpectralDistanceError", "SPECTRAL_KINDS", "spectral_weights", "spectral_embedding",
           "spectral_distances"]

SPECTRAL_KINDS: tuple[str, ...] = ("biharmonic", "commute_time", "diffusion")



def spectral_weights(eigenvalues: ArrayLike, kind: str, t: float = 0.0) -> NDArray[np.float64]:
    """Weights ``w(lambda)`` of the non-zero eigenpairs.

    Parameters
    ----------
    eigenvalues : (k,) array_like of float
        Ascending; entries below ``1e-8 * max`` are the zero (constant) pairs and get weight 0.
    kind : {"biharmonic", "commute_time", "diffusion"}
    t : float
        Diffusion time (``kind="diffusion"`` only), > 0.

    Returns
    -------
    (k,) float64
    """
    lam = np.asarray(eigenvalues, dtype=np.float64)
    if lam.ndim != 1 or lam.size < 2:
        raise SpectralDistanceError(f"eigenvalues must be a 1-d array of at least 2 values, got shape {lam.shape}")
    if kind not in SPECTRAL_KINDS:
        raise SpectralDistanceError(f"kind must be one of {SPECTRAL_KINDS}, got {kind!r}")
    nonzero = lam > 1e-8 * max(float(lam.max()), 1e-300)
    if not nonzero.any():
        raise SpectralDistanceError("every eigenvalue is zero: expected the spectrum of a connected surface")
    safe = np.where(nonzero, lam, 1.0)
    if kind == "biharmonic":
        w = 1.0 / safe ** 2
    elif kind == "commute_time":
        w = 1.0 / safe
    else:
        if not (t > 0 and np.isfinite(t)):
            raise SpectralDistanceError(f"diffusion time t must be a positive number, got {t!r}")
        w = np.exp(-2.0 * t * safe)
    return np.where(nonzero, w, 0.0)


def spectral_embedding(eigenvalues: ArrayLike, eigenvectors: ArrayLike, kind: str, t: float = 0.0
                       ) -> NDArray[np.float64]:
    """(n, k) float64: ``sqrt(w_k) phi_k`` per vertex (see :func:`spectral_weights`)."""
    phi = np.asarray(eigenvectors, dtype=np.float64)
    w = spectral_weights(eigenvalues, kind, t)
    if phi.ndim != 2 or phi.shape[1] != w.size:
        raise SpectralDistanceError(
            f"eigenvectors must be (n, {w.size}) for {w.size} eigenvalues, got shape {phi.shape}"
        )
    return phi * np.sqrt(w)


def spectral_distances(eigenvalues: ArrayLike, eigenvectors: ArrayLike, sources: ArrayLike, *,
                       kind: str = "biharmonic", t: float = 0.0, scale: float = 1.0) -> NDArray[np.float64]:
    """Spectral distances from each source vertex to every vertex.

    Parameters
    ----------
    eigenvalues : (k,) array_like of float
    eigenvectors : (n, k) array_like of float
        M-orthonormal eigenvectors (as :func:`hiercorr.spectral.eigenpairs` returns them).
    sources : (s,) array_like of int
    kind : {"biharmonic", "commute_time", "diffusion"}
    t : float
        Diffusion time (diffusion only).
    scale : float
        Multiplies every distance.

    Returns
    -------
    (s, n) float64
        Nonnegative, zero at each source.
    """
    emb = spectral_embedding(eigenvalues, eigenvectors, kind, t)
    src = np.asarray(sources)
    if src.ndim != 1 or (src.size and (src.dtype.kind not in "iu" or src.min() < 0 or src.max() >= emb.shape[0])):
        raise SpectralDistanceError(f"sources must be vertex indices in [0, {emb.shape[0] - 1}], got {src!r}")
    e_s = emb[src.astype(np.int64)]                                         # (s, k)
    sq = (e_s ** 2).sum(1)[:, None] + (emb ** 2).sum(1)[None, :] - 2.0 * e_s @ emb.T
    d = np.sqrt(np.maximum(sq, 0.0)) * float(scale)
    d[np.arange(src.size), src.astype(np.int64)] = 0.0
    return d
