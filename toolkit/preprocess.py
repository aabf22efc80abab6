"""Cleaning, largest component and simplification of meshes.

Every step returns a :class:`VertexMap` that links the output mesh's vertices with the
input's, so that correspondences found on a processed mesh can be reported on the user's mesh.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ._arrays import readonly, set_frozen
from .errors import InvalidMeshError
from .mesh import Mesh, edge_keys, merge_duplicate_vertices, unique_rows
from .meshfiles import _make_mesh, _o3d, _quiet_open3d
from .params import check_int

__all__ = [
    "SIMPLIFY_TOLERANCE",
    "VertexMap",
    "AREA_SMOOTHING",
    "clean_mesh",
    "largest_component",
    "simplify_mesh",
    "smoothed_area",
]

log = logging.getLogger(__name__)
# ---------------------------------------------------------------------------------------------
# vertex maps
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class VertexMap:
    """A processed mesh and the maps between its vertices and those of the input mesh.

    Parameters
    ----------
    mesh : Mesh
        The output mesh (``n_out`` vertices).
    to_input : (n_out,) array_like of int
        For each output vertex, an input vertex: the one it came from, or the nearest one for
        a new vertex.
    from_input : (n_in,) array_like of int
        For each input vertex, the output vertex it became, or the nearest output vertex if it
        was removed.
    report : dict of str to int
        What was removed, e.g. ``{"duplicate_vertices": 2, "degenerate_faces": 1}``.

    Raises
    ------
    InvalidMeshError
        If the maps have the wrong shape or point outside the meshes.
    """

    mesh: Mesh
    to_input: NDArray[np.int64]
    from_input: NDArray[np.int64]
    report: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        to_in = np.asarray(self.to_input)
        from_in = np.asarray(self.from_input)
        if to_in.ndim != 1 or to_in.shape[0] != self.mesh.n_vertices:
            raise InvalidMeshError(
                f"to_input must have shape ({self.mesh.n_vertices},) (one entry per output "
                f"vertex), got {to_in.shape}"
            )
        if from_in.ndim != 1 or from_in.shape[0] == 0:
            raise InvalidMeshError(f"from_input must have shape (n_in,) with n_in >= 1, got {from_in.shape}")
        for name, arr, n in (("to_input", to_in, from_in.shape[0]),
                             ("from_input", from_in, self.mesh.n_vertices)):
            if arr.dtype.kind not in "iu":
                raise InvalidMeshError(f"{name} must hold integers, got dtype {arr.dtype}")
            if arr.size and (arr.min() < 0 or arr.max() >= n):
                raise InvalidMeshError(
                    f"{name} must hold indices in [0, {n - 1}], got values in "
                    f"[{int(arr.min())}, {int(arr.max())}]"
                )
        set_frozen(self, "to_input", readonly(to_in, np.int64))
        set_frozen(self, "from_input", readonly(from_in, np.int64))
        set_frozen(self, "report", {str(k): int(v) for k, v in dict(self.report).items()})

    @property
    def n_input(self) -> int:
        """Number of vertices of the input mesh."""
        return int(self.from_input.shape[0])

    @classmethod
    def identity(cls, mesh: Mesh) -> "VertexMap":
        """The map of a step that changed nothing."""
        ids = np.arange(mesh.n_vertices, dtype=np.int64)
        return cls(mesh=mesh, to_input=ids, from_input=ids, report={})

    def compose(self, other: "VertexMap") -> "VertexMap":
        """Chain this map (input -> ``self.mesh``) with ``other`` (``self.mesh`` -> its mesh).

        Returns
        -------
        VertexMap
            The map from this map's input to ``other.mesh``; the reports are added up.

        Raises
        ------
        InvalidMeshError
            If ``other`` does not start from a mesh with ``self.mesh.n_vertices`` vertices.
        """
        if other.n_input != self.mesh.n_vertices:
            raise InvalidMeshError(
                f"cannot compose vertex maps: the second map starts from a mesh with "
                f"{other.n_input} vertices, the first ends on one with {self.mesh.n_vertices}"
            )
        report = dict(self.report)
        for k, v in other.report.items():
            report[k] = report.get(k, 0) + v
        return VertexMap(
            mesh=other.mesh,
            to_input=self.to_input[other.to_input],
            from_input=other.from_input[self.from_input],
            report=report,
        )


def _nearest(points: NDArray[np.float64], queries: NDArray[np.float64]) -> NDArray[np.int64]:
    """Index into ``points`` of the nearest point to each query; (q,) int64.

    Near-ties (within 1e-9 of the points' extent, as when decimation puts a vertex at an edge's
    midpoint) go to the smaller index, so the map does not depend on rounding noise (and so
    not on the units or the position of the mesh).
    """
    k = min(2, points.shape[0])
    dist, idx = cKDTree(points).query(queries, k=k)
    if k == 1:
        return np.asarray(idx, dtype=np.int64).reshape(-1)
    extent = float(np.ptp(points, axis=0).max()) if points.size else 1.0
    tie = (dist[:, 1] - dist[:, 0]) <= 1e-9 * max(extent, np.finfo(float).tiny)
    best = np.where(tie, np.minimum(idx[:, 0], idx[:, 1]), idx[:, 0])
    return np.asarray(best, dtype=np.int64)


def _submesh_map(mesh: Mesh, vertices: NDArray[np.float64], faces: NDArray[np.int64],
                 rep_of_input: NDArray[np.int64], report: dict[str, int]) -> VertexMap:
    """Keep the vertices that ``faces`` references, renumbered in input order.

    ``rep_of_input`` sends each input vertex to its representative input vertex (itself, or
    the vertex it was merged into); ``faces`` index input vertices (representatives only).
    """
    n = mesh.n_vertices
    used = np.zeros(n, dtype=bool)
    used[faces.ravel()] = True
    kept = np.flatnonzero(used).astype(np.int64)
    new_id = np.full(n, -1, dtype=np.int64)
    new_id[kept] = np.arange(kept.size)
    if kept.size == 0:
        raise InvalidMeshError("no face is left after cleaning: the mesh is entirely degenerate")
    out = _make_mesh(Path("<mesh>"), vertices[kept], new_id[faces])
    from_input = new_id[rep_of_input]
    lost = from_input < 0
    if lost.any():
        from_input[lost] = _nearest(out.vertices, mesh.vertices[lost])
    return VertexMap(mesh=out, to_input=kept, from_input=from_input, report=report)


def clean_mesh(mesh: Mesh) -> VertexMap:
    """Merge duplicated vertices and drop degenerate, duplicated faces and unreferenced vertices.

    Steps, in order: vertices with exactly equal coordinates are merged into the first of them;
    faces with a repeated vertex index or zero area (area <= 1e-14 times the squared bounding
    box diagonal) are dropped; faces over the same vertex set as an earlier face are dropped;
    vertices that no face references are dropped. The kept vertices keep their input order.

    Parameters
    ----------
    mesh : Mesh
        The input mesh (not modified).

    Returns
    -------
    VertexMap
        ``report`` counts ``duplicate_vertices``, ``degenerate_faces``, ``duplicate_faces`` and
        ``unreferenced_vertices``. A merged vertex maps to the kept one; a dropped vertex to
        the nearest kept vertex.

    Raises
    ------
    InvalidMeshError
        If no face is left.
    """
    v = mesh.vertices
    keep, group = merge_duplicate_vertices(v)
    rep = keep[group]  # representative input vertex of each input vertex
    faces = rep[mesh.faces]
    n_dup_v = mesh.n_vertices - keep.size

    repeated = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                | (faces[:, 2] == faces[:, 0]))
    p = v[faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    degenerate = repeated | (area <= 1e-14 * mesh.bbox_diagonal ** 2)
    faces = faces[~degenerate]

    first = unique_rows(np.sort(faces, axis=1))[0]
    unique_faces = np.zeros(faces.shape[0], dtype=bool)
    unique_faces[first] = True
    n_dup_f = int((~unique_faces).sum())
    faces = faces[unique_faces]

    referenced = np.zeros(mesh.n_vertices, dtype=bool)
    referenced[faces.ravel()] = True
    n_unref = int(keep.size - referenced[keep].sum())
    report = {
        "duplicate_vertices": int(n_dup_v),
        "degenerate_faces": int(degenerate.sum()),
        "duplicate_faces": n_dup_f,
        "unreferenced_vertices": n_unref,
    }
    result = _submesh_map(mesh, v, faces, rep, report)
    if any(report.values()):
        log.info("clean_mesh: %s", report)
    return result


def largest_component(mesh: Mesh) -> VertexMap:
    """Keep the connected component of largest area.

    Parameters
    ----------
    mesh : Mesh
        The input mesh (not modified).

    Returns
    -------
    VertexMap
        ``report`` counts ``dropped_components``, ``dropped_vertices`` and ``dropped_faces``;
        a dropped vertex maps to the nearest kept vertex.
    """
    labels = mesh.components
    if mesh.n_components == 1:
        return VertexMap.identity(mesh)
    face_keep = labels[mesh.faces[:, 0]] == 0
    faces = mesh.faces[face_keep]
    ids = np.arange(mesh.n_vertices, dtype=np.int64)
    report = {
        "dropped_components": mesh.n_components - 1,
        "dropped_vertices": int((labels != 0).sum()),
        "dropped_faces": int((~face_keep).sum()),
    }
    log.info("largest_component: %s", report)
    return _submesh_map(mesh, mesh.vertices, faces, ids, report)


SIMPLIFY_TOLERANCE = 0.10
"""Relative distance of :func:`simplify_mesh`'s vertex count from its target within which one
decimation pass is accepted. The face budget from Euler's formula lands within 0.1 % on closed
TOSCA shapes (cat0 27,894 -> 10,002 vertices at a 10,000 target); a second, corrected pass runs
only when the first misses by more than this (the old loop ran up to six passes to reach 2 %:
a quadric decimation of cat0 costs 0.55 s, a tenth of its preparation)."""


def _face_budget(mesh: Mesh, target: int) -> int:
    """Triangles that a mesh of ``target`` vertices with ``mesh``'s topology has (Euler).

    ``V - E + F = chi`` and ``2 E = 3 F + B`` (``B`` boundary edges) give
    ``F = 2 V - 2 chi - B``; ``chi`` is kept by decimation and the boundary, a curve, shrinks
    with the square root of the vertex ratio.
    """
    keys, real = edge_keys(mesh.faces, mesh.n_vertices)
    _, counts = np.unique(keys[real], return_counts=True)
    chi = mesh.n_vertices - counts.size + mesh.n_faces
    boundary = int(np.count_nonzero(counts == 1)) * np.sqrt(target / mesh.n_vertices)
    return max(int(round(2 * target - 2 * chi - boundary)), 4)


def simplify_mesh(mesh: Mesh, target_vertices: int) -> VertexMap:
    """Simplify ``mesh`` to about ``target_vertices`` vertices by quadric edge collapse.

    Uses Open3D's ``simplify_quadric_decimation`` (Garland & Heckbert) once, with the face
    budget that Euler's formula gives for the target on the mesh's own topology (Euler
    characteristic, boundary length); only if the vertex count then misses the target by more
    than :data:`SIMPLIFY_TOLERANCE` (10 %) is the budget corrected by the observed ratio and
    the decimation run a second time. Then :func:`clean_mesh` on the result. Deterministic:
    the same mesh gives the same output. Maps are by nearest neighbour: ``to_input`` sends each
    output vertex to the nearest input vertex, ``from_input`` each input vertex to the nearest
    output vertex.

    Parameters
    ----------
    mesh : Mesh
        The input mesh (not modified).
    target_vertices : int
        Wanted number of vertices, >= 4. A mesh already at or under it is returned unchanged
        with identity maps.

    Returns
    -------
    VertexMap
        ``report`` holds ``removed_vertices``.

    Raises
    ------
    ConfigError
        If ``target_vertices`` is not an int >= 4.
    """
    target = check_int("simplify_mesh", "target_vertices", target_vertices, low=4)
    if mesh.n_vertices <= target:
        return VertexMap.identity(mesh)
    o3d = _o3d()
    src = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.array(mesh.vertices)),
        o3d.utility.Vector3iVector(np.array(mesh.faces, dtype=np.int32)),
    )
    budget = _face_budget(mesh, target)
    for attempt in range(2):
        with _quiet_open3d():
            out = src.simplify_quadric_decimation(target_number_of_triangles=budget)
            out.remove_unreferenced_vertices()
        ov = np.asarray(out.vertices, dtype=np.float64)
        of = np.asarray(out.triangles, dtype=np.int64)
        log.debug("simplify_mesh pass %d: %d faces -> %d vertices (target %d)",
                  attempt, budget, ov.shape[0], target)
        if abs(ov.shape[0] - target) <= SIMPLIFY_TOLERANCE * target or ov.shape[0] == 0 or attempt:
            break
        budget = max(int(round(budget * target / ov.shape[0])), 4)
    simplified = _make_mesh(Path("<simplified>"), ov, of)
    cleaned = clean_mesh(simplified)
    out_mesh = cleaned.mesh
    result = VertexMap(
        mesh=out_mesh,
        to_input=_nearest(mesh.vertices, out_mesh.vertices),
        from_input=_nearest(out_mesh.vertices, mesh.vertices),
        report={"removed_vertices": mesh.n_vertices - out_mesh.n_vertices},
    )
    log.info("simplify_mesh: %d -> %d vertices (target %d)", mesh.n_vertices,
             out_mesh.n_vertices, target)
    return result


# ---------------------------------------------------------------------------------------------
# a noise-robust area
# ---------------------------------------------------------------------------------------------
AREA_SMOOTHING = 10
"""Taubin smoothing steps before :func:`smoothed_area` measures (``[preprocess]
area_smoothing``). Noise roughens a surface and so adds area: Gaussian noise of 0.2 mean edge
lengths along the normals (SHREC'10 strength 2) adds 6-12% to a TOSCA part's area. After 10
steps the area ratio of a noisy part to its whole is within 0.7% of the noise-free part's on the
parts it was chosen on (cat, horse, gorilla), within 0.9% on the held-out ones (wolf, centaur,
dog), and a noise-free part's within 0.35% of its raw ratio (docs/calibration.md, "Fourteenth
session")."""

TAUBIN_LAMBDA, TAUBIN_MU = 0.5, -0.53
"""Taubin's (1995) lambda|mu pair: a smoothing step and an inflating one, so that vertex-scale
roughness goes while a smooth surface keeps its size."""


def smoothed_area(mesh: Mesh, iterations: int = AREA_SMOOTHING) -> float:
    """Surface area of ``mesh`` after ``iterations`` Taubin smoothing steps with its boundary
    held fixed: an area that noise does not inflate.

    Each step moves every interior vertex by ``lambda`` and then ``mu`` times the offset of its
    neighbours' mean (uniform weights, :data:`TAUBIN_LAMBDA`, :data:`TAUBIN_MU`); boundary
    vertices stay, so that a part's rim does not creep inwards (Open3D's filter, which moves
    them, shrank noise-free TOSCA parts by up to 2.8% at 5 steps against 1.4% for whole shapes). The partial
    mode compares the areas of two shapes to know how much of the whole a part keeps
    (:func:`hiercorr.partial_scale.area_ratio`); a noisy part would otherwise seem larger than it is.

    Parameters
    ----------
    mesh : Mesh
        Not modified.
    iterations : int
        Smoothing steps, >= 0 (0: the mesh's own area).

    Returns
    -------
    float
        The area, in the mesh's units squared.

    Raises
    ------
    ConfigError
        If ``iterations`` is not an int >= 0.
    """
    steps = check_int("smoothed_area", "iterations", iterations, low=0)
    if steps == 0 or mesh.n_faces == 0:
        return float(mesh.area)
    adj = sp.csr_matrix(mesh.adjacency, dtype=np.float64, copy=True)
    adj.data[:] = 1.0
    degree = np.asarray(adj.sum(axis=1)).ravel()
    mean = sp.diags(1.0 / np.maximum(degree, 1.0)) @ adj  # the neighbours' mean
    moves = degree > 0
    moves[mesh.edges[mesh.edge_face_counts == 1].ravel()] = False  # the boundary stays
    free = moves.astype(np.float64)[:, None]
    v = np.array(mesh.vertices, dtype=np.float64)
    for _ in range(steps):
        for step in (TAUBIN_LAMBDA, TAUBIN_MU):
            v += step * free * (mean @ v - v)
    return float(Mesh(v, mesh.faces).area)
