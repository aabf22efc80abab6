"""The geometric operations behind :mod:`hiercorr.bench.perturb`, as pure functions on arrays.

Each function takes arrays (or a :class:`~hiercorr.mesh.Mesh`, which only holds read-only
arrays) and returns new arrays; nothing is modified in place. Distances "along the surface"
are graph (Dijkstra) distances over the mesh edges, which over-estimate geodesics by a few
per cent on a regular triangulation; that is enough to place holes and to tell parts that are
far apart along the surface.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse.csgraph as csgraph
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from hiercorr.errors import InvalidMeshError
from hiercorr.mesh import Mesh

__all__ = [
    "graph_distances",
    "displace_along_normals",
    "scale_about",
    "local_scale_weights",
    "apply_local_scale",
    "remove_vertices",
    "find_glue_pairs",
    "bridge_faces",
    "degenerate_faces",
    "area_quantile",
    "visible_vertices",
]

log = logging.getLogger(__name__)


def graph_distances(mesh: Mesh, sources: NDArray[np.int64], limit: float = np.inf) -> NDArray[np.float64]:
    """Distance along the mesh edges from the nearest of ``sources`` to every vertex.

    Parameters
    ----------
    mesh : Mesh
    sources : (k,) int64
        Source vertex indices (k >= 1).
    limit : float
        Stop the search at this distance; farther vertices get ``inf``.

    Returns
    -------
    (n,) float64
    """
    d = csgraph.dijkstra(mesh.adjacency, directed=False, indices=np.asarray(sources, dtype=np.int64),
                         limit=limit, min_only=True)
    return np.asarray(d, dtype=np.float64)


def displace_along_normals(vertices: NDArray[np.float64], normals: NDArray[np.float64],
                           amounts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Move each vertex along its unit normal by a signed amount.

    Parameters
    ----------
    vertices : (n, 3) float64
    normals : (n, 3) float64
        Unit vertex normals.
    amounts : (n,) float64
        Signed displacement of each vertex.

    Returns
    -------
    (n, 3) float64
        ``vertices + amounts[:, None] * normals``.
    """
    return vertices + amounts[:, None] * normals


def scale_about(vertices: NDArray[np.float64], centre: NDArray[np.float64], factor: float) -> NDArray[np.float64]:
    """Scale ``(n, 3)`` points uniformly by ``factor`` about ``centre`` (3,)."""
    return centre + factor * (vertices - centre)


def local_scale_weights(distances: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """Smooth, compactly supported weights ``(1 - (d / r)^2)^3`` for ``d < r``, else 0.

    The kernel is 1 at the centre and has zero first and second derivatives at ``d = r``, so
    the blended scaling has no crease at the border of the region.

    Parameters
    ----------
    distances : (n,) float64
        Distance of each vertex from the region's seed (``inf`` allowed).
    radius : float
        Radius of the region (> 0).

    Returns
    -------
    (n,) float64 in [0, 1]
    """
    u = np.clip(np.where(np.isfinite(distances), distances, radius) / radius, 0.0, 1.0)
    return (1.0 - u * u) ** 3


def apply_local_scale(vertices: NDArray[np.float64], weights: NDArray[np.float64],
                      centre: NDArray[np.float64], factor: float) -> NDArray[np.float64]:
    """Blend a scaling by ``factor`` about ``centre`` with the identity, per vertex.

    ``x' = c + (1 + (factor - 1) w) (x - c)``. For a radial weight profile the map stays
    one-to-one while ``|factor - 1| < 1.53`` (the kernel of :func:`local_scale_weights`).

    Parameters
    ----------
    vertices : (n, 3) float64
    weights : (n,) float64 in [0, 1]
    centre : (3,) float64
    factor : float

    Returns
    -------
    (n, 3) float64
    """
    # written as a displacement so that vertices with w = 0 stay bit-for-bit where they were
    return vertices + ((factor - 1.0) * weights)[:, None] * (vertices - centre)


def degenerate_faces(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.bool_]:
    """(m,) bool: faces with a repeated vertex or an area <= 1e-14 times the squared bbox diagonal."""
    f = faces
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    p = vertices[f]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    diag = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    return repeated | (area <= 1e-14 * diag * diag)


def remove_vertices(mesh: Mesh, removed: NDArray[np.bool_]) -> tuple[Mesh, NDArray[np.int64]]:
    """Delete vertices with their incident faces, then keep the largest component.

    Parameters
    ----------
    mesh : Mesh
    removed : (n,) bool
        Vertices to delete.

    Returns
    -------
    mesh : Mesh
        The remaining mesh; vertices keep their relative order.
    kept : (n_new,) int64
        The input vertex of each output vertex (increasing).

    Raises
    ------
    InvalidMeshError
        If no face survives.
    """
    f = mesh.faces
    face_keep = ~removed[f].any(axis=1)
    if not face_keep.any():
        raise InvalidMeshError(f"removing {int(removed.sum())} of {mesh.n_vertices} vertices leaves no face")
    faces = f[face_keep]
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[faces.ravel()] = True
    kept = np.flatnonzero(used)
    new_id = np.full(mesh.n_vertices, -1, dtype=np.int64)
    new_id[kept] = np.arange(kept.size)
    sub = Mesh(mesh.vertices[kept], new_id[faces])
    if sub.n_components > 1:
        keep_v = sub.components == 0
        fk = keep_v[sub.faces[:, 0]]
        kept2 = np.flatnonzero(keep_v)
        id2 = np.full(sub.n_vertices, -1, dtype=np.int64)
        id2[kept2] = np.arange(kept2.size)
        log.debug("remove_vertices: dropped %d small components (%d vertices)",
                  sub.n_components - 1, int((~keep_v).sum()))
        sub = Mesh(sub.vertices[kept2], id2[sub.faces[fk]])
        kept = kept[kept2]
    return sub, kept.astype(np.int64)


def find_glue_pairs(mesh: Mesh, *, max_distance: float, ratio: float, min_surface: float,
                    spacing: float, max_pairs: int, min_facing: float = 0.3, max_faces: int = 8000,
                    rng: np.random.Generator | None = None) -> tuple[NDArray[np.int64], NDArray[np.float64],
                                                                      NDArray[np.float64]]:
    """Pairs of faces close in space but far along the surface, facing each other.

    A pair (a, b) of faces qualifies when their centroids are at most ``max_distance`` apart,
    each lies in front of the other (``u . n_a > min_facing`` and ``-u . n_b > min_facing``
    for the unit vector ``u`` from a to b, so a bridge between them runs outside the shape),
    and the graph distance between their first vertices is at least
    ``max(ratio * euclidean, min_surface)``. Qualifying pairs are taken greedily by increasing
    Euclidean distance, in two passes: the first skips a pair if either face lies closer than
    ``spacing`` to a face already taken (so that separate contacts are used first), the
    second fills up without that rule. Faces of different pairs never share a vertex. The
    order does not depend on ``max_pairs``, so the first ``k`` pairs of a longer list are the
    ``k`` pairs asked for with ``max_pairs=k`` (strengths are nested).

    Parameters
    ----------
    mesh : Mesh
    max_distance : float
        Largest Euclidean distance between the two centroids.
    ratio : float
        Least ratio of surface to Euclidean distance.
    min_surface : float
        Least surface distance.
    spacing : float
        Least distance between the faces of different pairs in the first pass.
    max_pairs : int
        Stop after this many pairs.
    min_facing : float
        Least cosine between a face's normal and the direction to its partner.
    max_faces : int
        On meshes with more faces, candidates are drawn from a random subset of this size.
    rng : numpy Generator, optional
        Draws that subset (needed only when the mesh has more than ``max_faces`` faces).

    Returns
    -------
    pairs : (p, 2) int64
        Face indices, p <= max_pairs (p may be 0).
    euclidean : (p,) float64
        Centroid distances.
    surface : (p,) float64
        Graph distances (``inf`` where beyond the search limit).
    """
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    normals = mesh.face_normals
    cand = np.arange(mesh.n_faces)
    if mesh.n_faces > max_faces:
        gen = rng if rng is not None else np.random.Generator(np.random.PCG64(0))
        cand = np.sort(gen.choice(mesh.n_faces, size=max_faces, replace=False))
    pairs = cKDTree(centroids[cand]).query_pairs(max_distance, output_type="ndarray")
    empty = (np.zeros((0, 2), dtype=np.int64), np.zeros(0), np.zeros(0))
    if pairs.size == 0:
        return empty
    a, b = cand[pairs[:, 0]], cand[pairs[:, 1]]
    d = centroids[b] - centroids[a]
    dn = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), np.finfo(float).tiny)
    facing = ((np.einsum("ij,ij->i", normals[a], dn) > min_facing)
              & (np.einsum("ij,ij->i", normals[b], -dn) > min_facing))
    a, b = a[facing], b[facing]
    eu = np.linalg.norm(centroids[b] - centroids[a], axis=1)
    order = np.lexsort((b, a, eu))  # by distance, ties by face ids: deterministic
    a, b, eu = a[order], b[order], eu[order]
    need = np.maximum(ratio * eu, min_surface)
    limit = float(need.max()) if need.size else 0.0
    va, vb = mesh.faces[a, 0], mesh.faces[b, 0]
    # Two rounds: a short search rejects the many pairs across creases cheaply (their surface
    # distance is below min_surface <= need), a full one settles the few that are left.
    surf = np.full(a.size, np.inf)
    alive = np.ones(a.size, dtype=bool)
    for lim in (0.4 * min_surface, limit):
        idx = np.flatnonzero(alive)
        surf[idx] = _pair_distances(mesh, va[idx], vb[idx], lim)
        alive[idx] = ~np.isfinite(surf[idx])
    ok = np.flatnonzero(surf >= need)
    fa, fb = mesh.faces[a[ok]], mesh.faces[b[ok]]  # (q, 3) each
    pa, pb = centroids[a[ok]], centroids[b[ok]]
    taken: list[int] = []
    used = np.zeros(mesh.n_vertices, dtype=bool)
    far = np.ones(ok.size, dtype=bool)  # farther than ``spacing`` from every taken face
    for first_pass in (True, False):  # spread over separate contacts first, then fill them
        while len(taken) < max_pairs:
            free = ~(used[fa].any(axis=1) | used[fb].any(axis=1))
            if first_pass:
                free &= far
            nxt = np.flatnonzero(free)
            if nxt.size == 0:
                break
            k = int(nxt[0])
            taken.append(int(ok[k]))
            used[fa[k]] = used[fb[k]] = True
            for q in (pa[k], pb[k]):
                far &= (np.linalg.norm(pa - q, axis=1) >= spacing) & (np.linalg.norm(pb - q, axis=1) >= spacing)
    if not taken:
        return empty
    t = np.asarray(taken, dtype=np.int64)
    return np.column_stack([a[t], b[t]]).astype(np.int64), eu[t], surf[t]


def _pair_distances(mesh: Mesh, src: NDArray[np.int64], dst: NDArray[np.int64],
                    limit: float) -> NDArray[np.float64]:
    """Graph distance from ``src[i]`` to ``dst[i]`` for each i, ``inf`` beyond ``limit``; (p,)."""
    out = np.full(src.size, np.inf)
    if src.size == 0:
        return out
    srcs, inv = np.unique(src, return_inverse=True)
    chunk = 256  # Dijkstra rows are dense (chunk, n): bound the memory
    for start in range(0, srcs.size, chunk):
        rows = np.flatnonzero((inv >= start) & (inv < start + chunk))
        dist = csgraph.dijkstra(mesh.adjacency, directed=False, indices=srcs[start:start + chunk],
                                limit=limit)
        out[rows] = dist[inv[rows] - start, dst[rows]]
    return out


def bridge_faces(vertices: NDArray[np.float64], faces: NDArray[np.int64],
                 pairs: NDArray[np.int64]) -> NDArray[np.int64]:
    """Replace each face pair by a triangular tube joining them (a handle).

    Both faces of a pair are removed and their boundaries joined by six triangles oriented
    consistently with the rest of the mesh, so a closed oriented manifold stays one (its genus
    grows by one for each pair). Of the three ways to join the two triangles without a twist,
    the one with the shortest connecting edges is taken.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    pairs : (p, 2) int64
        Disjoint face pairs; no face may appear twice.

    Returns
    -------
    (m + 4 p, 3) int64
        The faces without the bridged ones, followed by the tube faces.

    Raises
    ------
    InvalidMeshError
        If a face appears in more than one pair.
    """
    flat = pairs.ravel()
    if np.unique(flat).size != flat.size:
        raise InvalidMeshError("bridge_faces: each face may be bridged once, got a face in two pairs")
    A, B = faces[pairs[:, 0]], faces[pairs[:, 1]]  # (p, 3) each
    # tube i joins edge a_i -> a_{i+1} with edge b_j -> b_{j+1}, j = c - i (mod 3)
    i = np.arange(3)
    costs = []
    for c in range(3):
        j = (c - i) % 3
        costs.append(np.linalg.norm(vertices[A[:, (i + 1) % 3]] - vertices[B[:, j]], axis=2).sum(axis=1)
                     + np.linalg.norm(vertices[A[:, i]] - vertices[B[:, (j + 1) % 3]], axis=2).sum(axis=1))
    best = np.argmin(np.stack(costs, axis=1), axis=1)  # (p,)
    j = (best[:, None] - i[None, :]) % 3  # (p, 3)
    rows = np.arange(A.shape[0])[:, None]
    a0, a1 = A[:, i], A[:, (i + 1) % 3]
    b0, b1 = B[rows, j], B[rows, (j + 1) % 3]
    t1 = np.stack([a0, a1, b0], axis=2).reshape(-1, 3)
    t2 = np.stack([a0, b0, b1], axis=2).reshape(-1, 3)
    keep = np.ones(faces.shape[0], dtype=bool)
    keep[flat] = False
    return np.vstack([faces[keep], t1, t2]).astype(np.int64)


def area_quantile(values: NDArray[np.float64], weights: NDArray[np.float64], share: float) -> float:
    """The value below which ``share`` of the total weight lies (weighted quantile).

    Parameters
    ----------
    values : (n,) float64
        E.g. each vertex's height along a direction or its distance from a centre.
    weights : (n,) float64
        Nonnegative (vertex areas).
    share : float
        In [0, 1].

    Returns
    -------
    float
        The smallest value whose cumulative weight (ascending order) reaches ``share``.
    """
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order])
    k = int(np.searchsorted(cum, share * cum[-1], side="left"))
    return float(values[order[min(k, order.size - 1)]])


def visible_vertices(mesh: Mesh, direction: NDArray[np.float64], tolerance: float) -> NDArray[np.bool_]:
    """Vertices an orthographic camera looking along ``-direction`` sees (Open3D ray casting).

    A ray is cast from far out along ``direction`` towards each vertex; the vertex is visible
    when the first hit lies within ``tolerance`` of it.

    Parameters
    ----------
    mesh : Mesh
    direction : (3,) float64
        Unit vector from the shape towards the camera.
    tolerance : float
        Distance (mesh units) within which the first hit counts as the vertex itself.

    Returns
    -------
    (n,) bool
    """
    import open3d as o3d

    v = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(np.ascontiguousarray(mesh.faces, dtype=np.uint32)))  # type: ignore[call-overload]  # numpy/matplotlib stubs are stricter than the code needs
    extent = float(np.linalg.norm(mesh.vertices.max(0) - mesh.vertices.min(0)))
    d = np.asarray(direction, dtype=np.float64)
    origins = mesh.vertices + 2.0 * extent * d[None, :]
    rays = np.hstack([origins, np.repeat(-d[None, :], mesh.n_vertices, axis=0)]).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)  # type: ignore[call-overload]  # numpy/matplotlib stubs are stricter than the code needs
    return np.abs(hit - 2.0 * extent) <= tolerance
