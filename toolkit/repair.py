"""Making a mesh manifold: faces on over-shared edges dropped, non-manifold vertices split,
faces oriented consistently.

The geodesic solvers (geometry-central, through potpourri3d) need a manifold, consistently
oriented mesh; real scans often are not. Each step is reported so the pipeline can record what
it changed.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .mesh import Mesh, edge_keys
from .preprocess import VertexMap

__all__ = ["manifold_report", "make_manifold"]

log = logging.getLogger(__name__)


def _overshared_edges(faces: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """For the 3m face corner pairs (edges (0,1), (1,2), (2,0) of each face in turn): the
    distinct undirected edge of each (3m,), its face (3m,), and each distinct edge's face count.

    Distinct edges are numbered in ``(low, high)`` order, as ``np.unique(rows, axis=0)`` would.
    """
    n = int(faces.max()) + 1 if faces.size else 1
    key, _ = edge_keys(faces, n)
    owner = np.tile(np.arange(faces.shape[0]), 3)
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    return inv.reshape(-1), owner, counts


def _corner_components(faces: NDArray[np.int64]) -> tuple[int, NDArray[np.int64]]:
    """Group the 3m face corners into fans: corners of one vertex joined across shared edges.

    Returns the number of fans and the (3m,) fan label of each corner (corner c = 3 f + k).
    """
    m = faces.shape[0]
    n = np.int64(int(faces.max()) + 1 if faces.size else 1)
    corner = np.arange(3 * m).reshape(m, 3)
    a = faces.T.reshape(-1)  # edge (k, k+1) of every face, k = 0, 1, 2 in turn
    ca = corner.T.reshape(-1)  # corner at vertex a of the edge
    cb = corner[:, [1, 2, 0]].T.reshape(-1)  # corner at vertex b
    # one stable sort of the (low, high) keys: ties keep (k, face) order, as the former sort
    # of each k's edges followed by a stable sort of their concatenation did
    keys, _ = edge_keys(faces, int(n))  # (low, high) of edge (k, k+1), in the same (k, face) order as a
    order = np.argsort(keys, kind="stable")
    keys, ca, cb, va = keys[order], ca[order], cb[order], a[order]
    same = keys[1:] == keys[:-1]  # consecutive half-edges of one edge (manifold: pairs)
    i = np.flatnonzero(same)
    low = keys[i] // n  # the edge's smaller vertex
    # join the corners at the same vertex across the shared edge
    a_first = va[i] == low
    a_second = va[i + 1] == low
    c_low_1 = np.where(a_first, ca[i], cb[i])
    c_low_2 = np.where(a_second, ca[i + 1], cb[i + 1])
    c_high_1 = np.where(a_first, cb[i], ca[i])
    c_high_2 = np.where(a_second, cb[i + 1], ca[i + 1])
    r = np.concatenate([c_low_1, c_high_1])
    c = np.concatenate([c_low_2, c_high_2])
    g = sp.coo_matrix((np.ones(r.size), (r, c)), shape=(3 * m, 3 * m))
    return sp.csgraph.connected_components(g, directed=False)


def manifold_report(mesh: Mesh) -> dict[str, int]:
    """Counts of what keeps ``mesh`` from being a manifold.

    Returns
    -------
    dict
        ``nonmanifold_edges``: edges shared by more than two faces; ``nonmanifold_vertices``:
        vertices whose faces form more than one fan.
    """
    counts = mesh.edge_face_counts
    over = int((counts > 2).sum())
    n_fans, labels = _corner_components(mesh.faces)
    vertex_fan = np.unique(np.column_stack([mesh.faces.reshape(-1), labels]), axis=0)
    fans_per_vertex = np.bincount(vertex_fan[:, 0], minlength=mesh.n_vertices)
    return {"nonmanifold_edges": over, "nonmanifold_vertices": int((fans_per_vertex > 1).sum())}


def _drop_overshared(mesh: Mesh) -> tuple[NDArray[np.int64], int]:
    """Faces to keep so that no edge has more than two faces (largest faces win)."""
    inv, owner, counts = _overshared_edges(mesh.faces)
    bad_edges = counts > 2
    if not bad_edges.any():
        return np.arange(mesh.n_faces), 0
    bad_faces = np.unique(owner[bad_edges[inv]])
    keep = np.ones(mesh.n_faces, dtype=bool)
    keep[bad_faces] = False
    used = np.bincount(inv[keep[owner]], minlength=counts.size)
    edges_of = inv.reshape(3, -1).T  # (m, 3) edge ids of each face
    for f in bad_faces[np.argsort(-mesh.face_areas[bad_faces], kind="stable")]:
        if np.all(used[edges_of[f]] < 2):
            keep[f] = True
            used[edges_of[f]] += 1
    return np.flatnonzero(keep), int((~keep).sum())


def _orient(faces: NDArray[np.int64]) -> tuple[NDArray[np.int64], int]:
    """Flip faces so that neighbours agree (breadth-first over each component)."""
    m = faces.shape[0]
    n = np.int64(int(faces.max()) + 1 if faces.size else 1)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    owner = np.tile(np.arange(m), 3)
    key, _ = edge_keys(faces, int(n))  # the undirected edge of each directed one, same order
    order = np.argsort(key, kind="stable")
    key, directed, owner = key[order], directed[order], owner[order]
    same = np.flatnonzero(key[1:] == key[:-1])
    f1, f2 = owner[same], owner[same + 1]
    # consistent neighbours traverse the shared edge in opposite directions
    agree = directed[same, 0] != directed[same + 1, 0]
    flip_needed = np.zeros(m, dtype=bool)
    seen = np.zeros(m, dtype=bool)
    adj = sp.coo_matrix((np.where(agree, 1, 2), (f1, f2)), shape=(m, m))
    adj = (adj + adj.T).tocsr()
    if np.all(adj.data == 1):  # every neighbour agrees once: the search below would flip nothing
        return faces.copy(), 0
    for start in range(m):
        if seen[start]:
            continue
        seen[start] = True
        stack = [start]
        component = [start]
        while stack:
            f = stack.pop()
            lo, hi = adj.indptr[f], adj.indptr[f + 1]
            for g, rel in zip(adj.indices[lo:hi], adj.data[lo:hi]):
                if not seen[g]:
                    seen[g] = True
                    flip_needed[g] = flip_needed[f] ^ (rel == 2)
                    stack.append(g)
                    component.append(g)
        comp = np.asarray(component)
        if 2 * flip_needed[comp].sum() > comp.size:  # keep the orientation most faces had
            flip_needed[comp] = ~flip_needed[comp]
    out = faces.copy()
    out[flip_needed] = out[flip_needed][:, [0, 2, 1]]
    return out, int(flip_needed.sum())


def make_manifold(mesh: Mesh) -> VertexMap:
    """Repair ``mesh`` into a manifold, consistently oriented mesh (the input is not changed).

    Steps: faces on edges shared by more than two faces are dropped (the largest faces are
    kept); every vertex whose faces form several fans is split into one vertex per fan; faces
    are flipped to agree with their neighbours (a non-orientable mesh keeps some disagreement).

    Returns
    -------
    VertexMap
        ``report`` counts ``overshared_faces_dropped``, ``vertices_split`` and ``faces_flipped``.
    """
    keep, dropped = _drop_overshared(mesh)
    faces = mesh.faces[keep]
    n_fans, labels = _corner_components(faces)
    corner_vertex = faces.reshape(-1)
    # one new vertex per fan, ordered by (original vertex, fan) so the result is deterministic
    fan_vertex = np.zeros(n_fans, dtype=np.int64)
    fan_vertex[labels] = corner_vertex
    first_corner = np.full(n_fans, labels.size, dtype=np.int64)
    np.minimum.at(first_corner, labels, np.arange(labels.size))
    order = np.lexsort((first_corner, fan_vertex))
    new_id = np.empty(n_fans, dtype=np.int64)
    new_id[order] = np.arange(n_fans)
    new_faces = new_id[labels].reshape(-1, 3)
    to_input = fan_vertex[order]
    split = int(n_fans - np.count_nonzero(np.bincount(fan_vertex, minlength=1)))
    new_faces, flipped = _orient(new_faces)
    out = Mesh(mesh.vertices[to_input], new_faces)
    from_input = np.zeros(mesh.n_vertices, dtype=np.int64)
    from_input[to_input[::-1]] = np.arange(to_input.size)[::-1]  # first new copy of each vertex
    missing = np.setdiff1d(np.arange(mesh.n_vertices), to_input)
    if missing.size:  # vertices only on dropped faces: nearest kept vertex
        from scipy.spatial import cKDTree

        from_input[missing] = cKDTree(out.vertices).query(mesh.vertices[missing])[1]
    report = {"overshared_faces_dropped": dropped, "vertices_split": split, "faces_flipped": flipped}
    if any(report.values()):
        log.info("made the mesh manifold: %s", report)
    return VertexMap(mesh=out, to_input=to_input, from_input=from_input, report=report)
