"""Building the decomposition tree (Algorithm 1 of the paper, Section 3.2).

The tree's data model is :mod:`hiercorr.tree`; this module fills it in. A node holds a group
of keypoints and the mesh patch that covers them. A node is split by a clusterer plugin
(``cluster(distances, area_ratio)``) into child groups; each child's patch is grown over the
mesh from the child's medoid until it covers the child's keypoints, bounded by the smallest
sphere that encloses them and by the parent's patch (Algorithm 1 line 22 takes the patch of
the parent's mesh). Readings taken (docs/paper-reading.md, "tree"):

* a node is a leaf if its patch area is below ``leaf_area`` x the shape's area, if the
  clusterer returns fewer than 2 clusters, or if it sits at ``max_depth``;
* the clusterer sees the node's geodesics divided by sqrt(shape area) and the node's area
  ratio (1 at the root);
* region descriptor = mean of the cluster's region descriptors (Eq. 7); distances between
  children = geodesic distance between their medoids (Eq. 8), divided by sqrt(shape area);
* keypoints that the clusterer leaves out of every cluster belong to no child.
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import dijkstra

from .errors import InvalidMeshError, PluginError
from .mesh import Mesh
from .miniball import smallest_enclosing_sphere
from .params import check_float, check_int
from .protocols import Clusterer
from .tree import DecompositionTree, TreeNode

__all__ = ["build_tree", "grow_patch", "cluster_medoid"]

log = logging.getLogger(__name__)


def cluster_medoid(geodesics: NDArray[np.float64], members: NDArray[np.int64]) -> int:
    """Medoid of a group of keypoints, Eq. 6.

    Parameters
    ----------
    geodesics : (k, k) float64
        Distances among all keypoints.
    members : (c,) int64, c >= 1
        Indices into ``geodesics``; ties go to the first listed.

    Returns
    -------
    int
        The member with the least sum of distances to the other members.
    """
    sub = geodesics[np.ix_(members, members)]
    return int(members[int(np.argmin(sub.sum(axis=1)))])


def _collect(adjacency: sp.csr_matrix, allowed: NDArray[np.int64], source: int,
             targets: NDArray[np.int64]) -> NDArray[np.int64] | None:
    """Vertices of ``allowed`` reached from ``source`` no farther than the farthest target.

    Dijkstra over the subgraph induced by ``allowed`` (sorted vertex ids containing
    ``source`` and ``targets``). Returns None if a target cannot be reached inside it.
    """
    local = np.full(adjacency.shape[0], -1, dtype=np.int64)
    local[allowed] = np.arange(allowed.size)
    if local[source] < 0 or np.any(local[targets] < 0):
        return None
    sub = adjacency[allowed][:, allowed]
    dist = dijkstra(sub, directed=True, indices=int(local[source]))
    reach = dist[local[targets]]
    if not np.all(np.isfinite(reach)):
        return None
    return allowed[dist <= reach.max()]


def grow_patch(mesh: Mesh, source: int, targets: ArrayLike, center: ArrayLike, radius: float,
               *, within: NDArray[np.bool_] | None = None, margin: float = 0.05
               ) -> tuple[NDArray[np.int64], NDArray[np.int64], str]:
    """Grow a patch from ``source`` over the mesh until it covers every target vertex.

    Vertices are collected in order of graph distance (Dijkstra on :attr:`Mesh.adjacency`)
    from ``source`` until the farthest target is reached. The growth is restricted to the
    vertices inside the sphere (``center``, ``radius``), enlarged by ``margin`` x radius plus
    one mean edge length, and to the vertex set ``within`` (the parent's patch). If a target
    cannot be reached that way, the restriction is relaxed (first the sphere, then
    ``within``), and this is logged.

    Parameters
    ----------
    mesh : Mesh
    source : int
        Vertex to grow from (the medoid keypoint's vertex).
    targets : (t,) array_like of int
        Vertices the patch must cover.
    center : (3,) array_like of float
    radius : float
        The sphere that bounds the growth (in mesh units).
    within : (n,) bool, optional
        Vertices the growth may use (default: all).
    margin : float
        Relative enlargement of the sphere.

    Returns
    -------
    vertices : (v,) int64
        Collected vertices, sorted.
    faces : (f,) int64
        Faces whose three vertices were all collected, sorted.
    mode : str
        ``"sphere"`` (restricted as asked), ``"parent"`` (sphere dropped), ``"mesh"``
        (unrestricted) or ``"partial"`` (some target unreachable even on the whole mesh; the
        patch then holds what the source's component offers within the reachable targets).
    """
    tgt = np.asarray(targets, dtype=np.int64).ravel()
    c = np.asarray(center, dtype=np.float64)
    adj = mesh.adjacency
    pad = float(radius) * (1.0 + margin) + float(mesh.edge_lengths.mean())
    inside = np.einsum("ij,ij->i", mesh.vertices - c, mesh.vertices - c) <= pad * pad
    allowed_parent = np.ones(mesh.n_vertices, dtype=bool) if within is None else np.asarray(within, bool)
    attempts = [("sphere", inside & allowed_parent)]
    if within is not None:
        attempts.append(("parent", allowed_parent))
    attempts.append(("mesh", np.ones(mesh.n_vertices, dtype=bool)))
    verts: NDArray[np.int64] | None = None
    mode = "partial"
    for mode, mask in attempts:
        verts = _collect(adj, np.flatnonzero(mask), int(source), tgt)
        if verts is not None:
            break
        log.info("patch growth from vertex %d: a keypoint is unreachable when restricted to "
                 "the %s; relaxing the restriction", source,
                 "enclosing sphere" if mode == "sphere" else "parent patch" if mode == "parent" else "mesh")
    if verts is None:
        mode = "partial"
        dist = dijkstra(adj, directed=True, indices=int(source))
        reach = dist[tgt][np.isfinite(dist[tgt])]
        verts = np.flatnonzero(dist <= (reach.max() if reach.size else 0.0))
        log.warning("patch growth from vertex %d: %d of %d keypoints lie on another connected "
                    "component; the patch covers only the reachable ones", source,
                    int(tgt.size - reach.size), tgt.size)
    mask = np.zeros(mesh.n_vertices, dtype=bool)
    mask[verts] = True
    faces = np.flatnonzero(mask[mesh.faces].all(axis=1)).astype(np.int64)
    return verts.astype(np.int64), faces, mode


@dataclass
class _Pending:
    """A node under construction (mutable until the tree is frozen)."""

    id: int
    parent: int
    level: int
    keypoints: NDArray[np.int64]
    medoid: int
    area: float
    descriptor: NDArray[np.float64]
    center: NDArray[np.float64]
    radius: float
    patch_faces: NDArray[np.int64]
    patch_vertices: NDArray[np.bool_] | None
    children: tuple[int, ...] = ()
    child_distances: NDArray[np.float64] | None = None

    def freeze(self) -> TreeNode:
        cd = self.child_distances if self.child_distances is not None else np.zeros((0, 0))
        return TreeNode(id=self.id, parent=self.parent, level=self.level, keypoints=self.keypoints,
                        medoid=self.medoid, area=self.area, descriptor=self.descriptor,
                        center=self.center, radius=self.radius, children=self.children,
                        child_distances=cd, patch_faces=self.patch_faces)


def _check_inputs(mesh: Mesh, keypoint_vertices: ArrayLike, geodesics: ArrayLike,
                  region_descriptors: ArrayLike
                  ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    kv = np.asarray(keypoint_vertices)
    if kv.ndim != 1 or kv.size == 0 or kv.dtype.kind not in "iu":
        raise InvalidMeshError(f"keypoint_vertices must be a non-empty 1-d integer array, got "
                               f"dtype {kv.dtype} shape {kv.shape}")
    kv = kv.astype(np.int64)
    if kv.min() < 0 or kv.max() >= mesh.n_vertices:
        raise InvalidMeshError(f"keypoint_vertices must lie in [0, {mesh.n_vertices - 1}], got "
                               f"values in [{kv.min()}, {kv.max()}]")
    k = kv.size
    g = np.asarray(geodesics, dtype=np.float64)
    if g.shape != (k, k):
        raise InvalidMeshError(f"geodesics must have shape ({k}, {k}) for {k} keypoints, got {g.shape}")
    if not np.all(np.isfinite(g)) or g.min() < 0:
        raise InvalidMeshError("geodesics must be finite and non-negative, got NaN, infinity or "
                               "negative values (are some keypoints on another component?)")
    if not np.allclose(g, g.T, rtol=1e-6, atol=1e-9 * max(float(g.max()), 1.0)):
        raise InvalidMeshError(f"geodesics must be symmetric, got max |G - G^T| = {np.abs(g - g.T).max():g}")
    g = 0.5 * (g + g.T)                                       # a fresh, exactly symmetric copy
    desc = np.asarray(region_descriptors, dtype=np.float64)
    if desc.ndim != 2 or desc.shape[0] != k:
        raise InvalidMeshError(f"region_descriptors must have shape ({k}, d), got {desc.shape}")
    if not np.all(np.isfinite(desc)):
        raise InvalidMeshError("region_descriptors must be finite, got NaN or infinity")
    return kv, g, desc


def _check_clusters(clusters: Any, n: int, owner: str) -> list[NDArray[np.int64]]:
    """Validate a clusterer's answer: disjoint, non-empty index arrays into range(n)."""
    if not isinstance(clusters, (list, tuple)):
        raise PluginError(f"clusterer {owner} must return a list of index arrays, got {type(clusters).__name__}")
    out = []
    seen = np.zeros(n, dtype=bool)
    for i, c in enumerate(clusters):
        arr = np.asarray(c)
        if arr.ndim != 1 or arr.size == 0 or arr.dtype.kind not in "iu":
            raise PluginError(f"clusterer {owner}: cluster {i} must be a non-empty 1-d integer array, "
                              f"got dtype {arr.dtype} shape {arr.shape}")
        arr = arr.astype(np.int64)
        if arr.min() < 0 or arr.max() >= n:
            raise PluginError(f"clusterer {owner}: cluster {i} has indices outside [0, {n - 1}]: "
                              f"[{arr.min()}, {arr.max()}]")
        if np.unique(arr).size != arr.size or seen[arr].any():
            raise PluginError(f"clusterer {owner}: clusters must be disjoint and without repeats; "
                              f"cluster {i} overlaps")
        seen[arr] = True
        out.append(arr)
    return out


def build_tree(mesh: Mesh, keypoint_vertices: ArrayLike, geodesics: ArrayLike,
               region_descriptors: ArrayLike, clusterer: Clusterer, *, leaf_area: float = 0.1,
               max_depth: int = 8, sphere_margin: float = 0.05) -> DecompositionTree:
    """Build the decomposition tree of a shape (Algorithm 1).

    Parameters
    ----------
    mesh : Mesh
        The working mesh (hiercorr scales it to unit area; any scale works).
    keypoint_vertices : (k,) array_like of int
        Vertex of each keypoint.
    geodesics : (k, k) array_like of float
        Geodesic distances among the keypoints, in mesh units; symmetric.
    region_descriptors : (k, d) array_like of float
        Region descriptor (HKS) of each keypoint; a node's descriptor is their mean (Eq. 7).
    clusterer : Clusterer
        Splits a node: ``cluster(distances / sqrt(mesh.area), area_ratio)``.
    leaf_area : float
        A node whose patch area is below ``leaf_area`` x ``mesh.area`` is a leaf.
    max_depth : int
        Nodes at this level are leaves (a guard; the paper's tree stops earlier).
    sphere_margin : float
        Relative enlargement of each cluster's enclosing sphere that bounds its patch growth.

    Returns
    -------
    DecompositionTree
        Nodes in breadth-first order, the root (all keypoints, area 1, all faces) first.
        ``keypoints`` and ``medoid`` are indices into the k keypoints; ``area`` and
        ``child_distances`` are normalised by ``mesh.area`` and ``sqrt(mesh.area)``;
        ``center`` and ``radius`` are in mesh units.

    Raises
    ------
    InvalidMeshError
        If the arrays have wrong shapes or values.
    ConfigError
        If ``leaf_area``, ``max_depth`` or ``sphere_margin`` is out of range.
    PluginError
        If the clusterer returns something that is not a list of disjoint index arrays.

    Notes
    -----
    Cost: one clusterer call per internal node and one Dijkstra per child over the subgraph
    inside the child's sphere and its parent's patch.
    """
    check_float("build_tree", "leaf_area", leaf_area, low=0.0, high=1.0, closed="right")
    check_int("build_tree", "max_depth", max_depth, low=0)
    check_float("build_tree", "sphere_margin", sphere_margin, low=0.0)
    kv, g, desc = _check_inputs(mesh, keypoint_vertices, geodesics, region_descriptors)
    k = kv.size
    scale = float(np.sqrt(mesh.area))
    owner = getattr(clusterer, "name", type(clusterer).__name__)

    all_kp = np.arange(k, dtype=np.int64)
    center, radius = smallest_enclosing_sphere(mesh.vertices[kv])
    root = _Pending(id=0, parent=-1, level=0, keypoints=all_kp, medoid=cluster_medoid(g, all_kp),
                    area=1.0, descriptor=desc.mean(axis=0), center=center, radius=radius,
                    patch_faces=np.arange(mesh.n_faces, dtype=np.int64), patch_vertices=None)
    nodes: list[_Pending] = [root]
    queue: deque[_Pending] = deque([root])
    while queue:
        node = queue.popleft()
        kp = node.keypoints
        if node.area < leaf_area or node.level >= max_depth or kp.size < 2:
            node.patch_vertices = None
            continue
        sub = g[np.ix_(kp, kp)] / scale
        clusters = _check_clusters(clusterer.cluster(sub, float(node.area)), kp.size, owner)
        n_in = sum(c.size for c in clusters)
        log.debug("node %d (level %d, %d keypoints, area %.4f): %s gave %d cluster(s) %s, "
                  "%d keypoint(s) dropped", node.id, node.level, kp.size, node.area, owner,
                  len(clusters), [c.size for c in clusters], kp.size - n_in)
        if len(clusters) < 2:
            node.patch_vertices = None
            continue
        children = []
        for cl in clusters:
            members = kp[cl]
            med = cluster_medoid(g, members)
            c_center, c_radius = smallest_enclosing_sphere(mesh.vertices[kv[members]])
            verts, faces, mode = grow_patch(mesh, int(kv[med]), kv[members], c_center, c_radius,
                                            within=node.patch_vertices, margin=sphere_margin)
            within = np.zeros(mesh.n_vertices, dtype=bool)
            within[verts] = True
            child = _Pending(id=len(nodes), parent=node.id, level=node.level + 1,
                             keypoints=members, medoid=med,
                             area=float(mesh.face_areas[faces].sum()) / mesh.area,
                             descriptor=desc[members].mean(axis=0), center=c_center,
                             radius=c_radius, patch_faces=faces, patch_vertices=within)
            if mode != "sphere":
                log.info("node %d: patch grown with restriction %r", child.id, mode)
            nodes.append(child)
            queue.append(child)
            children.append(child)
        meds = np.array([c.medoid for c in children], dtype=np.int64)
        node.children = tuple(c.id for c in children)
        node.child_distances = g[np.ix_(meds, meds)] / scale
        node.patch_vertices = None                            # no longer needed
    tree = DecompositionTree(tuple(n.freeze() for n in nodes))
    log.info("decomposition tree: %d nodes, depth %d, %d leaves", len(tree), tree.depth,
             len(tree.leaves()))
    return tree
