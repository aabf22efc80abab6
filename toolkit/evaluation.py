"""The geodesic error of Eq. 14 and the SHREC'10 protocol (docs/paper-reading.md, "evaluation").

For correspondences ``(y_k, x_k)`` (``y_k`` on the transformed source, ``x_k`` on the null
target), with ground-truth image ``x'_k`` of ``y_k`` and its symmetric twin ``x''_k``::

    D(C) = (1/M) min( sum_k d_g(x_k, x'_k), sum_k d_g(x_k, x''_k) )

``d_g`` is measured on the full-resolution null mesh. Pairs whose ground truth is unknown
(``-1`` in the map) are left out of both sums and of ``M`` (the report gives both the number
of pairs and the number evaluated). In the symmetric sum a pair whose twin is unknown keeps its
direct error. D is reported in the mesh's units and divided by sqrt(area of the null mesh).
"""

from __future__ import annotations

import functools
import logging
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._arrays import readonly, set_frozen
from .errors import EvaluationError
from .mesh import Mesh
from .validation import check_vertex_indices

__all__ = ["EvaluationError", "ErrorReport", "geodesic_solver", "geodesic_errors", "evaluate", "evaluate_dense", "dense_sample",
           "DENSE_SAMPLE", "GeodesicMethod"]

log = logging.getLogger(__name__)

GeodesicMethod = str
"""The name of a geodesic-solver plugin (``"fast_marching"``, the paper's; ``"heat"``; ...)."""



def _as_indices(values: ArrayLike, name: str, upper: int, allow_unknown: bool = False) -> NDArray[np.int64]:
    return check_vertex_indices(values, upper, name, allow_unknown=allow_unknown, error=EvaluationError)


CHUNK = 64
"""Distance fields computed per call of the geodesic solver (memory: CHUNK x n floats)."""


def geodesic_solver(method: str) -> Any:
    """The geodesic-solver plugin ``method`` with its defaults (``fast_marching``, ``heat``, or
    any registered), built once per process and per ``$HIERCORR_DISABLE_PLUGINS`` value.

    Raises
    ------
    UnknownPluginError
        If no geodesic solver of that name is registered.
    """
    from .registry import DISABLE_ENV

    return _cached_geodesic_solver(method, os.environ.get(DISABLE_ENV, ""))


@functools.lru_cache(maxsize=16)
def _cached_geodesic_solver(method: str, disabled: str) -> Any:
    """:func:`geodesic_solver` behind a cache keyed by the disabled-plugins setting too (the
    plugins are frozen dataclasses, so one instance serves every caller)."""
    from .registry import make_registry

    return make_registry().create("geodesic_solver", method, {})


def _geodesic_solver(method: str) -> Any:
    """:func:`geodesic_solver`, its unknown names as :class:`EvaluationError`."""
    from .errors import UnknownPluginError

    try:
        return geodesic_solver(method)
    except UnknownPluginError as exc:
        raise EvaluationError(f"method must name a geodesic solver plugin: {exc}") from None


def _pinch_portals(mesh: Mesh, to_input: NDArray[np.int64], wanted: NDArray[np.int64],
                   solver: Any) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]] | None:
    """The copies of the vertices the repair split, as portals between the fans they joined.

    A vertex where two fans of faces meet (a pinch, common where a scan or a view was cut) is
    split by :func:`~hiercorr.repair.make_manifold`; the surface still passes through it, so a
    geodesic may too. Returns the copies ``(p,)`` (indices into the repaired ``mesh``), the
    ``(p, p)`` shortest portal-to-portal distances (copies of one input vertex at distance 0) and
    the ``(p, w)`` distances from each copy to the ``wanted`` vertices; None when nothing was
    split. One distance field per copy, only the needed columns kept.
    """
    counts = np.bincount(to_input)
    copies = np.flatnonzero(counts[to_input] > 1)
    if copies.size == 0:
        return None
    cols = np.concatenate([copies, wanted])
    kept = np.empty((copies.size, cols.size))
    for start in range(0, copies.size, CHUNK):
        fields = np.asarray(solver.distances(mesh, copies[start:start + CHUNK]), dtype=np.float64)
        kept[start:start + fields.shape[0]] = fields[:, cols]
    hop = np.minimum(kept[:, :copies.size], kept[:, :copies.size].T)
    hop[to_input[copies][:, None] == to_input[copies][None, :]] = 0.0
    for k in range(copies.size):  # Floyd-Warshall over the few portals
        np.minimum(hop, hop[:, k:k + 1] + hop[k:k + 1, :], out=hop)
    return copies, hop, kept[:, copies.size:]


def _distance_rows(mesh: Mesh, sources: NDArray[np.int64], targets: list[NDArray[np.int64]],
                   method: GeodesicMethod) -> list[NDArray[np.float64]]:
    """For each k, d_g(sources[k], targets[i][k]) for every target list, one solve per source.

    A non-manifold mesh is measured on its repaired copy; paths through the vertices the repair
    split are kept (:func:`_pinch_portals`), so a piece hanging on a pinch stays reachable.
    """
    out = [np.full(sources.size, np.nan) for _ in targets]
    if sources.size == 0:
        return out
    from .repair import make_manifold

    solver = _geodesic_solver(method)
    fixed = make_manifold(mesh)  # geometry-central refuses non-manifold meshes
    portals = None
    if any(fixed.report.values()):
        log.info("evaluating on a repaired copy of the null shape: %s", fixed.report)
        remap = fixed.from_input
        mesh, sources = fixed.mesh, remap[sources]
        targets = [np.where(t >= 0, remap[np.maximum(t, 0)], -1) for t in targets]
        wanted, t_col = np.unique(np.concatenate([np.maximum(t, 0) for t in targets]), return_inverse=True)
        portals = _pinch_portals(mesh, fixed.to_input, wanted, solver)
        t_cols = np.split(t_col, len(targets))
    uniq, inverse = np.unique(sources, return_inverse=True)
    for start in range(0, uniq.size, CHUNK):  # (chunk, n) fields at a time, not (M, n)
        chunk = uniq[start:start + CHUNK]
        fields = np.asarray(solver.distances(mesh, chunk), dtype=np.float64)
        for c_idx, src in enumerate(chunk):
            rows = np.flatnonzero(inverse == start + c_idx)
            if portals is not None:  # the shortest way to each portal, through the others
                copies, hop, to_wanted = portals
                reach = (fields[c_idx, copies][:, None] + hop).min(axis=0)
            for i, (o, tg) in enumerate(zip(out, targets)):
                t = tg[rows]
                ok = t >= 0
                d = fields[c_idx, t[ok]]
                if portals is not None:
                    d = np.minimum(d, (reach[:, None] + to_wanted[:, t_cols[i][rows[ok]]]).min(axis=0))
                o[rows[ok]] = d
    for o, tg in zip(out, targets):
        o[(tg == sources)] = 0.0  # exact zero where the answer is the vertex itself
    return out


def geodesic_errors(mesh: Mesh, sources: ArrayLike, targets: ArrayLike, *,
                    method: GeodesicMethod = "fast_marching") -> NDArray[np.float64]:
    """Geodesic distance on ``mesh`` between ``sources[k]`` and ``targets[k]``.

    One solver object is built for the mesh and one distance field computed per distinct
    source vertex (potpourri3d's fast marching, as the paper, or the heat method).

    Parameters
    ----------
    mesh : Mesh
        The full-resolution null shape.
    sources : (M,) array_like of int
        Vertex indices.
    targets : (M,) array_like of int
        Vertex indices; ``-1`` gives NaN.
    method : {"fast_marching", "heat"}
        The geodesic solver.

    Returns
    -------
    (M,) float64
        Distances in the mesh's units (inf where the two lie on different components).

    Raises
    ------
    EvaluationError
        If the arrays differ in length or hold indices outside the mesh.
    """
    s = _as_indices(sources, "sources", mesh.n_vertices)
    t = _as_indices(targets, "targets", mesh.n_vertices, allow_unknown=True)
    if s.shape != t.shape:
        raise EvaluationError(f"sources and targets must have one length, got {s.size} and {t.size}")
    return _distance_rows(mesh, s, [t], method)[0]


@dataclass(frozen=True, eq=False)
class ErrorReport:
    """The Eq. 14 error of one correspondence set.

    Attributes
    ----------
    mean_error : float
        D(C) in the null mesh's units (NaN when no pair could be evaluated).
    mean_error_normalized : float
        D(C) / sqrt(area of the null mesh).
    n_pairs : int
        M, the number of correspondences given.
    n_evaluated : int
        Pairs whose ground truth is known (the ones averaged).
    flipped : bool
        True when the symmetric sum was the smaller and was taken.
    errors : (M,) float64
        Per-pair error of the sum taken, in mesh units; NaN where the ground truth is unknown.
    sqrt_area : float
        sqrt(area) of the null mesh.
    """

    mean_error: float
    mean_error_normalized: float
    n_pairs: int
    n_evaluated: int
    flipped: bool
    errors: NDArray[np.float64]
    sqrt_area: float

    def __post_init__(self) -> None:
        set_frozen(self, "errors", readonly(self.errors, np.float64))

    @property
    def errors_normalized(self) -> NDArray[np.float64]:
        """(M,) float64: :attr:`errors` / :attr:`sqrt_area`."""
        return readonly(self.errors / self.sqrt_area)

    def curve(self, thresholds: ArrayLike) -> NDArray[np.float64]:
        """Share of the evaluated pairs whose normalised error is at most each threshold.

        Parameters
        ----------
        thresholds : (t,) array_like of float
            Normalised geodesic errors (fractions of sqrt(area)).

        Returns
        -------
        (t,) float64
            Values in [0, 1], non-decreasing in the threshold; NaN if nothing was evaluated.
        """
        th = np.asarray(thresholds, dtype=np.float64).reshape(-1)
        e = self.errors_normalized
        e = e[~np.isnan(e)]
        if e.size == 0:
            return np.full(th.shape, np.nan)
        return (e[None, :] <= th[:, None]).mean(axis=1)

    def to_dict(self) -> dict[str, Any]:
        """The figures as plain data (JSON-ready), as the result files store them."""
        from .resultio import report_dict

        return report_dict(self)

    def describe(self) -> str:
        """One line: the error in mesh units and normalised, with M."""
        from .resultio import describe_report

        return describe_report(self)

    def __repr__(self) -> str:
        return (f"ErrorReport(mean={self.mean_error:.4g}, normalized={self.mean_error_normalized:.4g}, "
                f"M={self.n_pairs}, evaluated={self.n_evaluated}, flipped={self.flipped})")


def evaluate(target_mesh: Mesh, source_vertices: ArrayLike, target_vertices: ArrayLike,
             ground_truth: ArrayLike, *, symmetric_ground_truth: ArrayLike | None = None,
             target_symmetry: ArrayLike | None = None,
             method: GeodesicMethod = "fast_marching") -> ErrorReport:
    """Score correspondences by Eq. 14.

    Parameters
    ----------
    target_mesh : Mesh
        The null shape (x), full resolution.
    source_vertices : (M,) array_like of int
        y_k, vertices of the transformed source shape.
    target_vertices : (M,) array_like of int
        x_k, vertices of ``target_mesh``.
    ground_truth : (n_source,) array_like of int
        x' = ground_truth[y]: the true image of each source vertex, -1 where unknown.
    symmetric_ground_truth : (n_source,) array_like of int, optional
        x'' per source vertex (-1 unknown). Takes precedence over ``target_symmetry``.
    target_symmetry : (n_target,) array_like of int, optional
        The target's left/right map; x'' = target_symmetry[x'].
    method : {"fast_marching", "heat"}
        Geodesic solver for d_g.

    Returns
    -------
    ErrorReport

    Raises
    ------
    EvaluationError
        If lengths disagree or an index lies outside its mesh or map.
    """
    n_t = target_mesh.n_vertices
    gt = _as_indices(ground_truth, "ground_truth", n_t, allow_unknown=True)
    y = _as_indices(source_vertices, "source_vertices", gt.size)
    x = _as_indices(target_vertices, "target_vertices", n_t)
    if y.shape != x.shape:
        raise EvaluationError(
            f"source_vertices and target_vertices must have one length, got {y.size} and {x.size}"
        )
    x1 = gt[y]
    x2: NDArray[np.int64] | None = None
    if symmetric_ground_truth is not None:
        sym_gt = _as_indices(symmetric_ground_truth, "symmetric_ground_truth", n_t, allow_unknown=True)
        if sym_gt.size != gt.size:
            raise EvaluationError(
                f"symmetric_ground_truth must have one entry per source vertex ({gt.size}), got {sym_gt.size}"
            )
        x2 = sym_gt[y]
    elif target_symmetry is not None:
        sym = _as_indices(target_symmetry, "target_symmetry", n_t, allow_unknown=True)
        if sym.size != n_t:
            raise EvaluationError(
                f"target_symmetry must have one entry per target vertex ({n_t}), got {sym.size}"
            )
        x2 = np.where(x1 >= 0, sym[np.maximum(x1, 0)], -1)
    known = x1 >= 0
    if x2 is not None:
        x2 = np.where(known, x2, -1)
        direct, flipped_e = _distance_rows(target_mesh, x, [x1, x2], method)
        flipped_e = np.where(np.isnan(flipped_e), direct, flipped_e)
    else:
        (direct,) = _distance_rows(target_mesh, x, [x1], method)
        flipped_e = direct
    n_eval = int(known.sum())
    sum_direct = float(direct[known].sum())
    sum_flip = float(flipped_e[known].sum())
    flipped = x2 is not None and sum_flip < sum_direct
    errors = flipped_e if flipped else direct
    sqrt_area = math.sqrt(target_mesh.area)
    mean = (min(sum_direct, sum_flip) / n_eval) if n_eval else float("nan")
    log.debug("evaluated %d of %d pairs, mean %.4g (flipped %s)", n_eval, y.size, mean, flipped)
    return ErrorReport(mean_error=mean, mean_error_normalized=mean / sqrt_area, n_pairs=int(y.size),
                       n_evaluated=n_eval, flipped=bool(flipped), errors=errors, sqrt_area=sqrt_area)


DENSE_SAMPLE = 500
"""Source vertices a dense map is scored on by default (a seeded uniform sample, seed
:data:`DENSE_SEED`): one geodesic solve per sampled vertex, so that scoring a 28k-vertex pair
takes seconds rather than minutes; 0 scores every source vertex."""

DENSE_SEED = 0


def dense_sample(n_source: int, size: int = DENSE_SAMPLE, seed: int = DENSE_SEED) -> NDArray[np.int64]:
    """The fixed seeded sample of source vertices a dense map is scored on (sorted).

    Parameters
    ----------
    n_source : int
        Vertices of the source mesh.
    size : int
        Sample size; 0 or >= ``n_source`` gives every vertex.
    seed : int

    Returns
    -------
    (s,) int64
    """
    if size <= 0 or size >= n_source:
        return np.arange(n_source, dtype=np.int64)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n_source, size=size, replace=False)).astype(np.int64)


def evaluate_dense(target_mesh: Mesh, dense: ArrayLike, ground_truth: ArrayLike, *,
                   symmetric_ground_truth: ArrayLike | None = None,
                   target_symmetry: ArrayLike | None = None, sample: int = DENSE_SAMPLE,
                   seed: int = DENSE_SEED, method: GeodesicMethod = "heat") -> ErrorReport:
    """Score a dense map by Eq. 14 (with the symmetric flip) on a seeded sample of source vertices.

    Parameters
    ----------
    target_mesh : Mesh
        The null shape, full resolution.
    dense : (n_source,) array_like of int
        The target vertex of every source vertex.
    ground_truth : (n_source,) array_like of int
        The true image of each source vertex, -1 where unknown.
    symmetric_ground_truth, target_symmetry : optional
        As for :func:`evaluate`.
    sample : int
        Source vertices scored (:func:`dense_sample`; 0 = all).
    seed : int
        The sample's seed.
    method : {"heat", "fast_marching"}
        Geodesic solver (heat by default: one prefactored solve per sampled vertex).

    Returns
    -------
    ErrorReport
        Over the sampled vertices (``n_pairs`` = sample size).

    Raises
    ------
    EvaluationError
        If ``dense`` and ``ground_truth`` differ in length or hold bad indices.
    """
    gt = np.asarray(ground_truth)
    d = _as_indices(dense, "dense", target_mesh.n_vertices)
    if d.size != gt.size:
        raise EvaluationError(
            f"the dense map must have one entry per source vertex ({gt.size} in the ground truth), got {d.size}"
        )
    y = dense_sample(d.size, sample, seed)
    return evaluate(target_mesh, y, d[y], gt, symmetric_ground_truth=symmetric_ground_truth,
                    target_symmetry=target_symmetry, method=method)
