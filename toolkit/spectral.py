"""Laplace-Beltrami operator of a triangle mesh: cotangent stiffness, lumped mass, eigenpairs.

All functions are pure functions on ``(vertices, faces)`` arrays; nothing here mutates its
inputs. The discrete problem is the generalised symmetric eigenproblem

.. math:: L \\phi = \\lambda M \\phi,

with ``L`` the positive semi-definite cotangent stiffness matrix and ``M = diag(mass)`` the
lumped (barycentric) mass matrix, so that eigenvalues approximate those of ``-Delta`` (on the
unit sphere: ``l (l + 1)`` with multiplicity ``2 l + 1``).
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray
from threadpoolctl import threadpool_limits

from .errors import InvalidMeshError, SpectralError
from .params import check_float, check_int
from .results import Spectrum

__all__ = [
    "SpectralError",
    "extend_spectrum",
    "cotangent_laplacian",
    "mass_matrix",
    "eigenpairs",
    "DENSE_MAX_VERTICES",
    "ARPACK_TOL",
    "default_ncv",
]

log = logging.getLogger(__name__)

DENSE_MAX_VERTICES = 400
"""Meshes with at most this many vertices are solved densely (``scipy.linalg.eigh``): exact,
and free of ARPACK's requirement ``k < n``."""

_SHIFT_FACTOR = 1e-6
"""The shift-invert shift is ``-_SHIFT_FACTOR * median(diag(L) / mass)``: slightly negative,
so ``L - sigma M`` is positive definite, and proportional to the mesh's own eigenvalue scale so
that scaling a mesh scales every step of the computation the same way."""


ARPACK_TOL = 0.0
"""ARPACK's relative accuracy of the Ritz values: 0, machine precision (scipy's default).
A looser 1e-8 was 0.77-0.90x the time on TOSCA cat0, centaur0, horse0, gorilla1 at 10k
vertices, k = 100 (eigenvalues and HKS/WKS equal to 2e-10), but on the 2,562-vertex icosphere
it misses one copy of the 7-fold eigenvalue l = 3 and returns l = 4's 19.87 in its place:
symmetric shapes have repeated eigenvalues, and a missing eigenpair changes every
descriptor; so the tolerance stays exact."""


def default_ncv(k: int) -> int:
    """ARPACK's Lanczos basis size for ``k`` eigenpairs: ``max(3 k // 2 + 1, 20)``.

    scipy's default is ``max(2 k + 1, 20)``. On TOSCA cat0 at 10k vertices, k = 100, tol 0
    (``benchmarks/bench_eigenpairs.py``, median of three interleaved rounds) a basis of 150
    took 0.85x scipy's time and 120 0.96x: fewer Lanczos vectors make each restart cheaper
    but need more restarts; the eigenvalues agree to 4e-15 of the largest.
    """
    return max(3 * k // 2 + 1, 20)




def _check_arrays(vertices: ArrayLike, faces: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Return validated float64 vertices (n, 3) and int64 faces (m, 3) (copies never written)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise InvalidMeshError(f"vertices must have shape (n, 3) with n >= 1, got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise InvalidMeshError(f"faces must have shape (m, 3) with m >= 1, got {f.shape}")
    if f.dtype.kind not in "iu":
        raise InvalidMeshError(f"faces must hold integer vertex indices, got dtype {f.dtype}")
    if not np.all(np.isfinite(v)):
        raise InvalidMeshError("vertex coordinates must be finite, got NaN or infinity")
    f = f.astype(np.int64, copy=False)
    lo, hi = int(f.min()), int(f.max())
    if lo < 0 or hi >= v.shape[0]:
        raise InvalidMeshError(f"face indices must lie in [0, {v.shape[0] - 1}], got values in [{lo}, {hi}]")
    return v, f


def _corner_cotangents(v: NDArray[np.float64], f: NDArray[np.int64]) -> NDArray[np.float64]:
    """(m, 3) float64: cotangent of the angle at each corner of each face (0 on degenerate faces)."""
    p = v[f]                                            # (m, 3 corners, 3 coords)
    a = np.roll(p, -1, axis=1) - p                      # corner c -> next corner
    b = np.roll(p, -2, axis=1) - p                      # corner c -> previous corner
    dot = np.einsum("mcx,mcx->mc", a, b)                # (m, 3)
    cross = np.linalg.norm(np.cross(a, b), axis=2)      # (m, 3), = 2 * face area at every corner
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = np.where(cross > 0.0, dot / cross, 0.0)
    n_bad = int(np.count_nonzero(cross[:, 0] == 0.0))
    if n_bad:
        log.warning("cotangent_laplacian: %d degenerate (zero-area) faces get zero weights", n_bad)
    return cot


def cotangent_laplacian(vertices: ArrayLike, faces: ArrayLike) -> sp.csr_matrix:
    """Cotangent stiffness matrix ``L = D - W`` of a triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex positions.
    faces : (m, 3) array_like of int
        Triangles as vertex indices.

    Returns
    -------
    L : (n, n) scipy.sparse.csr_matrix of float64
        Symmetric positive semi-definite, zero row sums; off-diagonal ``L[i, j] = -w_ij`` with
        ``w_ij = (cot a_ij + cot b_ij) / 2`` summed over the (one or two) faces sharing edge
        ``ij``, ``a_ij, b_ij`` the angles opposite to it.

    Raises
    ------
    InvalidMeshError
        If the arrays are not a triangle mesh (shapes, dtype, NaN, indices out of range).

    Notes
    -----
    Zero-area faces contribute nothing (a warning is logged). Obtuse triangles give negative
    weights, as the cotangent formula does; ``L`` stays positive semi-definite.
    """
    v, f = _check_arrays(vertices, faces)
    n = v.shape[0]
    cot = _corner_cotangents(v, f)                      # (m, 3): angle at corner c
    # the angle at corner c is opposite the edge (c+1, c+2)
    i = np.roll(f, -1, axis=1).ravel()
    j = np.roll(f, -2, axis=1).ravel()
    w = 0.5 * cot.ravel()
    W = sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                      shape=(n, n)).tocsr()
    W.sum_duplicates()
    L = sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W
    L = sp.csr_matrix(L)
    L.sort_indices()
    return L


def mass_matrix(vertices: ArrayLike, faces: ArrayLike) -> NDArray[np.float64]:
    """Lumped (barycentric) mass of each vertex: a third of the area of each incident face.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex positions.
    faces : (m, 3) array_like of int
        Triangles as vertex indices.

    Returns
    -------
    mass : (n,) float64
        Non-negative; sums to the surface area. Zero for a vertex that no face uses.
    """
    v, f = _check_arrays(vertices, faces)
    p = v[f]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)  # (m,)
    return np.bincount(f.ravel(), weights=np.repeat(area / 3.0, 3), minlength=v.shape[0])  # type: ignore[return-value]  # numpy/matplotlib stubs are stricter than the code needs


def _fix_signs(phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Flip each column so that its entry of largest magnitude is positive (determinism)."""
    idx = np.argmax(np.abs(phi), axis=0)
    s = np.sign(phi[idx, np.arange(phi.shape[1])])
    s[s == 0] = 1.0
    return phi * s


def _m_orthonormalise(phi: NDArray[np.float64], mass: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return ``phi @ R^-1`` with ``R^T R = phi^T M phi``, so that the result is M-orthonormal."""
    gram = phi.T @ (mass[:, None] * phi)                # (k, k)
    try:
        r = scipy.linalg.cholesky(gram, lower=False)
    except scipy.linalg.LinAlgError as exc:
        raise SpectralError(f"eigenvectors are linearly dependent (Gram matrix not positive definite): {exc}") from None
    return scipy.linalg.solve_triangular(r, phi.T, trans="T", lower=False).T


def eigenpairs(vertices: ArrayLike, faces: ArrayLike, k: int, *, ncv: int | None = None,
               tol: float = ARPACK_TOL, laplacian: sp.spmatrix | None = None) -> Spectrum:
    """The ``k`` smallest eigenpairs of ``L phi = lambda M phi`` (cotangent ``L``, lumped ``M``).

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex positions.
    faces : (m, 3) array_like of int
        Triangles as vertex indices.
    k : int
        Number of eigenpairs, >= 1. If ``k >= n`` it is clamped to ``n - 1`` with a warning.
    ncv : int, optional
        ARPACK's Lanczos basis size (sparse path only), clamped to ``[k + 1, n - 1]``; None
        takes :func:`default_ncv`.
    tol : float, default :data:`ARPACK_TOL` (0)
        ARPACK's relative accuracy of the Ritz values (sparse path only); 0 is machine
        precision. A looser value can miss copies of repeated eigenvalues.
    laplacian : (n, n) scipy.sparse matrix, optional
        :func:`cotangent_laplacian` of this mesh when the caller has built it already (so that
        a second solve, :func:`extend_spectrum`, does not build it again); None builds it.

    Returns
    -------
    Spectrum
        ``eigenvalues`` (k,) ascending, clipped at 0; ``eigenvectors`` (n, k) M-orthonormal
        (``phi.T @ diag(mass) @ phi = I``), each column's largest-magnitude entry positive;
        ``mass`` (n,).

    Raises
    ------
    ConfigError
        If ``k`` is not an int >= 1.
    InvalidMeshError
        If the arrays are not a triangle mesh, or ``laplacian`` is not ``(n, n)``.
    SpectralError
        If the mesh has fewer than 3 vertices, a vertex that no face uses (zero mass), or
        ARPACK fails to converge or the shifted matrix cannot be factorised.

    Notes
    -----
    Large meshes use ARPACK in shift-invert mode (``scipy.sparse.linalg.eigsh`` with a small
    negative ``sigma`` proportional to the mesh's eigenvalue scale) with a fixed start vector,
    under ``threadpoolctl.threadpool_limits(1)``: BLAS threading makes ARPACK's many small
    dense operations several times slower. Meshes with at most :data:`DENSE_MAX_VERTICES`
    vertices are solved densely. The result is deterministic for a given input.
    """
    k = check_int("eigenpairs", "k", k, low=1)
    if ncv is not None:
        ncv = check_int("eigenpairs", "ncv", ncv, low=2)
    tol = check_float("eigenpairs", "tol", tol, low=0.0)
    v, f = _check_arrays(vertices, faces)
    n = v.shape[0]
    if n < 3:
        raise SpectralError(f"the eigenproblem needs a mesh of at least 3 vertices, got {n}")
    if k >= n:
        log.warning("eigenpairs: asked for k=%d eigenpairs of a mesh with %d vertices; computing %d",
                    k, n, n - 1)
        k = n - 1
    mass = mass_matrix(v, f)
    if np.any(mass <= 0.0):
        bad = np.flatnonzero(mass <= 0.0)
        raise SpectralError(
            f"every vertex needs a positive mass (an incident face of non-zero area), got "
            f"{bad.size} vertices without (first: {bad[:5].tolist()}); remove unreferenced vertices"
        )
    L = _given_or_built(laplacian, v, f)
    with threadpool_limits(limits=1):
        if n <= DENSE_MAX_VERTICES:
            lam, phi = scipy.linalg.eigh(L.toarray(), np.diag(mass), subset_by_index=[0, k - 1])
        else:
            basis = default_ncv(k) if ncv is None else ncv
            lam, phi = _eigsh_shift_invert(L, mass, k, ncv=min(max(basis, k + 1), n - 1), tol=tol)
        order = np.argsort(lam, kind="stable")
        lam, phi = lam[order], phi[:, order]
        # inside the one-thread limit too: on a loaded machine a threaded BLAS made this
        # (n, k) x (k, n) product take 0.6 s at n = 10k, k = 100 (20 ms on one thread)
        phi = _fix_signs(_m_orthonormalise(phi, mass))
    lam = np.clip(lam, 0.0, None)
    log.debug("eigenpairs: n=%d k=%d lambda in [%.3g, %.3g]", n, k, lam[0], lam[-1])
    return Spectrum(eigenvalues=lam, eigenvectors=phi, mass=mass)


def _given_or_built(laplacian: sp.spmatrix | None, v: NDArray[np.float64], f: NDArray[np.int64]) -> sp.csr_matrix:
    """``laplacian`` (checked to be ``(n, n)``, as CSR) or :func:`cotangent_laplacian` of ``(v, f)``."""
    n = v.shape[0]
    if laplacian is None:
        return cotangent_laplacian(v, f)
    if not sp.issparse(laplacian) or laplacian.shape != (n, n):
        raise InvalidMeshError(f"the given Laplacian must be a sparse ({n}, {n}) matrix, got "
                               f"{type(laplacian).__name__} {getattr(laplacian, 'shape', None)}")
    return sp.csr_matrix(laplacian)


def _eigsh_shift_invert(L: sp.csr_matrix, mass: NDArray[np.float64], k: int, *, ncv: int,
                        tol: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """ARPACK shift-invert solve of ``L phi = lambda diag(mass) phi`` near a small negative shift."""
    n = L.shape[0]
    scale = float(np.median(L.diagonal() / mass))
    sigma = -_SHIFT_FACTOR * (scale if scale > 0 else 1.0)
    M = sp.diags(mass).tocsc()
    v0 = np.random.default_rng(0).standard_normal(n)
    try:
        lu = spla.splu((L - sigma * M).tocsc())
    except RuntimeError as exc:
        raise SpectralError(f"the shifted Laplacian L - sigma M (sigma={sigma:.3g}) could not be factorised: {exc}") from None
    op_inv = spla.LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)
    try:
        lam, phi = spla.eigsh(L, k=k, M=M, sigma=sigma, which="LM", v0=v0, OPinv=op_inv,
                               ncv=ncv, tol=tol)
    except spla.ArpackNoConvergence as exc:
        raise SpectralError(
            f"ARPACK did not converge: {len(exc.eigenvalues)} of {k} eigenpairs found for a mesh "
            f"of {n} vertices"
        ) from None
    except spla.ArpackError as exc:
        raise SpectralError(f"ARPACK failed for k={k} on a mesh of {n} vertices: {exc}") from None
    return lam, phi


def extend_spectrum(vertices: ArrayLike, faces: ArrayLike, spectrum: Spectrum, k: int, *,
                    laplacian: sp.spmatrix | None = None) -> Spectrum:
    """The ``k`` smallest eigenpairs, given the first ``spectrum.k`` of them (spectrum slicing).

    The eigenpairs above ``lambda_k0`` (``k0 = spectrum.k``) are found by a second shift-invert
    solve centred in the range Weyl's law predicts for them (``lambda_j ~ j``: the shift at
    ``lambda_k0 (1 + k / k0) / 2``), asking for ``1.3 (k - k0) + 10`` eigenpairs nearest the
    shift, so that the window reaches below ``lambda_k0``; only those in the inner 80% of its
    reach above the shift are kept (a Krylov solve finds the copies of a repeated eigenvalue at
    the window's edge last). Its eigenvectors that lie in the span of the given ones (the
    overlap) are recognised by their M-projection and dropped, by groups of equal eigenvalues,
    so that a repeated eigenvalue split between the two solves is handled; the overlap also
    proves that no eigenpair between the two windows is missed. Without an overlap, or with too
    few eigenpairs inside (Weyl's law off for this mesh), the window is widened, and after three
    tries everything is solved at once. On a 10k-vertex mesh, 100 -> 160 costs about 0.7x the
    first solve, against 2.1-2.7x for solving for 160 again (docs/paper-reading.md, "Issue 12,
    fifth session"). The first ``k0`` eigenpairs are returned unchanged (the same arrays), so
    descriptors computed from them do not move.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    spectrum : Spectrum
        The first eigenpairs of this mesh, as :func:`eigenpairs` returns them.
    k : int
        Eigenpairs wanted (clamped to ``n - 1``); ``k <= spectrum.k`` (0 included) returns
        ``spectrum``.
    laplacian : (n, n) scipy.sparse matrix, optional
        :func:`cotangent_laplacian` of this mesh, when the caller has it (as for
        :func:`eigenpairs`); None builds it when a window solve runs.

    Returns
    -------
    Spectrum
        ``k`` eigenpairs, the first ``spectrum.k`` those given, the others M-orthonormal to
        them and to each other, each column's largest-magnitude entry positive.

    Raises
    ------
    SpectralError
        As :func:`eigenpairs`; or if ``spectrum`` does not belong to this mesh.
    InvalidMeshError
        If ``laplacian`` is not ``(n, n)``.
    """
    k = check_int("extend_spectrum", "k", k, low=0)
    v, f = _check_arrays(vertices, faces)
    n, k0 = v.shape[0], spectrum.k
    k = min(k, n - 1)
    if k <= k0:
        return spectrum
    if spectrum.eigenvectors.shape[0] != n:
        raise SpectralError(f"the spectrum has {spectrum.eigenvectors.shape[0]} vertices, the mesh {n}")
    phi0, mass, top = spectrum.eigenvectors, spectrum.mass, float(spectrum.eigenvalues[-1])
    if n > DENSE_MAX_VERTICES and top > 0.0:
        sliced = _sliced(_given_or_built(laplacian, v, f), spectrum, k)
        if sliced is not None:
            return sliced
    full = eigenpairs(v, f, k, laplacian=laplacian)  # small meshes (the dense path), or every window failed
    new_lam, new_phi, _ = _outside_span(full.eigenvalues, full.eigenvectors, phi0, mass, top)
    return _appended(spectrum, new_lam[:k - k0], _fix_signs(new_phi[:, :k - k0]))


def _sliced(L: sp.csr_matrix, spectrum: Spectrum, k: int) -> Spectrum | None:
    """The window solves of :func:`extend_spectrum` (up to three, widening); None when none of
    them gives an overlapping window with enough eigenpairs inside."""
    phi0, mass, top = spectrum.eigenvectors, spectrum.mass, float(spectrum.eigenvalues[-1])
    n, k0 = phi0.shape[0], spectrum.k
    extra = k - k0
    with threadpool_limits(limits=1):
        for attempt in range(3):
            want = min(int((1.3 + 0.5 * attempt) * extra) + 10, n - 2)
            sigma = top * (1.0 + k / k0) / 2.0 * (1.0 + 0.01 * attempt)  # moved a little on a retry
            try:
                lam, phi = _eigsh_near(L, mass, sigma, want)
            except SpectralError as exc:  # a shift on an eigenvalue (singular) or no convergence
                log.debug("extend_spectrum: %s; retrying", exc)
                continue
            new_lam, new_phi, overlap = _outside_span(lam, phi, phi0, mass, top)
            # Krylov solves find the copies of a repeated eigenvalue at a window's edge last:
            # trust only the inner 80% of the window's reach above the shift
            inner = new_lam < sigma + 0.8 * float(np.max(np.abs(lam - sigma)))
            new_lam, new_phi = new_lam[inner], new_phi[:, inner]
            if overlap and new_lam.size >= extra:
                return _appended(spectrum, new_lam[:extra], _fix_signs(new_phi[:, :extra]))
            log.debug("extend_spectrum: window %d at sigma %.4g: overlap %s, %d new of %d; widening",
                      want, sigma, overlap, new_lam.size, extra)
    return None


def _eigsh_near(L: sp.csr_matrix, mass: NDArray[np.float64], sigma: float,
                count: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The ``count`` eigenpairs of ``L phi = lambda M phi`` nearest ``sigma`` (shift-invert)."""
    n = L.shape[0]
    M = sp.diags(mass).tocsc()
    try:
        lu = spla.splu((L - sigma * M).tocsc())
    except RuntimeError as exc:
        raise SpectralError(f"L - sigma M (sigma={sigma:.3g}) could not be factorised: {exc}") from None
    op_inv = spla.LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)
    v0 = np.random.default_rng(1).standard_normal(n)
    try:
        lam, phi = spla.eigsh(L, k=count, M=M, sigma=sigma, which="LM", v0=v0, OPinv=op_inv,
                               ncv=min(max(default_ncv(count), count + 1), n - 1), tol=ARPACK_TOL)
    except (spla.ArpackNoConvergence, spla.ArpackError) as exc:
        raise SpectralError(f"ARPACK failed for {count} eigenpairs near {sigma:.4g} ({n} vertices): {exc}") from None
    order = np.argsort(lam, kind="stable")
    return lam[order], phi[:, order]


def _outside_span(lam: NDArray[np.float64], phi: NDArray[np.float64], phi0: NDArray[np.float64],
                  mass: NDArray[np.float64], top: float) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """The eigenpairs of ``(lam, phi)`` outside the span of ``phi0``, ascending, and whether any
    was inside it (the windows overlap). Equal eigenvalues (relative 1e-8) form one group, whose
    part outside the span is taken as a whole (a repeated eigenvalue split between two solves)."""
    resid = phi - phi0 @ (phi0.T @ (mass[:, None] * phi))
    out_lam: list[float] = []
    out_phi: list[NDArray[np.float64]] = []
    overlap = bool(lam.size) and float(lam[0]) <= top * (1.0 + 1e-8)
    start = 0
    while start < lam.size:
        stop = start + 1
        while stop < lam.size and lam[stop] - lam[start] <= 1e-8 * max(abs(float(lam[start])), 1e-12):
            stop += 1
        block = resid[:, start:stop]
        gram = block.T @ (mass[:, None] * block)
        w, q = np.linalg.eigh(gram)
        fresh = w > 0.25                      # inside the span: ~0; outside: ~1
        if int(fresh.sum()) < stop - start:
            overlap = True
        for j in np.flatnonzero(fresh):
            out_lam.append(float(np.mean(lam[start:stop])))
            out_phi.append(block @ q[:, j] / np.sqrt(w[j]))
        start = stop
    if not out_lam:
        return np.zeros(0), np.zeros((phi.shape[0], 0)), overlap
    return np.asarray(out_lam), _m_orthonormalise(np.stack(out_phi, axis=1), mass), overlap


def _appended(spectrum: Spectrum, lam: NDArray[np.float64], phi: NDArray[np.float64]) -> Spectrum:
    """``spectrum`` followed by the eigenpairs ``(lam, phi)``."""
    return Spectrum(eigenvalues=np.concatenate([spectrum.eigenvalues, np.clip(lam, 0.0, None)]),
                    eigenvectors=np.concatenate([spectrum.eigenvectors, phi], axis=1), mass=spectrum.mass)
