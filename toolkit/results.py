"""Frozen results that flow between the stages of the pipeline.

Each holds read-only arrays; shapes are given in the attribute docs. ``k`` is a number of
keypoints, ``n`` a number of vertices, ``M`` a number of correspondences.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._arrays import readonly, set_frozen
from .errors import InvalidInputError

__all__ = ["Keypoints", "Spectrum", "Descriptors", "Correspondences", "KeypointMatches", "MatchResult"]


@dataclass(frozen=True, eq=False)
class Keypoints:
    """Keypoints on a mesh.

    Attributes
    ----------
    indices : (k,) int64
        Vertex indices, distinct.
    responses : (k,) float64
        Detector response of each keypoint (higher is stronger); NaN where a detector has none.
    """

    indices: NDArray[np.int64]
    responses: NDArray[np.float64]

    def __post_init__(self) -> None:
        idx = np.asarray(self.indices)
        if idx.ndim != 1 or (idx.size and idx.dtype.kind not in "iu"):
            raise InvalidInputError(f"keypoint indices must be a 1-d integer array, got {idx.dtype} {idx.shape}")
        resp = np.asarray(self.responses, dtype=np.float64)
        if resp.shape != idx.shape:
            raise InvalidInputError(f"responses must have shape {idx.shape}, got {resp.shape}")
        if np.unique(idx).size != idx.size:
            raise InvalidInputError("keypoint indices must be distinct")
        set_frozen(self, "indices", readonly(idx, np.int64))
        set_frozen(self, "responses", readonly(resp))

    def __len__(self) -> int:
        return int(self.indices.size)

    def subset(self, keep: NDArray[Any]) -> "Keypoints":
        """Return the keypoints selected by an index or boolean array ``keep``."""
        return Keypoints(self.indices[keep], self.responses[keep])


@dataclass(frozen=True, eq=False)
class Spectrum:
    """Laplace-Beltrami eigenpairs of a mesh, ``L phi = lambda M phi``.

    Attributes
    ----------
    eigenvalues : (k,) float64
        Ascending; the first is (numerically) zero on a connected closed mesh.
    eigenvectors : (n, k) float64
        M-orthonormal: ``phi.T @ diag(mass) @ phi = I``.
    mass : (n,) float64
        Lumped mass (vertex areas) used for the generalised problem.
    """

    eigenvalues: NDArray[np.float64]
    eigenvectors: NDArray[np.float64]
    mass: NDArray[np.float64]

    def __post_init__(self) -> None:
        lam = np.asarray(self.eigenvalues, dtype=np.float64)
        phi = np.asarray(self.eigenvectors, dtype=np.float64)
        mass = np.asarray(self.mass, dtype=np.float64)
        if lam.ndim != 1 or phi.ndim != 2 or phi.shape[1] != lam.size or mass.shape != (phi.shape[0],):
            raise InvalidInputError(
                "spectrum arrays must be eigenvalues (k,), eigenvectors (n, k), mass (n,); got "
                f"{lam.shape}, {phi.shape}, {mass.shape}"
            )
        set_frozen(self, "eigenvalues", readonly(lam))
        set_frozen(self, "eigenvectors", readonly(phi))
        set_frozen(self, "mass", readonly(mass))

    @property
    def k(self) -> int:
        """Number of eigenpairs."""
        return int(self.eigenvalues.size)

    def truncated(self, k: int) -> "Spectrum":
        """The first ``min(k, self.k)`` eigenpairs (``self`` when that is all of them)."""
        if k >= self.k:
            return self
        return Spectrum(self.eigenvalues[:k], self.eigenvectors[:, :k], self.mass)


@dataclass(frozen=True, eq=False)
class Descriptors:
    """Per-point descriptors.

    Attributes
    ----------
    values : (k, d) float64
        One descriptor row per point.
    name : str
        Registry name of the descriptor plugin that made them.
    scales : (d,) float64
        The time (HKS) or log-energy (WKS) of each column.
    """

    values: NDArray[np.float64]
    name: str
    scales: NDArray[np.float64]

    def __post_init__(self) -> None:
        v = np.asarray(self.values, dtype=np.float64)
        s = np.asarray(self.scales, dtype=np.float64)
        if v.ndim != 2 or s.shape != (v.shape[1],):
            raise InvalidInputError(f"descriptors must be values (k, d) and scales (d,), got {v.shape}, {s.shape}")
        set_frozen(self, "values", readonly(v))
        set_frozen(self, "scales", readonly(s))


@dataclass(frozen=True, eq=False)
class Correspondences:
    """Point correspondences from a source shape (transformed, y) to a target shape (null, x).

    Attributes
    ----------
    source : (M,) int64
        Vertex indices on the source mesh.
    target : (M,) int64
        Vertex indices on the target mesh.
    level : (M,) int64
        Depth in the decomposition tree of the leaf match that produced each pair (0 = root).
    cost : (M,) float64
        The linear (descriptor) cost of each pair in the IQP that chose it.
    """

    source: NDArray[np.int64]
    target: NDArray[np.int64]
    level: NDArray[np.int64]
    cost: NDArray[np.float64]

    def __post_init__(self) -> None:
        arrays = [np.asarray(getattr(self, n)) for n in ("source", "target", "level", "cost")]
        shapes = {a.shape for a in arrays}
        if len(shapes) != 1 or arrays[0].ndim != 1:
            raise InvalidInputError(f"correspondence arrays must be 1-d of one length, got {sorted(shapes)}")
        for name, arr, dt in zip(("source", "target", "level", "cost"), arrays,
                                 (np.int64, np.int64, np.int64, np.float64)):
            set_frozen(self, name, readonly(arr, dt))

    def __len__(self) -> int:
        return int(self.source.size)

    @classmethod
    def empty(cls) -> "Correspondences":
        """No correspondences."""
        z = np.zeros(0)
        return cls(z.astype(np.int64), z.astype(np.int64), z.astype(np.int64), z)

    def as_array(self) -> NDArray[np.float64]:
        """(M, 4) float64: columns source, target, level, cost."""
        return np.column_stack([self.source, self.target, self.level, self.cost]).astype(np.float64)


@dataclass(frozen=True, eq=False)
class MatchResult:
    """Everything one call of :meth:`Pipeline.match` found and how it was found.

    Attributes
    ----------
    correspondences : Correspondences
        On the user's original meshes (source = first shape given, target = second).
    keypoint_pairs : (M, 2) int64
        The same pairs as indices into each prepared shape's keypoints.
    timings : Mapping[str, float]
        Seconds per stage (``prepare_source``, ``prepare_target``, ``matching``, ...).
    warnings : tuple of str
        Recoverable problems met on the way.
    config : Mapping[str, Any]
        The resolved configuration (every stage, every parameter).
    plugin_versions : Mapping[str, str]
        ``"kind:name" -> "distribution version"`` of every plugin that took part.
    unmatched : (u,) int64
        Source keypoints (vertex ids of the original source mesh) left without a pair.
    unmatched_reasons : tuple of str
        Why, one per entry of ``unmatched`` (:data:`hiercorr.partial.UNMATCHED_REASONS`).
    dense : (n_source_original,) int64 or None
        The dense map of the refiner: the target vertex (original mesh) of every vertex of the
        source's original mesh; None when the refiner is ``none``. When it is set,
        ``correspondences.target`` is re-read from it (each source keypoint's image).
    seed : Correspondences or None
        The matcher's pairs before they were re-read from the dense map (None without one).
    partial : bool
        The partial mode ran on this pair (``[partial] enabled = true``, or ``"auto"`` and the
        pair showed a part or glued contacts: :mod:`hiercorr.partial_detect`).
    swapped : bool
        The target looked like a part of the source, so the part was matched to the whole and
        the answer turned back (``[partial] swap``, :mod:`hiercorr.swap`).
    dense_outside : (n_source_original,) bool or None
        With ``swapped`` and a dense map: the source vertices outside the part's image (no
        counterpart; ``dense`` sends them to the nearest part vertex). None otherwise.
    """

    correspondences: Correspondences
    keypoint_pairs: NDArray[np.int64]
    timings: Mapping[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    config: Mapping[str, Any] = field(default_factory=dict)
    plugin_versions: Mapping[str, str] = field(default_factory=dict)
    unmatched: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    unmatched_reasons: tuple[str, ...] = ()
    dense: NDArray[np.int64] | None = None
    seed: Correspondences | None = None
    partial: bool = False
    swapped: bool = False
    dense_outside: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        kp = np.asarray(self.keypoint_pairs, dtype=np.int64).reshape(-1, 2)
        set_frozen(self, "keypoint_pairs", readonly(kp))
        set_frozen(self, "unmatched", readonly(np.asarray(self.unmatched, dtype=np.int64).reshape(-1)))
        set_frozen(self, "unmatched_reasons", tuple(self.unmatched_reasons))
        if len(self.unmatched_reasons) != self.unmatched.size:
            raise InvalidInputError(
                f"unmatched_reasons must give one reason per unmatched keypoint ({self.unmatched.size}), "
                f"got {len(self.unmatched_reasons)}"
            )
        if self.dense is not None:
            d = np.asarray(self.dense)
            if d.ndim != 1 or (d.size and d.dtype.kind not in "iu") or (d.size and d.min() < 0):
                raise InvalidInputError(f"dense must be a 1-d array of vertex indices >= 0, got {d.dtype} {d.shape}")
            set_frozen(self, "dense", readonly(d, np.int64))
        if self.dense_outside is not None:
            out = np.asarray(self.dense_outside, dtype=bool)
            if self.dense is None or out.shape != (self.dense.size,):
                raise InvalidInputError(f"dense_outside must be one flag per entry of dense, got {out.shape}")
            set_frozen(self, "dense_outside", readonly(out))
        set_frozen(self, "timings", dict(self.timings))
        set_frozen(self, "warnings", tuple(self.warnings))
        set_frozen(self, "plugin_versions", dict(self.plugin_versions))

    def __len__(self) -> int:
        return len(self.correspondences)

    def save(self, path: Any, *, force: bool = False, report: Any = None, dense_report: Any = None) -> Any:
        """Write the result as CSV (the correspondences) or JSON (everything: pairs, timings,
        config, plugin versions, unmatched keypoints, the dense map, and the Eq. 14 figures of
        ``report`` / ``dense_report`` when given); see :func:`hiercorr.resultio.save_result`.

        Returns
        -------
        Path
            The file written.
        """
        from .resultio import save_result

        return save_result(self, path, force=force, report=report, dense_report=dense_report)

    def plot(self, source: Any, target: Any, path: Any, *, errors: Any = None, html: Any = None,
             force: bool = False, **kwargs: Any) -> Any:
        """Draw the result on the two original meshes: a dense map as a colour transferred
        from target to source (:func:`hiercorr.viz.plotting.render_dense`), else (or when
        ``errors`` are given) the correspondences (:func:`hiercorr.viz.plotting.render_match`).

        Parameters
        ----------
        source, target : Mesh or PreparedShape
            The shapes that were matched (a prepared shape draws its original mesh).
        path : path-like
            The PNG to write.
        errors : (M,) float64, optional
            Per-pair geodesic errors (``evaluate(...).errors``): colours the pairs by error.
        html : path-like, optional
            Also write the interactive HTML view there.
        force : bool
            Overwrite existing files.

        Returns
        -------
        Path
            The PNG written.
        """
        from hiercorr.viz.plotting import render_match

        a = getattr(source, "original", source)
        b = getattr(target, "original", target)
        c = self.correspondences
        if self.dense is not None and errors is None and not kwargs:
            from hiercorr.viz.plotting import render_dense

            out = render_dense(a, b, self.dense, path, force=force)
            if html is not None:
                from hiercorr.viz.htmlview import dense_html

                dense_html(a, b, self.dense, html, force=force)
            return out
        out = render_match(a, b, c.source, c.target, path, errors=errors, force=force, **kwargs)
        if html is not None:
            from hiercorr.viz.htmlview import match_html

            match_html(a, b, c.source, c.target, html, errors=errors, force=force)
        return out


@dataclass(frozen=True, eq=False)
class KeypointMatches:
    """A matcher's answer: pairs of keypoints, as indices into each shape's keypoints.

    Attributes
    ----------
    pairs : Correspondences
        ``source``/``target`` index the source and target :class:`Keypoints`; ``level`` is the
        tree depth of the leaf match; ``cost`` the pair's linear cost.
    warnings : tuple of str
        E.g. a solver that stopped at its time limit.
    n_solves : int
        How many IQPs were solved.
    solver_seconds : float
        Time spent inside the IQP solver.
    """

    pairs: Correspondences
    warnings: tuple[str, ...] = ()
    n_solves: int = 0
    solver_seconds: float = 0.0
