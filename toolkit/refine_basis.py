"""The refiners' larger eigenbasis of a prepared shape, computed on first use, once per shape.

Preparation computes the eigenpairs the matcher needs (``[spectrum] n_eigenpairs``, for the
descriptors); the dense refiners read more (``[spectrum] refine_eigenpairs``), which
:func:`hiercorr.spectral.extend_spectrum` adds by a second, sliced solve (about 0.7x the first
one at 10k vertices). :class:`RefineBasis` holds that larger basis for one shape: it is computed
only when a refiner asks for it (:attr:`hiercorr.PreparedShape.refine_spectrum`), at most once,
and, when the shape came from (or went into) the pipeline's prepared-shape cache, kept in a file
beside the cache entry (:func:`basis_path`), so that every method of a benchmark and every later
run share it, while a ``refine = "none"`` run never pays for it.

The file holds only the eigenpairs above the prepared ones (NumPy ``.npz`` content, no pickles,
uncompressed: compression saves little on eigenvectors and costs time) with what they extend: the
working mesh's content hash and the prepared eigenvalues, so a file that belongs to another shape
or spectrum is recognised, logged and replaced, never trusted.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import threading
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import scipy.sparse as sp

from .errors import PreparedShapeError
from .results import Spectrum

if TYPE_CHECKING:
    from .prepared import PreparedShape

__all__ = ["RefineBasis", "basis_path", "BASIS_FORMAT"]

log = logging.getLogger(__name__)

T = TypeVar("T")

BASIS_FORMAT = 1
"""Version of the basis file layout."""


def basis_path(shape_path: str | Path) -> Path:
    """The basis file beside the prepared shape saved at ``shape_path``: ``<stem>.basis``
    (not ``.npz``, so that nothing that lists prepared shapes mistakes it for one)."""
    p = Path(shape_path)
    return p.with_name(p.stem + ".basis")


def _fingerprint(shape: "PreparedShape") -> str:
    """What a basis extends: the working mesh and the prepared eigenvalues (sha256, 16 hex)."""
    h = hashlib.sha256(shape.mesh.content_hash.encode())
    h.update(np.ascontiguousarray(shape.spectrum.eigenvalues).tobytes())
    return h.hexdigest()[:16]


class RefineBasis:
    """The refiners' basis of one prepared shape: a lazily filled, thread-safe slot.

    A :class:`~hiercorr.PreparedShape` owns one (``dataclasses.replace`` hands the same slot
    to the copy, so a shape re-expressed in other units does not solve again). It is the one
    mutable part of a prepared shape, a cache like :func:`functools.cached_property`: what it
    returns depends only on the shape.

    Parameters
    ----------
    path : Path, optional
        File beside the prepared shape to read the basis from and write it to (see
        :meth:`keep_at`); None keeps it in memory only.
    laplacian : (n, n) scipy.sparse matrix, optional
        The working mesh's cotangent Laplacian, when preparation built it in this process
        (handed to :func:`~hiercorr.spectral.extend_spectrum` and dropped after use).

    Attributes
    ----------
    seconds : float
        Time spent computing or reading the basis so far (0 while untouched).
    origin : str
        ``""`` (not needed yet), ``"prepared"`` (no extension: the prepared spectrum),
        ``"computed"``, ``"file"`` or ``"given"`` (handed over, e.g. by an old prepared-shape
        file that held it).
    """

    def __init__(self, path: Path | None = None, laplacian: sp.spmatrix | None = None) -> None:
        self._lock = threading.Lock()
        self._memo: dict[tuple[Any, ...], Any] = {}
        self._spectrum: Spectrum | None = None
        self._laplacian = laplacian
        self.path = path
        self.seconds = 0.0
        self.origin = ""

    def __getstate__(self) -> dict[str, Any]:  # a lock does not pickle; the Laplacian is not needed
        state = dict(self.__dict__)
        state.pop("_lock")
        state["_laplacian"] = None
        state["_memo"] = {}  # derived values are recomputed where they are needed
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()
        self.__dict__.setdefault("_memo", {})

    def memo(self, shape: "PreparedShape", key: tuple[Any, ...], compute: Callable[[], T]) -> T:
        """A value that depends only on this shape's basis and on ``key`` (for instance the
        shape's reflection, :mod:`hiercorr.symmetry`, which a refiner needs once per target and
        not once per pair), computed on the first call and kept in memory, not in the file.

        The key is taken together with the shape's fingerprint (its working mesh and prepared
        eigenvalues), so a copy of the shape with another spectrum that shares the slot does not
        read a value made for the first. Two threads asking at once may both compute it; the first
        answer is kept.
        """
        full = (_fingerprint(shape), shape.refine_eigenpairs, *key)
        with self._lock:
            if full in self._memo:
                return self._memo[full]
        value = compute()
        with self._lock:
            return self._memo.setdefault(full, value)

    @property
    def ready(self) -> bool:
        """True when the basis is in memory (asking for it costs nothing)."""
        return self._spectrum is not None

    def keep_at(self, path: Path) -> None:
        """Read the basis from ``path`` when it is needed, and write it there when computed."""
        self.path = Path(path)

    def give(self, spectrum: Spectrum) -> None:
        """Hand over a basis already computed (it is checked against the shape on use)."""
        with self._lock:
            self._spectrum, self.origin = spectrum, "given"

    def get(self, shape: "PreparedShape") -> Spectrum:
        """The shape's spectrum extended to ``shape.refine_eigenpairs`` eigenpairs.

        The first ``shape.spectrum.k`` eigenpairs are the prepared ones (the same arrays);
        ``refine_eigenpairs <= shape.spectrum.k`` returns ``shape.spectrum`` itself.

        Raises
        ------
        SpectralError
            If the extra eigenpairs cannot be computed.
        """
        base = shape.spectrum
        if _wanted(shape) <= base.k:
            self.origin = self.origin or "prepared"
            return base
        with self._lock:
            if self._spectrum is not None and self._fits(self._spectrum, base):
                return self._spectrum
            t0 = time.perf_counter()
            path = self.path
            found = _read(path, shape) if path is not None else None
            if found is None:
                from .spectral import extend_spectrum

                found = extend_spectrum(shape.mesh.vertices, shape.mesh.faces, base, shape.refine_eigenpairs,
                                        laplacian=self._laplacian)
                self.origin = "computed"
                if path is not None:
                    _write(path, shape, found)
            else:
                self.origin = "file"
            self._laplacian = None
            self._spectrum = found
            self.seconds += time.perf_counter() - t0
            log.info("refine_basis: %d eigenpairs (%s) in %.2f s", found.k, self.origin, time.perf_counter() - t0)
            return found

    @staticmethod
    def _fits(basis: Spectrum, base: Spectrum) -> bool:
        """True when ``basis`` extends ``base`` (a slot handed to a copy with another spectrum
        does not)."""
        k0 = base.k
        return (basis.k > k0 and basis.eigenvectors.shape[0] == base.eigenvectors.shape[0]
                and np.array_equal(basis.eigenvalues[:k0], base.eigenvalues))


def _wanted(shape: "PreparedShape") -> int:
    """Eigenpairs the shape's basis holds: ``refine_eigenpairs``, at most ``n - 1``."""
    return min(shape.refine_eigenpairs, shape.mesh.n_vertices - 1)


def _read(path: Path, shape: "PreparedShape") -> Spectrum | None:
    """The basis from ``path``, or None (missing; a bad file is logged and ignored)."""
    if not path.exists():
        return None
    try:
        return _load(path, shape)
    except PreparedShapeError as exc:
        log.warning("refine_basis: recomputing, %s", exc)
        return None


def _write(path: Path, shape: "PreparedShape", basis: Spectrum) -> None:
    """:func:`_save`, or a warning when the folder is not writable (the basis stays in memory)."""
    try:
        _save(path, shape, basis)
    except OSError as exc:
        log.warning("refine_basis: could not keep the basis at %s: %s", path, exc)


def _save(path: Path, shape: "PreparedShape", basis: Spectrum) -> Path:
    """Write the eigenpairs of ``basis`` above ``shape.spectrum`` to ``path``, atomically."""
    from .fileio import atomic_write_bytes

    k0 = shape.spectrum.k
    meta = {"format": BASIS_FORMAT, "k0": k0, "k": basis.k, "n": int(basis.eigenvectors.shape[0]),
            "fingerprint": _fingerprint(shape)}
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
             eigenvalues=basis.eigenvalues[k0:], eigenvectors=np.ascontiguousarray(basis.eigenvectors[:, k0:]))
    return atomic_write_bytes(path, buf.getvalue(), force=True)


def _load(path: Path, shape: "PreparedShape") -> Spectrum:
    """Read a basis written by :func:`_save` for ``shape``.

    Raises
    ------
    PreparedShapeError
        If the file is unreadable, of another format, or belongs to another shape, spectrum or
        basis size.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            lam, phi = z["eigenvalues"], z["eigenvectors"]
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
        raise PreparedShapeError(f"{path} is not a readable basis file: {exc}") from None
    base = shape.spectrum
    n, extra = int(base.eigenvectors.shape[0]), _wanted(shape) - base.k
    want = {"format": BASIS_FORMAT, "k0": base.k, "k": _wanted(shape), "n": n, "fingerprint": _fingerprint(shape)}
    got = {key: meta.get(key) for key in want}
    if got != want or phi.shape != (n, extra) or lam.shape != (extra,):
        raise PreparedShapeError(f"{path} holds another basis: expected {want}, got {got} and arrays "
                                 f"{lam.shape}, {phi.shape}")
    return Spectrum(np.concatenate([base.eigenvalues, lam]), np.concatenate([base.eigenvectors, phi], axis=1),
                    base.mass)
