"""Issue 13 (fourth part): the faster preparation code gives the old answers, to the last bit.

Each test keeps the formulation the code had before (``_old_*`` below, copied from the commit
before the change) and compares it with the new one on random and messy meshes: shuffled,
flipped, with duplicated vertices and faces, non-manifold edges and vertices, several
components. Equality is exact (``np.array_equal``), not approximate: the preparation's outputs
(keypoints, geodesics, tree) must not move; the orientation frames' directions alone are summed
in another order now and agree to 1e-11 (measured: 3e-13).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import data_path, icosphere

from hiercorr import Mesh
from hiercorr.mesh import edge_keys, merge_duplicate_vertices, unique_rows
from hiercorr.meshfiles import read_mesh
from hiercorr.orientation import _unit, face_gradients, keypoint_frames, outward_sign
from hiercorr.plugins import harris3d
from hiercorr.plugins.geodesics import heat_distances
from hiercorr.preprocess import clean_mesh
from hiercorr.repair import _corner_components, _orient, _overshared_edges, make_manifold
from hiercorr.rings import adaptive_rings, ring_matrix

# ---------------------------------------------------------------------------------------------
# meshes
# ---------------------------------------------------------------------------------------------


def _shuffled(mesh: Mesh, seed: int, flip: float = 0.0, noise: float = 0.01) -> Mesh:
    """``mesh`` with its vertices renumbered, jittered, faces reordered and some flipped."""
    rng = np.random.default_rng(seed)
    n = mesh.n_vertices
    perm = rng.permutation(n)
    inv = np.empty(n, dtype=np.int64)
    inv[perm] = np.arange(n)
    v = np.asarray(mesh.vertices)[perm] * (1.0 + noise * rng.standard_normal((n, 1)))
    f = inv[np.asarray(mesh.faces)][rng.permutation(mesh.n_faces)]
    flipped = rng.random(f.shape[0]) < flip
    f[flipped] = f[flipped][:, [0, 2, 1]]
    return Mesh(v, f)


def _messy(seed: int) -> Mesh:
    """A scan-like mesh: duplicated vertices and faces, a degenerate face, a fin on an edge
    (non-manifold edge), a bow tie (non-manifold vertex), an extra component, flipped faces."""
    base = _shuffled(icosphere(2), seed, flip=0.1)
    v, f = np.asarray(base.vertices), np.asarray(base.faces)
    n = v.shape[0]
    rng = np.random.default_rng(seed)
    extra_v = np.vstack([v[:7],                                    # exact duplicates
                         [[3.0, 0, 0], [3.0, 1, 0], [3.0, 0, 1]],  # a separate triangle
                         [[0.0, 0, 2.0]],                          # the fin's tip
                         [[0.0, 2.0, 0], [0.3, 2.0, 0.2]]])        # a bow tie at vertex f[3, 0]
    fin = [f[0, 0], f[0, 1], n + 10]
    bow = [f[3, 0], n + 11, n + 12]
    extra_f = np.vstack([f[rng.choice(f.shape[0], 5)], [[n + 7, n + 8, n + 9]], [fin], [bow],
                         [[f[1, 0], f[1, 0], f[1, 1]]]])
    f = np.vstack([f, extra_f])
    some = rng.choice(f.shape[0], 12, replace=False)
    f[some] = np.where(f[some] < 7, f[some] + n, f[some])  # faces on the duplicated vertices
    return Mesh(np.vstack([v, extra_v]), f)


MESHES = [icosphere(3), _shuffled(icosphere(3), 1, flip=0.3), _messy(2), _messy(3)]


# ---------------------------------------------------------------------------------------------
# mesh.py: unique rows, edges, components
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(40))
def test_unique_rows_is_numpy_unique_axis_0(seed):
    rng = np.random.default_rng(seed)
    r, c = int(rng.integers(1, 60)), int(rng.integers(1, 4))
    kind = seed % 4
    if kind == 0:
        rows = rng.integers(-3, 4, size=(r, c))
    elif kind == 1:  # a range too wide for one packed key: the lexsort path
        rows = rng.integers(0, 3, size=(r, c)) * (2 ** 61) + rng.integers(0, 2, size=(r, c))
    elif kind == 2:
        rows = rng.choice([-0.0, 0.0, 1.5, -2.25, 1e-300, np.inf], size=(r, c))
    else:
        rows = rng.integers(0, 5, size=(r, c)).astype(np.uint8)
    _, first, inverse, counts = np.unique(rows, axis=0, return_index=True, return_inverse=True,
                                          return_counts=True)
    got = unique_rows(rows)
    assert np.array_equal(got[0], first)
    assert np.array_equal(got[1], inverse.reshape(-1))
    assert np.array_equal(got[2], counts)


@pytest.mark.parametrize("rows", [
    np.array([[2 ** 64 - 1, 3], [2 ** 64 - 1, 3], [0, 1]], dtype=np.uint64),  # beyond int64
    np.array([[-2 ** 62, 5], [2 ** 62, 5], [-2 ** 62, 5]]),  # a range too wide to pack
    np.array([[-128, 127], [127, -128], [-128, 127]], dtype=np.int8),  # narrow: no wrap-around
    np.array([[250, 3], [7, 3], [250, 3]], dtype=np.uint8),
])
def test_unique_rows_at_the_ends_of_integer_ranges(rows):
    _, first, inverse, counts = np.unique(rows, axis=0, return_index=True, return_inverse=True, return_counts=True)
    got = unique_rows(rows)
    assert np.array_equal(got[0], first) and np.array_equal(got[1], inverse.reshape(-1))
    assert np.array_equal(got[2], counts)


def test_unique_rows_of_nothing():
    first, inverse, counts = unique_rows(np.zeros((0, 3), dtype=np.int64))
    assert first.size == inverse.size == counts.size == 0


@pytest.mark.parametrize("mesh", MESHES)
def test_edges_and_face_counts_as_before(mesh):
    f = np.asarray(mesh.faces)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    e = e[e[:, 0] != e[:, 1]]
    old, counts = np.unique(e, axis=0, return_counts=True)
    assert np.array_equal(mesh.edges, old)
    assert np.array_equal(mesh.edge_face_counts, counts)
    key, real = edge_keys(f, mesh.n_vertices)
    assert np.array_equal(np.sort(key[real]), np.sort(e[:, 0] * mesh.n_vertices + e[:, 1]))


@pytest.mark.parametrize("mesh", MESHES)
def test_components_without_the_adjacency_as_with_it(mesh):
    fresh = Mesh(mesh.vertices, mesh.faces)
    assert "adjacency" not in fresh.__dict__
    labels = fresh.components  # from the faces
    again = Mesh(mesh.vertices, mesh.faces)
    again.adjacency  # noqa: B018 - build the adjacency first: the old path
    assert np.array_equal(labels, again.components)


# ---------------------------------------------------------------------------------------------
# preprocess.py
# ---------------------------------------------------------------------------------------------


def _old_merge_duplicate_vertices(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return first[order], rank[inverse]


@pytest.mark.parametrize("mesh", MESHES)
def test_merge_duplicate_vertices_as_np_unique_does(mesh):
    for got, want in zip(merge_duplicate_vertices(mesh.vertices), _old_merge_duplicate_vertices(mesh.vertices)):
        assert np.array_equal(got, want)


def _old_clean_faces(faces: np.ndarray) -> np.ndarray:
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    return first


@pytest.mark.parametrize("mesh", MESHES)
def test_clean_mesh_duplicate_faces_as_before(mesh):
    f = np.asarray(mesh.faces)
    assert np.array_equal(unique_rows(np.sort(f, axis=1))[0], _old_clean_faces(f))
    out = clean_mesh(mesh)
    assert out.mesh.n_faces == np.unique(np.sort(out.mesh.faces, axis=1), axis=0).shape[0]


# ---------------------------------------------------------------------------------------------
# repair.py (the old formulations: np.unique(axis=0) and lexsort on (low, high) rows)
# ---------------------------------------------------------------------------------------------


def _old_overshared_edges(faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(faces.shape[0]), 3)
    _, inv, counts = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    return inv.reshape(-1), owner, counts


def _old_corner_components(faces):
    m = faces.shape[0]
    corner = np.arange(3 * m).reshape(m, 3)
    rows = []
    for k in range(3):
        a, b = faces[:, k], faces[:, (k + 1) % 3]
        key = np.sort(np.column_stack([a, b]), axis=1)
        order = np.lexsort((key[:, 1], key[:, 0]))
        rows.append((key[order], corner[order, k], corner[order, (k + 1) % 3], a[order]))
    keys = np.concatenate([r[0] for r in rows])
    ca = np.concatenate([r[1] for r in rows])
    cb = np.concatenate([r[2] for r in rows])
    va = np.concatenate([r[3] for r in rows])
    order = np.lexsort((keys[:, 1], keys[:, 0]))
    keys, ca, cb, va = keys[order], ca[order], cb[order], va[order]
    i = np.flatnonzero(np.all(keys[1:] == keys[:-1], axis=1))
    a_first, a_second = va[i] == keys[i, 0], va[i + 1] == keys[i, 0]
    r = np.concatenate([np.where(a_first, ca[i], cb[i]), np.where(a_first, cb[i], ca[i])])
    c = np.concatenate([np.where(a_second, ca[i + 1], cb[i + 1]), np.where(a_second, cb[i + 1], ca[i + 1])])
    g = sp.coo_matrix((np.ones(r.size), (r, c)), shape=(3 * m, 3 * m))
    return sp.csgraph.connected_components(g, directed=False)


def _old_orient(faces):
    m = faces.shape[0]
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    owner = np.tile(np.arange(m), 3)
    key = np.sort(directed, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, directed, owner = key[order], directed[order], owner[order]
    same = np.flatnonzero(np.all(key[1:] == key[:-1], axis=1))
    f1, f2 = owner[same], owner[same + 1]
    agree = directed[same, 0] != directed[same + 1, 0]
    flip_needed = np.zeros(m, dtype=bool)
    seen = np.zeros(m, dtype=bool)
    adj = sp.coo_matrix((np.where(agree, 1, 2), (f1, f2)), shape=(m, m))
    adj = (adj + adj.T).tocsr()
    for start in range(m):
        if seen[start]:
            continue
        seen[start] = True
        stack, component = [start], [start]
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
        if 2 * flip_needed[comp].sum() > comp.size:
            flip_needed[comp] = ~flip_needed[comp]
    out = faces.copy()
    out[flip_needed] = out[flip_needed][:, [0, 2, 1]]
    return out, int(flip_needed.sum())


@pytest.mark.parametrize("mesh", MESHES)
def test_repair_steps_as_before(mesh):
    f = np.asarray(mesh.faces)
    for got, want in zip(_overshared_edges(f), _old_overshared_edges(f)):
        assert np.array_equal(got, want)
    n_new, lab_new = _corner_components(f)
    n_old, lab_old = _old_corner_components(f)
    assert n_new == n_old and np.array_equal(lab_new, lab_old)
    out_new, k_new = _orient(f)
    out_old, k_old = _old_orient(f)
    assert k_new == k_old and np.array_equal(out_new, out_old)


def test_orient_fast_path_only_when_nothing_flips():
    sphere = icosphere(2)
    f = np.asarray(sphere.faces)
    assert _orient(f)[1] == 0
    g = f.copy()
    g[[0, 5]] = g[[0, 5]][:, [0, 2, 1]]
    out, flipped = _orient(g)
    assert flipped == 2 and np.array_equal(out, f)


@pytest.mark.parametrize("mesh", MESHES[2:])
def test_make_manifold_reports_the_messy_meshes(mesh):
    fixed = make_manifold(clean_mesh(mesh).mesh)
    assert fixed.report["overshared_faces_dropped"] >= 1 and fixed.report["vertices_split"] >= 1
    assert _old_orient(np.asarray(fixed.mesh.faces))[1] == 0


# ---------------------------------------------------------------------------------------------
# rings.py and Harris 3D: sums per contiguous column == the old (nnz, c) reduceat
# ---------------------------------------------------------------------------------------------


def _old_row_sums(values, indptr):
    counts = np.diff(indptr)
    out = np.zeros((counts.size,) + values.shape[1:])
    nonempty = counts > 0
    out[nonempty] = np.add.reduceat(values, indptr[:-1][nonempty], axis=0)
    return out


def _old_row_max_distance(nbhd, rows, vertices):
    counts = np.diff(nbhd.indptr)
    owner = np.repeat(rows, counts)
    d = np.linalg.norm(vertices[nbhd.indices] - vertices[owner], axis=1)
    out = np.zeros(rows.size)
    nonempty = counts > 0
    out[nonempty] = np.maximum.reduceat(d, nbhd.indptr[:-1][nonempty])
    return out


def _old_adaptive_rings(mesh, radius, min_rings, max_rings):
    n = mesh.n_vertices
    one = ring_matrix(mesh).astype(np.int32)
    n_rings = np.zeros(n, dtype=np.int64)
    blocks, block_rows = [], []
    active = np.arange(n, dtype=np.int64)
    current, prev_nnz = one, np.ones(n, dtype=np.int64)
    for k in range(1, max_rings + 1):
        counts = np.diff(current.indptr)
        reach = _old_row_max_distance(current, active, mesh.vertices)
        stalled = counts == prev_nnz
        done = ((reach >= radius) | stalled) & (k >= min_rings) if k < max_rings else np.ones(active.size, bool)
        if done.any():
            blocks.append(current[np.flatnonzero(done)])
            block_rows.append(active[done])
            n_rings[active[done]] = k
        keep = np.flatnonzero(~done)
        if keep.size == 0:
            break
        prev_nnz = counts[keep]
        current = ((current[keep] @ one) != 0).astype(np.int32).tocsr()
        active = active[keep]
    rows = np.concatenate(block_rows)
    stacked = sp.vstack(blocks, format="csr")
    perm = np.empty(n, dtype=np.int64)
    perm[rows] = np.arange(n)
    nbhd = (stacked[perm] != 0).tocsr()
    nbhd.sort_indices()
    return nbhd, n_rings


def _old_local_frames(vertices, normals, nbhd):
    counts = np.maximum(np.diff(nbhd.indptr), 1).astype(np.float64)
    p = vertices[nbhd.indices]
    mean = _old_row_sums(p, nbhd.indptr) / counts[:, None]
    owner = np.repeat(np.arange(vertices.shape[0]), np.diff(nbhd.indptr))
    d = p - mean[owner]
    cov = _old_row_sums(d[:, :, None] * d[:, None, :], nbhd.indptr) / counts[:, None, None]
    _, vec = np.linalg.eigh(cov)
    z = vec[:, :, 0]
    z[np.einsum("ij,ij->i", z, normals) < 0] *= -1.0
    x = vec[:, :, 2]
    return np.stack([x, np.cross(z, x), z], axis=1)


def _old_fit_quadrics(vertices, frames, nbhd, scale):
    n = vertices.shape[0]
    counts = np.diff(nbhd.indptr)
    owner = np.repeat(np.arange(n), counts)
    rel = (vertices[nbhd.indices] - vertices[owner]) / scale
    q = np.einsum("eij,ej->ei", frames[owner], rel)
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    basis = np.stack([0.5 * x * x, x * y, 0.5 * y * y, x, y, np.ones_like(x)], axis=1)
    pairs = [(i, j) for i in range(6) for j in range(i, 6)]
    sums = _old_row_sums(np.stack([basis[:, i] * basis[:, j] for i, j in pairs], axis=1), nbhd.indptr)
    ata = np.empty((n, 6, 6))
    for col, (i, j) in enumerate(pairs):
        ata[:, i, j] = ata[:, j, i] = sums[:, col]
    atb = _old_row_sums(basis * z[:, None], nbhd.indptr)
    valid = counts >= 6
    diag = np.einsum("nii->ni", ata)
    diag += 1e-12 * diag + 1e-300
    coeffs = np.zeros((n, 6))
    if valid.any():
        coeffs[valid] = np.linalg.solve(ata[valid], atb[valid][:, :, None])[:, :, 0]
    return coeffs, valid


@pytest.mark.parametrize("seed", range(5))
def test_segment_sums_per_column_as_the_2d_reduceat(seed):
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 200, size=300)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    values = rng.standard_normal((int(indptr[-1]), 3, 2)) * 10.0 ** rng.integers(-6, 6, size=(int(indptr[-1]), 1, 1))
    flat, want = values.reshape(values.shape[0], -1), _old_row_sums(values, indptr).reshape(counts.size, -1)
    for c in range(flat.shape[1]):  # what local_frames and fit_quadrics sum: one strided column at a time
        assert np.array_equal(harris3d._segment_sum(flat[:, c], indptr), want[:, c])


@pytest.mark.parametrize("mesh", MESHES)
@pytest.mark.parametrize(("fraction", "min_rings", "max_rings"), [(0.01, 2, 10), (0.05, 1, 4), (0.3, 1, 3)])
def test_adaptive_rings_as_before(mesh, fraction, min_rings, max_rings):
    radius = fraction * harris3d.principal_bbox_diagonal(mesh.vertices)
    new, k_new = adaptive_rings(mesh, radius, min_rings=min_rings, max_rings=max_rings)
    old, k_old = _old_adaptive_rings(mesh, radius, min_rings, max_rings)
    assert np.array_equal(k_new, k_old)
    assert new.dtype == old.dtype and np.array_equal(new.indptr, old.indptr)
    assert np.array_equal(new.indices, old.indices) and np.array_equal(new.data, old.data)


@pytest.mark.parametrize("mesh", MESHES)
def test_harris_pieces_as_before(mesh):
    radius = 0.03 * harris3d.principal_bbox_diagonal(mesh.vertices)
    nbhd, _ = adaptive_rings(mesh, radius, min_rings=2, max_rings=10)
    frames = harris3d.local_frames(mesh.vertices, mesh.vertex_normals, nbhd)
    assert np.array_equal(frames, _old_local_frames(mesh.vertices, mesh.vertex_normals, nbhd))
    coeffs, valid = harris3d.fit_quadrics(mesh.vertices, frames, nbhd, radius)
    old_coeffs, old_valid = _old_fit_quadrics(mesh.vertices, frames, nbhd, radius)
    assert np.array_equal(coeffs, old_coeffs) and np.array_equal(valid, old_valid)
    rank = harris3d.vertex_order(harris3d.harris_from_quadrics(coeffs, 0.04), mesh.vertices)
    ring = ring_matrix(mesh)
    owner = np.repeat(np.arange(rank.size), np.diff(ring.indptr))
    higher = (rank[ring.indices] > rank[owner]).astype(np.float64)
    assert np.array_equal(harris3d.local_maxima(rank, ring), _old_row_sums(higher, ring.indptr) == 0)


# ---------------------------------------------------------------------------------------------
# orientation.py: the frames as the per-keypoint loop over every face made them (to rounding)
# ---------------------------------------------------------------------------------------------


def _old_face_gradients(v, f, u):
    p = v[f]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    dbl = np.linalg.norm(cross, axis=1)
    nrm = np.divide(cross, dbl[:, None], out=np.zeros_like(cross), where=dbl[:, None] > 0)
    out = np.zeros((u.shape[0], f.shape[0], 3))
    for i in range(3):
        edge = p[:, (i + 2) % 3] - p[:, (i + 1) % 3]
        basis = np.divide(np.cross(nrm, edge), dbl[:, None], out=np.zeros_like(edge), where=dbl[:, None] > 0)
        out += u[:, f[:, i]][:, :, None] * basis[None]
    return out


def _old_keypoint_frames(v, f, d, kp, radius):
    sign = outward_sign(v, f)
    p = v[f]
    cross = sign * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    k = kp.size
    directions, normals = np.zeros((k, k, 3)), np.zeros((k, 3))
    for a in range(k):
        near = d[a][f].max(axis=1) <= radius
        near |= (f == kp[a]).any(axis=1)
        fa = np.flatnonzero(near)
        w = np.linalg.norm(cross[fa], axis=1)
        n = _unit(cross[fa].sum(axis=0))
        g = _old_face_gradients(v, f[fa], d)
        g = np.einsum("kfi,f->ki", g, w) / max(float(w.sum()), 1e-300)
        g = -(g - (g @ n)[:, None] * n[None, :])
        directions[a] = _unit(g)
        directions[a, a] = 0.0
        normals[a] = n
    return directions, normals


def _assert_frames_equal(new, old):
    """Directions equal to rounding (the disk means are now one sparse product over vertex
    weights, the same sums in another order: 3e-13 at most on TOSCA/topkids shapes, where a
    gradient is nearly zero), normals to the last bit, and the same directions left at zero."""
    np.testing.assert_allclose(new[0], old[0], rtol=0, atol=1e-11)
    assert np.array_equal(new[0] == 0, old[0] == 0)
    np.testing.assert_allclose(new[1], old[1], rtol=0, atol=1e-15)


@pytest.mark.parametrize("mesh", MESHES[:2])
def test_face_gradients_as_before(mesh):
    rng = np.random.default_rng(0)
    u = rng.standard_normal((4, mesh.n_vertices))
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    degenerate = np.vstack([f, [[0, 0, 1]]])  # a zero-area face gets zero gradients
    assert np.array_equal(face_gradients(v, degenerate, u), _old_face_gradients(v, degenerate, u))


@pytest.mark.parametrize("radius", [0.02, 0.3, 1.0])
def test_keypoint_frames_as_before(radius):
    mesh = _shuffled(icosphere(3), 4)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    kp = np.random.default_rng(1).choice(mesh.n_vertices, 12, replace=False)
    d = heat_distances(mesh, kp)
    new = keypoint_frames(v, f, d, kp, radius=radius)
    old = _old_keypoint_frames(v, f, d, kp, radius)
    _assert_frames_equal(new, old)


def test_real_shape_as_before():
    """wolf0 (4,344 vertices): rings, Harris pieces and frames equal the old code's."""
    mesh = read_mesh(data_path("meshes", "tosca", "wolf0.off"))
    radius = 0.01 * harris3d.principal_bbox_diagonal(mesh.vertices)
    nbhd, k_rings = adaptive_rings(mesh, radius, min_rings=2, max_rings=10)
    old, old_k = _old_adaptive_rings(mesh, radius, 2, 10)
    assert np.array_equal(k_rings, old_k) and np.array_equal(nbhd.indices, old.indices)
    frames = harris3d.local_frames(mesh.vertices, mesh.vertex_normals, nbhd)
    assert np.array_equal(frames, _old_local_frames(mesh.vertices, mesh.vertex_normals, nbhd))
    assert np.array_equal(harris3d.fit_quadrics(mesh.vertices, frames, nbhd, radius)[0],
                          _old_fit_quadrics(mesh.vertices, frames, nbhd, radius)[0])
    kp = harris3d.Harris3D().detect(mesh).indices[:30]
    unit = Mesh(np.asarray(mesh.vertices) / np.sqrt(mesh.area), mesh.faces)
    d = heat_distances(unit, kp)
    new = keypoint_frames(unit.vertices, unit.faces, d, kp)
    want = _old_keypoint_frames(np.asarray(unit.vertices), np.asarray(unit.faces), d, kp, 0.04)
    _assert_frames_equal(new, want)


@pytest.mark.parametrize("mesh", MESHES)
def test_vertex_normals_as_with_add_at(mesh):
    acc = np.zeros((mesh.n_vertices, 3))
    for k in range(3):
        np.add.at(acc, mesh.faces[:, k], mesh._face_cross)
    norm = np.linalg.norm(acc, axis=1, keepdims=True)
    assert np.array_equal(mesh.vertex_normals, np.divide(acc, norm, out=np.zeros_like(acc), where=norm > 0))


def test_geodesics_of_one_component_as_of_the_same_beside_another():
    """The one-component shortcut (no sub-mesh) gives what the per-component path gives."""
    sphere = _shuffled(icosphere(2), 5)
    n = sphere.n_vertices
    two = Mesh(np.vstack([sphere.vertices, [[5.0, 0, 0], [5.0, 1, 0], [5.0, 0, 1]]]),
               np.vstack([sphere.faces, [[n, n + 1, n + 2]]]))
    src = np.array([0, 7, 33])
    one = heat_distances(sphere, src)
    both = heat_distances(two, src)
    assert np.array_equal(one, both[:, :n]) and np.all(np.isinf(both[:, n:]))
