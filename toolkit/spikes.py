"""Spike vertices: isolated vertices far off the surface their neighbours describe.

Range scans carry outliers (a mis-measured depth lifts one vertex far off the surface); the
SHREC'10 benchmark's "shot noise" is the same defect. A spike is a sharp corner for Harris 3D,
so the detector spends most of its keypoints on spikes (measured: 60 of 89 keypoints of a dog
with 5% of its vertices spiked, docs/benchmarks.md, "Tenth session"), and spikes have no
counterpart on the other shape. :func:`remove_spikes` moves each spike back to the mean of its
neighbours after cleaning and before simplification; vertex ids, faces and the vertex maps stay as
they are.

The test is scale-free: vertex ``i``'s offset from the mean ``c_i`` of its neighbours, over the
ring's radius (the neighbours' mean distance from ``c_i``),

    r_i = |v_i - c_i| / mean_j |v_j - c_i|,

is about 0 on a smooth surface, at most 1.3-2.7 at the sharpest tips of the clean shapes of
``../shared/data`` (4.6 at one vertex of one TOPKIDS mesh), and 3-100 at a spike of 5% of
sqrt(area) on a TOSCA mesh. A spike beside a spike widens its neighbour's ring and hides it, so
a vertex above half the threshold is measured again against its neighbours that are not (a
spike when it then exceeds the threshold). Boundary and non-manifold vertices are never tested
(a sharp corner of a boundary is not a spike).
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from .mesh import Mesh
from .params import check_float, check_int
from .preprocess import VertexMap

__all__ = ["SPIKE_RATIO", "SPIKE_PASSES", "interior_vertices", "spike_ratios", "remove_spikes"]

log = logging.getLogger(__name__)

SPIKE_RATIO = 3.0
"""Default ``[preprocess] spike_ratio``: a vertex whose offset from its neighbours' mean exceeds
this many ring radii is a spike. Chosen on the generated shot noise of wolf and dog (dense
error at 0 / 3 / 4 / 6: 0.088 / 0.010 / 0.016 / 0.046; their Gaussian noise level at 0.011),
checked on horse and centaur (0.038 / 0.013 / 0.029 / 0.111), among the values that leave the
clean meshes of ``../shared/data`` as they are (their largest ratios are 1.3-2.7; at 3 one vertex
of one TOPKIDS and of one tosca5k mesh moves, at 2.5 nineteen vertices of eight meshes). It
finds 93-100% of the generated spikes on the 15-28k-vertex TOSCA meshes (their ratios 3-100)
and 60% on the 4.3k-vertex wolf. docs/calibration.md, "Tenth session"."""

SPIKE_PASSES = 3
"""Most passes of :func:`remove_spikes` (a spike next to a spike is found once its neighbour
has moved). Not an answer's constant: on the generated strength-5 shapes passes 1 / 2 / 3 / 10
move 1256 / 1258 / 1258 / 1258 of the spiked dog's vertices and 103 / 108 / 108 / 108 of the
noisy horse's; nothing moves after the second."""


def _rings(edges: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Both directions of every edge: (``i``, ``j``), the vertex and its neighbour."""
    return np.concatenate([edges[:, 0], edges[:, 1]]), np.concatenate([edges[:, 1], edges[:, 0]])


def _ratios(v: NDArray[np.float64], i: NDArray[np.int64], j: NDArray[np.int64],
            weight: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Ratios, ring means and ring sizes over the neighbours of weight 1 (directed edges i -> j)."""
    n = v.shape[0]
    count = np.bincount(i, weights=weight, minlength=n).astype(np.float64)
    safe = np.maximum(count, 1.0)[:, None]
    mean = np.column_stack([np.bincount(i, weights=v[j, k] * weight, minlength=n) for k in range(3)]) / safe
    radius = np.bincount(i, weights=np.linalg.norm(v[j] - mean[i], axis=1) * weight, minlength=n) / safe[:, 0]
    offset = np.linalg.norm(v - mean, axis=1)
    ratio = np.divide(offset, radius, out=np.zeros(n), where=radius > 0)
    return ratio, mean, count


def interior_vertices(mesh: Mesh) -> NDArray[np.bool_]:
    """(n,) bool: the vertices every edge of which has two faces (the ones a spike test reads;
    boundary and non-manifold vertices are False)."""
    inside = np.ones(mesh.n_vertices, dtype=bool)
    inside[mesh.edges[mesh.edge_face_counts != 2].ravel()] = False
    return inside


def spike_ratios(mesh: Mesh) -> NDArray[np.float64]:
    """Each vertex's offset from its neighbours' mean, in ring radii.

    Parameters
    ----------
    mesh : Mesh

    Returns
    -------
    (n,) float64
        ``|v_i - c_i| / mean_j |v_j - c_i|`` over the neighbours ``j`` of ``i`` (``c_i`` their
        mean); 0 for a vertex without neighbours or with a ring of zero radius.
    """
    i, j = _rings(mesh.edges)
    return _ratios(mesh.vertices, i, j, np.ones(i.size))[0]


def remove_spikes(mesh: Mesh, threshold: float = SPIKE_RATIO, passes: int = SPIKE_PASSES) -> VertexMap:
    """Move every spike vertex to the mean of its neighbours that are not spikes.

    A vertex is a suspect when :func:`spike_ratios` exceeds ``threshold / 2`` and every edge at
    it has two faces (boundary and non-manifold vertices are left alone); a suspect is a spike
    when its offset from the mean of its neighbours that are not suspects (at least three)
    exceeds ``threshold`` of their ring radii, and moves to that mean. The ratios are computed
    again after each pass.

    Parameters
    ----------
    mesh : Mesh
        The input mesh (not modified).
    threshold : float
        Ring radii; > 0.
    passes : int
        Most passes; >= 1.

    Returns
    -------
    VertexMap
        The same vertex ids and faces (identity maps); ``report["spike_vertices"]`` counts the
        vertices moved. The input mesh itself when none moved.

    Raises
    ------
    ConfigError
        If ``threshold`` is not > 0 or ``passes`` not >= 1.
    """
    threshold = check_float("remove_spikes", "threshold", threshold, low=0.0, closed="neither")
    passes = check_int("remove_spikes", "passes", passes, low=1)
    n = mesh.n_vertices
    i, j = _rings(mesh.edges)
    inside = interior_vertices(mesh)
    v = np.array(mesh.vertices, dtype=np.float64)
    moved = np.zeros(n, dtype=bool)
    for _ in range(passes):
        ratio = _ratios(v, i, j, np.ones(i.size))[0]
        suspect = (ratio > threshold / 2) & inside
        if not suspect.any():
            break
        # each suspect against the neighbours that are not suspects: a spike beside a spike
        # widens the other's ring and hides it from the plain ratio
        alone, mean, count = _ratios(v, i, j, (~suspect[j]).astype(np.float64))
        spike = suspect & (count >= 3) & (alone > threshold)
        if not spike.any():
            break
        v[spike] = mean[spike]
        moved |= spike
    ids = np.arange(n, dtype=np.int64)
    n_moved = int(moved.sum())
    if n_moved == 0:
        return VertexMap(mesh=mesh, to_input=ids, from_input=ids, report={"spike_vertices": 0})
    log.info("remove_spikes: moved %d spike vertices of %d", n_moved, n)
    return VertexMap(mesh=Mesh(v, mesh.faces), to_input=ids, from_input=ids, report={"spike_vertices": n_moved})
