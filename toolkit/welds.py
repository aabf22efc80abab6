"""Glued contacts (welds) as handles: find them and cut them, so that distances do not shortcut.

Where two parts of a body touch and the surface is glued there (SHREC'16 topological noise, a
scan of a hand resting on a hip), the mesh gains a *handle*: its genus rises by one per contact
that closes a loop, and every shortest path between the two parts runs through the weld. A
handle that the other shape of the pair does not have cannot be part of the true surface, so
it is cut, shortest first, until the source's genus is down to the target's:

1. :func:`surface_genus`: the genus from the Euler characteristic, each boundary loop counted
   as a face (a hole is not a handle).
2. :func:`handle_loops`: non-separating cycles by tree-cotree decomposition (Eppstein 2003)
   from a shortest-path tree rooted at a base point, with the dual spanning tree chosen
   maximal in loop length (the greedy homotopy basis of Erickson and Whittlesey 2005); each
   cycle is shortened to the part below the two branches' meeting vertex. From several base
   points, the shortest cycle found goes around the thinnest handle: a weld's neck.
3. :func:`cut_handles`: removes the faces touching the shortest loop (a band one ring wide),
   keeps the largest component and repeats while the genus is above the requested one.

Pure functions on arrays (the cuts memoised by content, :data:`CUT_CACHE_SIZE`); no eigensolve.
Used by the partial mode (``[partial] weld_cut``).
What it cannot see: a contact glued next to an existing junction (thighs merged from the
crotch down) shortens paths without adding a handle, so genus alone does not reveal it.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
from numpy.typing import NDArray

from ._arrays import readonly, set_frozen
from .errors import InvalidMeshError
from .mesh import Mesh

if TYPE_CHECKING:
    from .prepared import PreparedShape
    from .protocols import Clusterer, GeodesicSolver

__all__ = ["N_BASES", "CUT_CACHE_SIZE", "WeldCut", "boundary_lengths", "surface_genus", "handle_loops", "cut_handles", "cut_distances", "cut_prepared"]

log = logging.getLogger(__name__)

N_BASES = 16
"""Base points whose tree-cotree cycles are compared for the shortest handle loop. Not fitted:
measured on the 10 TOPKIDS kids that have handles (docs/paper-reading.md, "Issue 15, sixth
session"), 16 and 32 are level (matcher + filter mean 0.091, 0.097; 32 finds shorter loops and
costs twice the time), 4 misses the thin necks of the kid with 8 handles (0.124)."""


@dataclass(frozen=True, eq=False)
class WeldCut:
    """A mesh with handles cut away.

    Attributes
    ----------
    mesh : Mesh
        The cut mesh (largest component after the cuts).
    to_input : (n,) int64
        Input vertex of each cut-mesh vertex.
    loops : tuple of (l,) int64 arrays
        The input vertices of each loop cut, in the order they were cut.
    lengths : (c,) float64
        Length of each loop cut (the input mesh's units).
    genus_before, genus_after : int
    """

    mesh: Mesh
    to_input: NDArray[np.int64]
    loops: tuple[NDArray[np.int64], ...]
    lengths: NDArray[np.float64]
    genus_before: int
    genus_after: int

    def __post_init__(self) -> None:
        set_frozen(self, "to_input", readonly(self.to_input, np.int64))
        set_frozen(self, "lengths", readonly(self.lengths, np.float64))
        set_frozen(self, "loops", tuple(readonly(loop, np.int64) for loop in self.loops))


def _edges(faces: NDArray[np.int64], n: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Unique edges ``(e, 2)`` (sorted pairs) and each face's three edge indices ``(f, 3)``."""
    f = np.asarray(faces, dtype=np.int64)
    half = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    half.sort(axis=1)
    keys = half[:, 0] * n + half[:, 1]
    uniq, inv = np.unique(keys, return_inverse=True)
    edges = np.column_stack([uniq // n, uniq % n])
    return edges, inv.reshape(3, -1).T


def _label_loops(border_edges: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    """(b,) int64: the loop (0, 1, ...) each of the ``(b, 2)`` boundary edges lies on (``n`` vertices)."""
    g = sp.coo_matrix((np.ones(len(border_edges)), (border_edges[:, 0], border_edges[:, 1])), shape=(n, n))
    _, label = csgraph.connected_components(g, directed=False)
    _, loop = np.unique(label[border_edges[:, 0]], return_inverse=True)
    return loop.astype(np.int64)


def _boundary_loops(edges: NDArray[np.int64], face_edges: NDArray[np.int64], n: int) -> tuple[NDArray[np.int64], int]:
    """Per edge, the boundary loop it lies on (-1 for interior edges), and the number of loops."""
    counts = np.bincount(face_edges.ravel(), minlength=len(edges))
    border = np.flatnonzero(counts == 1)
    loop_of = np.full(len(edges), -1, dtype=np.int64)
    if border.size == 0:
        return loop_of, 0
    loop_of[border] = _label_loops(edges[border], n)
    return loop_of, int(loop_of.max()) + 1


def _mesh_boundary(mesh: Mesh) -> tuple[NDArray[np.int64], NDArray[np.int64], int]:
    """The boundary edges (indices into :attr:`Mesh.edges`), the loop each lies on, and the number
    of loops; read from the mesh's cached edges, so a shape met in many pairs pays once."""
    border = np.flatnonzero(mesh.edge_face_counts == 1)
    if border.size == 0:
        return border, border, 0
    loop = _label_loops(mesh.edges[border], mesh.n_vertices)
    return border, loop, int(loop.max()) + 1


def boundary_lengths(mesh: Mesh) -> NDArray[np.float64]:
    """Length of each boundary loop of ``mesh`` (its units), longest first.

    Parameters
    ----------
    mesh : Mesh

    Returns
    -------
    (b,) float64
        One entry per boundary loop (empty for a closed mesh).
    """
    border, loop, n_loops = _mesh_boundary(mesh)
    if n_loops == 0:
        return np.zeros(0)
    per_loop = np.bincount(loop, weights=mesh.edge_lengths[border], minlength=n_loops).astype(np.float64)
    return np.sort(per_loop)[::-1]


def surface_genus(mesh: Mesh) -> int:
    """Genus of a connected triangle mesh, each boundary loop closed by a disk.

    Parameters
    ----------
    mesh : Mesh

    Returns
    -------
    int
        ``(2 - V + E - F - b) / 2`` rounded down and clipped at 0 (``b`` boundary loops).

    Notes
    -----
    Meant for edge-manifold meshes without pinch vertices, as the pipeline's working meshes are
    after repair: on a raw mesh, two boundary loops that touch at a vertex count as one, which
    reads as a handle (single-view TOSCA parts do this before repair, not after).
    """
    n_loops = _mesh_boundary(mesh)[2]
    used = int(np.count_nonzero(np.bincount(mesh.faces.ravel(), minlength=mesh.n_vertices)))
    chi = used - len(mesh.edges) + len(mesh.faces) + n_loops
    return max(0, (2 - chi) // 2)


def handle_loops(mesh: Mesh, base: int) -> tuple[list[NDArray[np.int64]], NDArray[np.float64]]:
    """The non-separating cycles of a tree-cotree decomposition rooted at ``base``.

    Parameters
    ----------
    mesh : Mesh
        Connected; boundary loops are treated as closed by a disk each.
    base : int
        Root vertex of the shortest-path tree.

    Returns
    -------
    loops : list of (l,) int64
        2g cycles as closed vertex sequences (first vertex not repeated), each shortened to the
        part below its branches' meeting vertex.
    lengths : (2g,) float64
        Their lengths.
    """
    n = mesh.n_vertices
    edges, face_edges = _edges(mesh.faces, n)
    length = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
    graph = sp.coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    dist, pred = csgraph.dijkstra(graph, directed=False, indices=int(base), return_predecessors=True)
    if not np.all(np.isfinite(dist[np.unique(mesh.faces)])):
        raise InvalidMeshError("handle_loops needs a connected mesh; keep the largest component first")
    child = np.flatnonzero(pred >= 0)
    parent = pred[child]
    tkeys = np.minimum(child, parent) * n + np.maximum(child, parent)
    ekeys = edges[:, 0] * n + edges[:, 1]
    in_tree = np.isin(ekeys, tkeys)
    # dual graph: faces and one node per boundary loop; a maximum spanning tree in loop length
    loop_of, n_loops = _boundary_loops(edges, face_edges, n)
    nf = len(mesh.faces)
    ends = np.full((len(edges), 2), -1, dtype=np.int64)
    order = np.argsort(face_edges.ravel(), kind="stable")
    sorted_edges = face_edges.ravel()[order]
    first = np.searchsorted(sorted_edges, np.arange(len(edges)))
    face_of = order // 3
    ends[:, 0] = face_of[first]
    second = first + 1
    has2 = (second < sorted_edges.size) & (sorted_edges[np.minimum(second, sorted_edges.size - 1)] == np.arange(len(edges)))
    ends[has2, 1] = face_of[second[has2]]
    on_border = loop_of >= 0
    ends[on_border, 1] = nf + loop_of[on_border]
    loop_len = dist[edges[:, 0]] + dist[edges[:, 1]] + length
    cand = np.flatnonzero(~in_tree & (ends[:, 1] >= 0))
    big = float(loop_len[cand].max()) + 1.0 if cand.size else 1.0
    w = big - loop_len[cand] + 1e-9  # a minimum spanning tree of these is the maximum in loop length
    nd = nf + n_loops
    dual = sp.coo_matrix((w, (ends[cand, 0], ends[cand, 1])), shape=(nd, nd)).tocsr()
    mst = csgraph.minimum_spanning_tree(dual).tocoo()
    dkeys = np.minimum(mst.row, mst.col) * nd + np.maximum(mst.row, mst.col)
    ck = np.minimum(ends[cand, 0], ends[cand, 1]) * nd + np.maximum(ends[cand, 0], ends[cand, 1])
    in_cotree = np.isin(ck, dkeys)
    gens = cand[~in_cotree]
    loops: list[NDArray[np.int64]] = []
    lengths = []
    for e in gens:
        u, v = int(edges[e, 0]), int(edges[e, 1])
        pu = _path_to_root(pred, u)
        pv = _path_to_root(pred, v)
        on_v = set(pv.tolist())
        meet_i = next(i for i, x in enumerate(pu.tolist()) if x in on_v)
        meet = int(pu[meet_i])
        meet_j = int(np.flatnonzero(pv == meet)[0])
        cycle = np.concatenate([pu[:meet_i + 1][::-1], pv[:meet_j]])  # meet .. u, v .. (before meet)
        loops.append(cycle.astype(np.int64))
        lengths.append(dist[u] + dist[v] + length[e] - 2.0 * dist[meet])
    return loops, np.asarray(lengths, dtype=np.float64)


def _path_to_root(pred: NDArray[np.int32], v: int) -> NDArray[np.int64]:
    out = [v]
    while pred[out[-1]] >= 0:
        out.append(int(pred[out[-1]]))
    return np.asarray(out, dtype=np.int64)


def _farthest_points(mesh: Mesh, count: int) -> NDArray[np.int64]:
    """``count`` vertices spread by farthest-point sampling on edge-path distances."""
    used = np.unique(mesh.faces)
    picks = [int(used[np.argmin(mesh.vertices[used, 0])])]
    d = csgraph.dijkstra(mesh.adjacency, directed=False, indices=picks[0])
    for _ in range(count - 1):
        d_used = np.where(np.isfinite(d), d, -1.0)
        nxt = int(np.argmax(d_used))
        picks.append(nxt)
        d = np.minimum(d, csgraph.dijkstra(mesh.adjacency, directed=False, indices=nxt))
    return np.asarray(picks, dtype=np.int64)


def _largest_component(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> tuple[Mesh, NDArray[np.int64]]:
    n = len(vertices)
    f = np.asarray(faces, dtype=np.int64)
    g = sp.coo_matrix((np.ones(3 * len(f)), (f.ravel(), np.roll(f, 1, axis=1).ravel())), shape=(n, n))
    _, label = csgraph.connected_components(g, directed=False)
    used = np.unique(f)
    big = np.bincount(label[used]).argmax()
    keep = used[label[used] == big]
    remap = np.full(n, -1, dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    fk = f[np.all(label[f] == big, axis=1)]
    return Mesh(vertices[keep], remap[fk]), keep


CUT_CACHE_SIZE = 4
"""Weld cuts :func:`cut_handles` keeps, by mesh content and arguments: the partial mode cuts a
glued mesh for the matcher's distances and again in the ``partial_geodesic`` refiner (3.4 s for
the eight handles of TOPKIDS kid14, 0.9 s for two), and a null shape meets its glued poses."""

_CUTS: OrderedDict[tuple[str, int, int, int], "WeldCut"] = OrderedDict()
_CUTS_LOCK = threading.Lock()


def cut_handles(mesh: Mesh, genus: int, *, n_bases: int = N_BASES, max_cuts: int = 32) -> WeldCut:
    """Cut the shortest handle loops until the genus is at most ``genus``.

    The same mesh content cut with the same arguments again returns the same (immutable) cut,
    kept from before (the last :data:`CUT_CACHE_SIZE`).

    Parameters
    ----------
    mesh : Mesh
        Connected.
    genus : int
        Genus to reach (the other shape's, for a pair).
    n_bases : int
        Base points (farthest-point samples) whose tree-cotree cycles are compared.
    max_cuts : int
        Most loops cut; cutting also stops when a cut does not lower the genus.

    Returns
    -------
    WeldCut
    """
    key = (mesh.content_hash, int(genus), int(n_bases), int(max_cuts))
    with _CUTS_LOCK:
        kept = _CUTS.get(key)
        if kept is not None:
            _CUTS.move_to_end(key)
            return kept
    cut = _cut_handles(mesh, genus, n_bases=n_bases, max_cuts=max_cuts)
    with _CUTS_LOCK:
        _CUTS[key] = cut
        while len(_CUTS) > CUT_CACHE_SIZE:
            _CUTS.popitem(last=False)
    return cut


def _cut_handles(mesh: Mesh, genus: int, *, n_bases: int, max_cuts: int) -> WeldCut:
    """:func:`cut_handles` without the cache."""
    g0 = surface_genus(mesh)
    current, to_input = mesh, np.arange(mesh.n_vertices, dtype=np.int64)
    loops: list[NDArray[np.int64]] = []
    lengths: list[float] = []
    g = g0
    while g > genus and len(loops) < max_cuts:
        best: tuple[float, NDArray[np.int64]] | None = None
        for base in _farthest_points(current, n_bases):
            cyc, ln = handle_loops(current, int(base))
            if ln.size and (best is None or float(ln.min()) < best[0]):
                k = int(np.argmin(ln))
                best = (float(ln[k]), cyc[k])
        if best is None:
            break
        on_loop = np.zeros(current.n_vertices, dtype=bool)
        on_loop[best[1]] = True
        faces = current.faces[~on_loop[current.faces].any(axis=1)]
        if len(faces) == 0:
            break
        loops.append(to_input[np.asarray(best[1], dtype=np.int64)])
        current, keep = _largest_component(current.vertices, faces)
        to_input = to_input[keep]
        lengths.append(best[0])
        g_before, g = g, surface_genus(current)
        log.info("weld cut %d: loop of %d vertices, length %.4f; genus now %d", len(loops), best[1].size, best[0], g)
        if g >= g_before:  # the band left the genus as it was (e.g. a pinch vertex): stop cutting
            log.warning("weld cut: a cut left the genus at %d; stopped after %d cuts", g, len(loops))
            break
    return WeldCut(mesh=current, to_input=to_input, loops=tuple(loops), lengths=np.asarray(lengths),
                   genus_before=g0, genus_after=g)


def cut_distances(mesh: Mesh, vertices: NDArray[np.int64], genus: int, solver: "GeodesicSolver", *,
                  n_bases: int = N_BASES) -> tuple[NDArray[np.float64], WeldCut]:
    """Distances between ``vertices`` on ``mesh`` with its handles above ``genus`` cut.

    Parameters
    ----------
    mesh : Mesh
        Connected.
    vertices : (k,) int64
        Vertices of ``mesh`` (e.g. keypoints); one on a cut band is represented by the
        nearest kept vertex (3-D).
    genus : int
        Genus to cut down to (:func:`cut_handles`).
    solver : geodesic-solver plugin
        Its ``distances(mesh, sources)`` is run on the cut mesh.
    n_bases : int
        See :func:`cut_handles`.

    Returns
    -------
    dist : (k, k) float64
        Symmetric, zero diagonal.
    cut : WeldCut
    """
    from scipy.spatial import cKDTree

    cut = cut_handles(mesh, genus, n_bases=n_bases)
    where = np.full(mesh.n_vertices, -1, dtype=np.int64)
    where[cut.to_input] = np.arange(cut.to_input.size)
    v = np.asarray(vertices, dtype=np.int64)
    kv = where[v]
    lost = kv < 0
    if lost.any():
        kv[lost] = cKDTree(cut.mesh.vertices).query(mesh.vertices[v[lost]])[1]
    d = np.asarray(solver.distances(cut.mesh, kv), dtype=np.float64)[:, kv]
    d = 0.5 * (d + d.T)
    np.fill_diagonal(d, 0.0)
    if not np.all(np.isfinite(d)):
        raise InvalidMeshError("distances on the weld-cut mesh are not finite: the cut disconnected keypoints")
    return d, cut


def cut_prepared(source: "PreparedShape", target: "PreparedShape", solver: "GeodesicSolver",
                 clustering: "Clusterer", *, leaf_area: float, max_depth: int,
                 n_bases: int = N_BASES) -> tuple["PreparedShape", WeldCut | None]:
    """The source with keypoint distances and tree from its welds cut, when it has more handles
    than the target (else the source itself and None).

    Parameters
    ----------
    source, target : PreparedShape
        Both in their own unit-area units (before :func:`hiercorr.partial_scale.in_target_units`).
    solver : geodesic-solver plugin
        Must not need the spectrum (the cut mesh has none).
    clustering : clustering plugin
        For the decomposition tree rebuilt on the new distances.
    leaf_area, max_depth : float, int
        The ``[tree]`` settings.
    n_bases : int
        See :func:`cut_handles`.

    Returns
    -------
    source : PreparedShape
    cut : WeldCut or None
    """
    import dataclasses

    from .decomposition import build_tree

    a, b = source, target
    ga, gb = surface_genus(a.mesh), surface_genus(b.mesh)
    if ga <= gb:
        return a, None
    dist, cut = cut_distances(a.mesh, a.keypoints.indices, gb, solver, n_bases=n_bases)
    tree = build_tree(a.mesh, a.keypoints.indices, dist, a.region_descriptors.values, clustering,
                      leaf_area=leaf_area, max_depth=max_depth)
    log.info("weld cut: source genus %d -> %d (target %d), %d loops of length %s", ga, cut.genus_after, gb,
             len(cut.loops), np.array2string(cut.lengths, precision=3))
    return dataclasses.replace(a, geodesics=dist, tree=tree), cut
