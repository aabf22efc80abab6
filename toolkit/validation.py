"""Validators shared by every stage (in the manner of scikit-learn's ``utils.validation``).

Each returns the checked value as a fresh or converted array and raises one of hiercorr's own
errors, given by the caller, with a message that says what was expected and what came.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import HiercorrError, InvalidInputError

__all__ = ["check_vertex_indices", "check_distance_matrix"]


def check_vertex_indices(values: ArrayLike, n_vertices: int, name: str = "indices", *,
                         allow_unknown: bool = False,
                         error: type[HiercorrError] = InvalidInputError) -> NDArray[np.int64]:
    """A 1-d array of vertex ids in ``[0, n_vertices)`` (``-1`` allowed with ``allow_unknown``).

    Parameters
    ----------
    values : (k,) array_like of int
    n_vertices : int
        Number of vertices of the mesh the ids refer to.
    name : str
        What the ids are, for the message (e.g. ``"sources of HeatGeodesics"``).
    allow_unknown : bool
        Accept ``-1`` as "unknown" (ground-truth maps).
    error : type
        The exception raised (a subclass of :class:`HiercorrError`).

    Returns
    -------
    (k,) int64
        A copy.

    Raises
    ------
    error
        If ``values`` is not 1-d, not integer, or holds an id outside the range.
    """
    arr = np.asarray(values)
    if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
        raise error(f"{name} must be a 1-d array of integer vertex indices, got dtype {arr.dtype} shape {arr.shape}")
    arr = arr.astype(np.int64, copy=True)
    low = -1 if allow_unknown else 0
    if arr.size and (int(arr.min()) < low or int(arr.max()) >= n_vertices):
        raise error(f"{name} must be vertex indices in [{low}, {n_vertices - 1}], got values in "
                    f"[{int(arr.min())}, {int(arr.max())}]")
    return arr


def check_distance_matrix(distances: ArrayLike, name: str = "distances", *, allow_inf: bool = False,
                          symmetric: bool = True,
                          error: type[HiercorrError] = InvalidInputError) -> NDArray[np.float64]:
    """A square matrix of non-negative distances.

    Parameters
    ----------
    distances : (k, k) array_like of float
    name : str
        Who asks or what it is, for the message.
    allow_inf : bool
        Accept infinite entries (points on different components).
    symmetric : bool
        Require ``D == D.T`` (to a relative 1e-6).
    error : type
        The exception raised.

    Returns
    -------
    (k, k) float64
        Without a copy where possible.

    Raises
    ------
    error
        If the matrix is not numeric, not square, NaN, negative, infinite (unless allowed) or
        not symmetric (when required).
    """
    try:
        d = np.asarray(distances, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be numbers, got {exc}") from None
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise error(f"{name} must be a square (k, k) matrix, got shape {d.shape}")
    if np.isnan(d).any() or (not allow_inf and not np.all(np.isfinite(d))):
        raise error(f"{name} must be {'non-NaN' if allow_inf else 'finite'}, got NaN or infinity "
                    "(are some points on another connected component?)")
    if d.size and d.min() < 0:
        raise error(f"{name} must be non-negative, got minimum {d.min():g}")
    if symmetric and d.size:
        fin = np.isfinite(d)
        big = float(d[fin].max()) if fin.any() else 1.0
        if not (np.array_equal(fin, fin.T)
                and np.allclose(d[fin], d.T[fin], rtol=1e-6, atol=1e-9 * max(big, 1.0))):
            raise error(f"{name} must be symmetric, got max |D - D^T| = {np.nanmax(np.abs(d - d.T)):g}")
    return d
