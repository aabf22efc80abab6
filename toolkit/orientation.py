"""Surface orientation at keypoints: what an isometry keeps and a reflection flips.

HKS/WKS, geodesic and region distances are all blind to a reflection, so a matcher built on
them alone picks the left or the right leg of a shape region by region (issue 11). This module
adds the missing signed quantity.

At each keypoint ``p`` it takes the unit tangent direction towards every other keypoint ``q``,
``g[p, q] = -grad d_q`` at ``p`` (the gradient of the geodesic distance field of ``q``, averaged
over a small geodesic disk around ``p`` and projected on the tangent plane), and the outward
unit normal ``n_p``. The orientation of the pair (q, q') seen from ``p`` is

    o_p(q, q') = n_p . (g[p, q] x g[p, q'])          in [-1, 1]

(the sine of the angle from q to q' around the normal). An isometric deformation keeps it, a
reflection flips its sign. For three keypoints the *triple orientation*
``T(x, y, z) = (o_x(y, z) + o_y(z, x) + o_z(x, y)) / 3`` averages the three views of the same
geodesic triangle, which all have the same sign on a surface: it is less noisy than one view.

Everything is a pure function on arrays.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .errors import OrientationError

__all__ = [
    "DISK_RADIUS",
    "outward_sign",
    "face_gradients",
    "keypoint_frames",
    "pair_orientation",
    "triple_orientation",
    "triple_table",
    "symmetric_mean",
    "orientation_channels",
    "MAP_NEIGHBOURS",
    "sample_triangles",
    "map_orientation",
]

DISK_RADIUS = 0.04
"""Geodesic radius (unit-area units) of the disk over which normals and distance gradients are
averaged at a keypoint (the one-ring is always included). About four edge lengths of a
5k-vertex unit-area mesh, small against the ~0.1-0.5 between keypoints. Chosen on wolf and cat
(``benchmarks/calibrate_orientation.py``, docs/calibration.md "Issue 11"): the share of
keypoint triples keeping their orientation sign barely depends on the radius under pose change,
grows with it under noise (wolf noise 5: 0.92 at 0.005-0.02, 0.96 at 0.04 and 0.08), and 0.04
keeps the disk inside thin parts; a mirrored copy flips every triple at every radius."""


def outward_sign(vertices: ArrayLike, faces: ArrayLike) -> float:
    """+1 when the faces' winding makes normals point outwards, -1 when inwards.

    Uses the signed volume ``sum_f (c_f - c) . N_f`` (``c`` the vertex centroid, ``N_f`` the
    area-weighted face normal), exact for a closed surface and a fair guess for an open one
    (a partial scan seen from outside).

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (f, 3) array_like of int

    Returns
    -------
    float
        +1.0 or -1.0 (+1.0 for a degenerate, zero-volume surface).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p = v[f]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    vol = float(np.einsum("fi,fi->", p.mean(axis=1) - v.mean(axis=0), cross))
    return -1.0 if vol < 0 else 1.0


def face_gradients(vertices: ArrayLike, faces: ArrayLike, fields: ArrayLike) -> NDArray[np.float64]:
    """Per-face gradients of piecewise-linear scalar fields.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (f, 3) array_like of int
    fields : (k, n) array_like of float
        ``k`` scalar fields on the vertices.

    Returns
    -------
    (k, f, 3) float64
        ``grad u = sum_i u_i (N x e_i) / (2 A)`` with ``e_i`` the edge opposite vertex ``i``;
        zero on degenerate faces.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    u = np.asarray(fields, dtype=np.float64)
    return _apply_basis(u, f, _gradient_basis(v, f))


def _gradient_basis(v: NDArray[np.float64], f: NDArray[np.int64]) -> NDArray[np.float64]:
    """(3, f, 3): ``basis[i]`` the gradient of the hat function of each face's corner ``i``,
    ``(N x e_i) / (2 A)`` (zero on degenerate faces). Face by face, so the rows of a subset of
    faces are those of the whole mesh to the last bit."""
    p = v[f]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    dbl = np.linalg.norm(cross, axis=1)
    nrm = np.divide(cross, dbl[:, None], out=np.zeros_like(cross), where=dbl[:, None] > 0)
    basis = np.zeros((3, f.shape[0], 3))
    for i in range(3):
        edge = p[:, (i + 2) % 3] - p[:, (i + 1) % 3]
        np.divide(np.cross(nrm, edge), dbl[:, None], out=basis[i], where=dbl[:, None] > 0)
    return basis


def _apply_basis(u: NDArray[np.float64], f: NDArray[np.int64], basis: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, f, 3) gradients of the fields ``u`` (k, n) on faces ``f`` (f, 3) with their
    :func:`_gradient_basis` (3, f, 3)."""
    corner = [u[:, f[:, i]] for i in range(3)]  # (k, f) field values at each corner
    out = np.empty((u.shape[0], f.shape[0], 3))
    for c in range(3):  # one coordinate at a time: long inner loops, the same sums in the same order
        out[:, :, c] = corner[0] * basis[0][:, c] + corner[1] * basis[1][:, c] + corner[2] * basis[2][:, c]
    return out


def _unit(x: NDArray[np.float64]) -> NDArray[np.float64]:
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.divide(x, norm, out=np.zeros_like(x), where=norm > 1e-12)


def _disk_faces(fields: NDArray[np.float64], faces: NDArray[np.int64], keypoints: NDArray[np.int64],
                radius: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The (keypoint, face) pairs of the averaging disks, sorted by keypoint then face: the
    faces whose three corners lie within ``radius`` of the keypoint (``fields[a]`` at the
    corners), together with the faces around it.

    Sparse products with the vertex-face incidence: the vertices within the radius of each
    keypoint to the faces all of whose corners they are, and the faces around each keypoint
    (issue 13, fourth part: a scan of every face's corner distances per keypoint had cost
    0.1-0.2 s at 10k vertices).
    """
    k, n = fields.shape
    m = faces.shape[0]
    # vertex-face incidence (n, f), and how many corners of each face lie inside each disk
    incidence = sp.csr_matrix((np.ones(3 * m, dtype=np.int32), (faces.reshape(-1), np.repeat(np.arange(m), 3))),
                              shape=(n, m))
    a, vtx = np.nonzero(fields <= radius)
    inside = sp.csr_matrix((np.ones(a.size, dtype=np.int32), (a, vtx)), shape=(k, n))
    corners_inside = (inside @ incidence).tocoo()
    full = corners_inside.data == 3
    ring = incidence[keypoints].tocoo()  # the faces around each keypoint
    rows = np.concatenate([corners_inside.row[full], ring.row]).astype(np.int64)
    cols = np.concatenate([corners_inside.col[full], ring.col]).astype(np.int64)
    key = np.unique(rows * m + cols)  # sorted by keypoint, then face; each pair once
    return key // m, key % m


def keypoint_frames(vertices: ArrayLike, faces: ArrayLike, fields: ArrayLike, keypoints: ArrayLike,
                    radius: float = DISK_RADIUS) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Tangent directions towards every other keypoint, and the outward normal, at each keypoint.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Working mesh (unit area).
    faces : (f, 3) array_like of int
    fields : (k, n) array_like of float
        Geodesic distance field of each keypoint (row ``q`` is ``d_q`` on every vertex).
    keypoints : (k,) array_like of int
        Vertex of each keypoint, in the order of ``fields``.
    radius : float
        Geodesic radius of the averaging disk (:data:`DISK_RADIUS`).

    Returns
    -------
    directions : (k, k, 3) float64
        ``directions[p, q]`` the unit tangent direction at keypoint ``p`` towards keypoint
        ``q`` (zero for ``q == p`` or where it is undefined).
    normals : (k, 3) float64
        Outward unit normal at each keypoint.

    Raises
    ------
    OrientationError
        If the sizes disagree, a field is not finite, or the radius is not positive.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    d = np.asarray(fields, dtype=np.float64)
    kp = np.asarray(keypoints, dtype=np.int64).reshape(-1)
    k = kp.size
    if d.shape != (k, v.shape[0]):
        raise OrientationError(f"expected distance fields ({k}, {v.shape[0]}) for {k} keypoints, got {d.shape}")
    if not np.all(np.isfinite(d)):
        raise OrientationError("distance fields must be finite, got NaN or infinity: is the mesh connected?")
    if not (np.isfinite(radius) and radius > 0):
        raise OrientationError(f"radius must be a finite number > 0, got {radius!r}")
    if k and (kp.min() < 0 or kp.max() >= v.shape[0]):
        raise OrientationError(f"keypoint vertex ids must lie in [0, {v.shape[0]}), got {kp.min()}..{kp.max()}")
    sign = outward_sign(v, f)
    p = v[f]
    cross = sign * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # area-weighted, outward
    rows, cols = _disk_faces(d, f, kp, radius)  # (keypoint, disk face) pairs
    in_disk = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(k, f.shape[0]))
    area = np.linalg.norm(cross, axis=1)  # twice each face's area: the averaging weight
    normals = _unit(in_disk @ cross)
    total = np.maximum(in_disk @ area, 1e-300)
    # the area-weighted mean gradient of every field over a disk is linear in the fields:
    # sum over the disk's faces f and corners i of area_f basis_i[f] d[:, f_i]; gather those
    # weights per (disk, coordinate) and vertex, then one sparse product with the fields
    basis = _gradient_basis(v, f)  # (3, faces, 3)
    corner = np.repeat(cols, 3) * 3 + np.tile(np.arange(3), cols.size)  # (pair, corner i) -> face corner
    weight = (area[cols][:, None, None] * basis[:, cols].transpose(1, 0, 2)).reshape(-1, 3)  # (pairs*3, 3)
    w_rows = (3 * np.repeat(rows, 3))[:, None] + np.arange(3)[None, :]  # row 3 a + coordinate
    w_cols = np.broadcast_to(f.reshape(-1)[corner][:, None], w_rows.shape)
    weights = sp.csr_matrix((weight.reshape(-1), (w_rows.reshape(-1), w_cols.reshape(-1))), shape=(3 * k, v.shape[0]))
    g = (weights @ d.T).reshape(k, 3, k).transpose(0, 2, 1) / total[:, None, None]  # (k, k, 3)
    g = -(g - np.einsum("pqi,pi->pq", g, normals)[:, :, None] * normals[:, None, :])
    directions = _unit(g)
    directions[np.arange(k), np.arange(k)] = 0.0
    return directions, normals


def pair_orientation(directions: ArrayLike, normals: ArrayLike, ref: ArrayLike, a: ArrayLike,
                     b: ArrayLike) -> NDArray[np.float64]:
    """``o_ref(a, b) = n_ref . (g[ref, a] x g[ref, b])``, broadcast over the index arrays.

    Parameters
    ----------
    directions : (k, k, 3) array_like of float
        From :func:`keypoint_frames`.
    normals : (k, 3) array_like of float
    ref, a, b : array_like of int
        Keypoint indices, broadcast against each other.

    Returns
    -------
    float64 array of the broadcast shape, in [-1, 1].
    """
    g = np.asarray(directions, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    r, x, y = np.broadcast_arrays(np.asarray(ref, np.int64), np.asarray(a, np.int64), np.asarray(b, np.int64))
    return np.einsum("...i,...i->...", n[r], np.cross(g[r, x], g[r, y]))


def triple_orientation(directions: ArrayLike, normals: ArrayLike, x: ArrayLike, y: ArrayLike,
                       z: ArrayLike) -> NDArray[np.float64]:
    """``T(x, y, z) = (o_x(y, z) + o_y(z, x) + o_z(x, y)) / 3``, broadcast over the indices.

    Antisymmetric under swapping two of its arguments, invariant under a cyclic shift, 0 when
    two arguments coincide; the three views of one geodesic triangle share their sign, so the
    mean is steadier than any one of them.
    """
    return (pair_orientation(directions, normals, x, y, z) + pair_orientation(directions, normals, y, z, x)
            + pair_orientation(directions, normals, z, x, y)) / 3.0


def triple_table(directions: ArrayLike, normals: ArrayLike) -> NDArray[np.float64]:
    """Every triple orientation of k keypoints at once: ``table[x, y, z] = T(x, y, z)``.

    The same numbers as :func:`triple_orientation` (to rounding), as one batched product
    ``o_p(q, q') = g[p, q] . (g[p, q'] x n_p)`` and the mean of its three views at every
    ``x < y < z``, so that code that reads many triples (the consistency step, the IQP
    channels) pays one table instead of many small cross products. The other orderings of a
    triple are set from that one (:func:`symmetric_mean`), so the table is antisymmetric to
    the bit and a reader may take a triple's value from any ordering of it.

    Parameters
    ----------
    directions : (k, k, 3) array_like of float
        From :func:`keypoint_frames`.
    normals : (k, 3) array_like of float

    Returns
    -------
    (k, k, k) float64
        Antisymmetric under swapping any two indices, invariant under a cyclic shift (exactly);
        0 where an index repeats.
    """
    g = np.asarray(directions, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    o = np.matmul(g, np.cross(g, n[:, None, :]).transpose(0, 2, 1))  # (k, k, k): o[p, q, q']
    from . import consistency_compiled as compiled  # numba only where a table is made

    if o.ndim == 3 and o.shape[0] == o.shape[1] == o.shape[2] and compiled.available():
        return compiled.cyclic_mean(o)  # the same numbers in one pass (issue 13, fifth part)
    t = o + o.transpose(2, 0, 1)  # o_x(y, z) + o_y(z, x)
    t += o.transpose(1, 2, 0)  # + o_z(x, y)
    t /= 3.0
    return symmetric_mean(t)


def symmetric_mean(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """``t`` (k, k, k) made exactly antisymmetric from its entries at ``x < y < z``: those kept,
    their cyclic shifts equal to them, their transpositions their negation, 0 where an index
    repeats. (The three views' mean is antisymmetric only to rounding; a table that is so to the
    bit lets a reader take a triple's value from any of its orderings.)"""
    i = np.arange(t.shape[0])
    u = np.where((i[:, None, None] < i[None, :, None]) & (i[None, :, None] < i[None, None, :]), t, 0.0)
    u = u + u.transpose(1, 2, 0) + u.transpose(2, 0, 1)  # one nonzero term an entry: exact
    return u - u.transpose(0, 2, 1)


def orientation_channels(directions: ArrayLike, normals: ArrayLike, refs: ArrayLike,
                         items: ArrayLike) -> NDArray[np.float64]:
    """The IQP orientation channels: ``out[r, i, i'] = T(refs[r], items[i], items[i'])``.

    Parameters
    ----------
    directions : (k, k, 3) array_like of float
    normals : (k, 3) array_like of float
    refs : (r,) array_like of int
        Reference keypoints (matched anchors), in the same order on both shapes.
    items : (n,) array_like of int
        The keypoints being matched.

    Returns
    -------
    (r, n, n) float64
        Antisymmetric in the last two axes.
    """
    rf = np.asarray(refs, dtype=np.int64).reshape(-1)
    it = np.asarray(items, dtype=np.int64).reshape(-1)
    return triple_orientation(directions, normals, rf[:, None, None], it[None, :, None], it[None, None, :])


MAP_NEIGHBOURS = 8
"""Neighbouring samples per sample in :func:`map_orientation` (28 triangles each): with the
refiner's 2,000 evenly spread samples of a unit-area shape, 8 neighbours reach about 0.05 x
sqrt(area), wide enough that the images of a triangle rarely coincide and small enough to stay
inside a leg or a finger."""


def sample_triangles(points: ArrayLike, normals: ArrayLike, samples: ArrayLike,
                     n_neighbours: int = MAP_NEIGHBOURS) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The source side of :func:`map_orientation`, which does not depend on the map: each
    sample's nearest samples and the signed areas of the triangles they make with it.

    Parameters
    ----------
    points : (n, 3) array_like of float
    normals : (n, 3) array_like of float
        Outward unit normals.
    samples : (s,) array_like of int
        At least 3 vertices.
    n_neighbours : int
        Neighbouring samples per sample (>= 2).

    Returns
    -------
    neighbours : (s, k) int64
        Positions in ``samples`` of each sample's ``k = min(n_neighbours, s - 1)`` nearest
        other samples (3-D).
    areas : (s, k (k - 1) / 2) float64
        Signed areas against the normal at the sample, one per pair of neighbours.
    """
    from scipy.spatial import cKDTree

    x = np.asarray(points, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    smp = np.asarray(samples, dtype=np.int64).reshape(-1)
    if smp.size < 3:
        raise OrientationError(f"at least 3 samples are needed, got {smp.size}")
    k = int(min(max(n_neighbours, 2), smp.size - 1))
    _, neigh = cKDTree(x[smp]).query(x[smp], k=k + 1)
    neigh = np.asarray(neigh, dtype=np.int64)[:, 1:]                  # (s, k), itself left out
    return neigh, _signed_areas(x, n, smp, smp[neigh])


def _signed_areas(points: NDArray[np.float64], normals: NDArray[np.float64], centre: NDArray[np.int64],
                  ring: NDArray[np.int64]) -> NDArray[np.float64]:
    """(s, pairs): signed areas of the triangles (centre, ring[p], ring[q]), p < q, against the
    normal at the centre."""
    iu, ju = np.triu_indices(ring.shape[1], 1)
    d = points[ring] - points[centre][:, None, :]                     # (s, k, 3)
    cross = np.cross(d[:, iu], d[:, ju])                              # (s, pairs, 3)
    return np.einsum("spi,si->sp", cross, normals[centre])


def map_orientation(source_points: ArrayLike, source_normals: ArrayLike, target_points: ArrayLike,
                    target_normals: ArrayLike, samples: ArrayLike, images: ArrayLike,
                    n_neighbours: int = MAP_NEIGHBOURS, *,
                    source_side: tuple[NDArray[np.int64], NDArray[np.float64]] | None = None) -> NDArray[np.float64]:
    """How much a point-to-point map keeps the surface's orientation around each sample.

    For a sample ``s`` and two of its nearest samples ``p, q`` (3-D neighbours among the
    samples), the signed area of the triangle (s, p, q) against the outward normal at ``s`` is
    compared with that of the images (T s, T p, T q) against the outward normal at ``T s``.
    An isometric deformation keeps both signs equal; a map that sends a region onto its mirror
    twin (a left leg onto the right one) flips them. The score is

        o(s) = sum_{p, q} A(s, p, q) A'(s, p, q) / sum_{p, q} |A(s, p, q)| |A'(s, p, q)|

    in [-1, 1] (+1: orientation kept; -1: reversed; 0 when every image triangle collapses).

    Parameters
    ----------
    source_points : (na, 3) array_like of float
    source_normals : (na, 3) array_like of float
        Outward unit normals of the source.
    target_points : (nb, 3) array_like of float
    target_normals : (nb, 3) array_like of float
        Outward unit normals of the target.
    samples : (s,) array_like of int
        Source vertices to score (at least 3).
    images : (s,) array_like of int
        Their target vertices under the map.
    n_neighbours : int
        Neighbouring samples per sample (>= 2).
    source_side : tuple, optional
        :func:`sample_triangles` of the same samples, to score several maps of them without
        recomputing it (``n_neighbours`` is then read from it).

    Returns
    -------
    (s,) float64
    """
    xb = np.asarray(target_points, dtype=np.float64)
    nb = np.asarray(target_normals, dtype=np.float64)
    smp = np.asarray(samples, dtype=np.int64).reshape(-1)
    img = np.asarray(images, dtype=np.int64).reshape(-1)
    if smp.size != img.size or smp.size < 3:
        raise OrientationError(f"samples and images must have one equal length >= 3, got {smp.size} and {img.size}")
    neigh, a_src = source_side if source_side is not None else sample_triangles(source_points, source_normals,
                                                                              smp, n_neighbours)
    if neigh.shape[0] != smp.size:
        raise OrientationError(f"source_side is for {neigh.shape[0]} samples, got {smp.size}")
    a_tgt = _signed_areas(xb, nb, img, img[neigh])
    den = np.sum(np.abs(a_src * a_tgt), axis=1)
    num = np.sum(a_src * a_tgt, axis=1)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)
