"""A procedural demo pair that ships with hiercorr: no files, no licence questions.

The figure is an articulated, roughly humanoid body (torso, neck, head with a nose, two arms,
two legs with feet, and a tail), defined as the zero level set of a smooth union of tapered
capsules. It is meshed with Open3D's flying-edges isosurface extraction on a narrow-band grid
and simplified by quadric decimation. The nose, the feet and the tail break the front/back
symmetry; the left/right mirror symmetry is kept (``symmetry`` gives it).

The posed twin moves the *same* vertices by linear blend skinning (the limbs, the head and the
tail bend at their joints), so the ground-truth map is exact; then the twin's vertex ids are
shuffled with the seed so that the ground truth is not the identity.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from hiercorr._arrays import readonly, set_frozen
from hiercorr.errors import InvalidMeshError
from hiercorr.fileio import check_writable
from hiercorr.mapfiles import write_vertex_map
from hiercorr.mesh import Mesh
from hiercorr.meshfiles import write_mesh
from hiercorr.params import check_int
from hiercorr.preprocess import clean_mesh, largest_component

__all__ = ["DemoPair", "demo_pair", "demo_pair_files", "figure_field", "pose_vertices", "skinning_weights"]

log = logging.getLogger(__name__)

# -- the figure: tapered capsules (start, end, start radius, end radius), y up, z forward ----
_BODY: list[tuple[tuple[float, float, float], tuple[float, float, float], float, float]] = [
    ((0.0, 0.05, 0.0), (0.0, 0.62, 0.0), 0.22, 0.20),     # 0 torso
    ((0.0, 0.70, 0.0), (0.0, 0.90, 0.0), 0.08, 0.08),     # 1 neck
    ((0.0, 1.02, 0.0), (0.0, 1.04, 0.02), 0.17, 0.16),    # 2 head
    ((0.0, 1.00, 0.12), (0.0, 0.98, 0.20), 0.05, 0.035),  # 3 nose
    ((0.0, 0.05, -0.18), (0.0, -0.15, -0.50), 0.05, 0.04),  # 4 tail root
    ((0.0, -0.15, -0.50), (0.0, 0.10, -0.75), 0.04, 0.03),  # 5 tail tip
]
_LIMBS: list[tuple[tuple[float, float, float], tuple[float, float, float], float, float]] = [
    ((0.26, 0.60, 0.0), (0.60, 0.45, 0.0), 0.075, 0.065),  # upper arm
    ((0.60, 0.45, 0.0), (0.92, 0.32, 0.0), 0.065, 0.050),  # forearm
    ((0.12, 0.00, 0.0), (0.15, -0.45, 0.0), 0.10, 0.08),   # thigh
    ((0.15, -0.45, 0.0), (0.17, -0.90, 0.0), 0.08, 0.06),  # shin
    ((0.17, -0.92, 0.0), (0.17, -0.94, 0.14), 0.06, 0.05),  # foot
]


def _capsules() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                         NDArray[np.float64]]:
    """The figure's capsules: starts (c, 3), ends (c, 3), start radii (c,), end radii (c,).

    Order: the 6 body capsules, then the 5 limb capsules of the left side (x > 0), then the
    same 5 mirrored (x < 0).
    """
    caps: list[tuple[tuple[float, ...], tuple[float, ...], float, float]] = list(_BODY)
    for sign in (1.0, -1.0):
        for a, b, ra, rb in _LIMBS:
            caps.append(((sign * a[0], a[1], a[2]), (sign * b[0], b[1], b[2]), ra, rb))
    ends_a = np.array([c[0] for c in caps], dtype=np.float64)
    ends_b = np.array([c[1] for c in caps], dtype=np.float64)
    radii_a = np.array([c[2] for c in caps], dtype=np.float64)
    radii_b = np.array([c[3] for c in caps], dtype=np.float64)
    return ends_a, ends_b, radii_a, radii_b


def _segment_distances(points: NDArray[np.floating], a: NDArray[np.float64],
                       b: NDArray[np.float64]) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """Distance of each point to each segment and the segment parameter of the closest point.

    Parameters
    ----------
    points : (p, 3) float
    a, b : (c, 3) float64
        Segment ends.

    Returns
    -------
    dist, t : (c, p) float
    """
    dt = points.dtype
    dist = np.empty((a.shape[0], points.shape[0]), dtype=dt)
    tpar = np.empty_like(dist)
    for i in range(a.shape[0]):  # loop over the ~16 capsules, vectorised over the points
        ab = (b[i] - a[i]).astype(dt)
        rel = points - a[i].astype(dt)
        t = np.clip(rel @ ab / (ab @ ab), 0.0, 1.0)
        dist[i] = np.linalg.norm(rel - t[:, None] * ab, axis=1)
        tpar[i] = t
    return dist, tpar


def figure_field(points: NDArray[np.floating], smoothness: float = 0.04) -> NDArray[np.floating]:
    """Implicit function of the demo figure: negative inside, zero on the surface.

    A smooth minimum (log-sum-exp with width ``smoothness``) of the signed distances to the
    tapered capsules; about a signed distance near the surface (gradient norm close to 1).

    Parameters
    ----------
    points : (p, 3) float32 or float64
    smoothness : float
        Blend width of the smooth union, in figure units (the figure is about 2.2 tall).

    Returns
    -------
    (p,) float, same dtype as ``points``
    """
    a, b, ra, rb = _capsules()
    dist, t = _segment_distances(points, a, b)
    d = dist - (ra[:, None] + t * (rb - ra)[:, None]).astype(points.dtype)
    m = d.min(axis=0)
    return m - smoothness * np.log(np.exp(-(d - m) / smoothness).sum(axis=0))


def _narrow_band_volume(h: float, lo: NDArray[np.float64], shape: tuple[int, int, int],
                        coarse_step: int = 3) -> NDArray[np.float32]:
    """The figure field on a regular grid, exact only near the surface.

    The field is evaluated on a grid ``coarse_step`` times coarser; fine samples whose coarse
    neighbour is within ``coarse_step * h * 1.8`` of the surface are evaluated exactly, the
    others keep the coarse value (same sign, since the field is about 1-Lipschitz).

    Returns
    -------
    (nz, ny, nx) float32
        ``vol[k, j, i]`` is the field at ``lo + h * (i, j, k)``.
    """
    nx, ny, nz = shape
    axes = [lo[k] + h * np.arange(n) for k, n in enumerate((nx, ny, nz))]
    cax = [ax[::coarse_step] for ax in axes]
    cz, cy, cx = np.meshgrid(cax[2], cax[1], cax[0], indexing="ij")
    cpts = np.column_stack([cx.ravel(), cy.ravel(), cz.ravel()]).astype(np.float32)
    coarse = figure_field(cpts).reshape(cz.shape)
    iz, iy, ix = (np.arange(n) // coarse_step for n in (nz, ny, nx))
    vol = coarse[np.ix_(iz, iy, ix)].astype(np.float32)
    band = np.abs(vol) < coarse_step * h * 1.8
    kz, ky, kx = np.nonzero(band)
    fine = np.column_stack([axes[0][kx], axes[1][ky], axes[2][kz]]).astype(np.float32)
    vol[band] = figure_field(fine)
    return vol


def _figure_mesh(n_vertices: int) -> Mesh:
    """Mesh the figure's zero level set with about ``n_vertices`` vertices."""
    import open3d as o3d

    area = 3.59  # surface area of the figure, measured on a fine mesh
    # flying edges gives about 0.55 * area / h^2 vertices; aim at twice the target, then decimate
    h = float(np.sqrt(0.55 * area / (2.0 * n_vertices)))
    lo = np.array([-1.05, -1.05, -0.90])
    hi = np.array([1.05, 1.25, 0.35])
    shape = tuple(int(s) for s in np.ceil((hi - lo) / h).astype(int) + 1)
    vol = _narrow_band_volume(h, lo, shape)  # type: ignore[arg-type]
    iso = o3d.t.geometry.TriangleMesh.create_isosurfaces(o3d.core.Tensor(vol), [0.0])  # type: ignore[call-overload]
    v = iso.vertex.positions.numpy().astype(np.float64) * h + lo
    f = iso.triangle.indices.numpy().astype(np.int64)
    dense = clean_mesh(Mesh(v, f)).mesh
    lm = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.array(dense.vertices)),
                                   o3d.utility.Vector3iVector(np.array(dense.faces, dtype=np.int32)))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        lm = lm.simplify_quadric_decimation(target_number_of_triangles=2 * n_vertices - 4)
        lm.remove_unreferenced_vertices()
    v = np.asarray(lm.vertices, dtype=np.float64)
    f = np.asarray(lm.triangles, dtype=np.int64)
    # orient outwards: positive signed volume
    p = v[f]
    if np.einsum("ij,ij->", p[:, 0], np.cross(p[:, 1], p[:, 2])) < 0:
        f = f[:, [0, 2, 1]]
    mesh = clean_mesh(Mesh(v, f)).mesh
    return largest_component(mesh).mesh


# -- the pose: rotations about joints, blended by linear blend skinning -----------------------
def _bone_transforms() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rotation (c, 3, 3) and translation (c, 3) of each capsule's bone in the posed twin."""
    a, b, _, _ = _capsules()
    c = a.shape[0]
    rot = np.tile(np.eye(3), (c, 1, 1))
    tr = np.zeros((c, 3))

    def about(r: NDArray[np.float64], joint: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return r, joint - r @ joint

    def chain(parent: tuple[NDArray[np.float64], NDArray[np.float64]],
              child: tuple[NDArray[np.float64], NDArray[np.float64]]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        (r1, t1), (r2, t2) = parent, child
        return r1 @ r2, r1 @ t2 + t1

    def rx(deg: float) -> NDArray[np.float64]:
        return Rotation.from_euler("x", deg, degrees=True).as_matrix()

    def ry(deg: float) -> NDArray[np.float64]:
        return Rotation.from_euler("y", deg, degrees=True).as_matrix()

    def rz(deg: float) -> NDArray[np.float64]:
        return Rotation.from_euler("z", deg, degrees=True).as_matrix()

    # head (neck, head, nose) turns about the base of the neck
    head = about(ry(35.0) @ rx(-10.0), a[1])
    for i in (1, 2, 3):
        rot[i], tr[i] = head
    # tail swings sideways at its root, its tip curls further
    tail = about(ry(40.0), a[4])
    tail_tip = chain(tail, about(rx(-30.0), a[5]))
    rot[4], tr[4] = tail
    rot[5], tr[5] = tail_tip
    left, right = 6, 11
    # left arm raised, forearm bent up; right arm down and forward, elbow bent
    up = about(rz(45.0), a[left])
    rot[left], tr[left] = up
    rot[left + 1], tr[left + 1] = chain(up, about(rz(40.0), a[left + 1]))
    down = about(rz(35.0) @ ry(-20.0), a[right])
    rot[right], tr[right] = down
    rot[right + 1], tr[right + 1] = chain(down, about(ry(-60.0), a[right + 1]))
    # left leg forward with a bent knee; right leg slightly back
    hip_l = about(rx(-40.0), a[left + 2])
    knee_l = chain(hip_l, about(rx(55.0), a[left + 3]))
    rot[left + 2], tr[left + 2] = hip_l
    rot[left + 3], tr[left + 3] = knee_l
    rot[left + 4], tr[left + 4] = knee_l
    hip_r = about(rx(20.0) @ rz(-10.0), a[right + 2])
    rot[right + 2], tr[right + 2] = hip_r
    rot[right + 3], tr[right + 3] = hip_r
    rot[right + 4], tr[right + 4] = hip_r
    return rot, tr


def skinning_weights(vertices: NDArray[np.float64], sharpness: float = 0.06) -> NDArray[np.float64]:
    """Smooth skinning weights of each vertex on the figure's bones.

    A softmax of minus the distance to each capsule's surface with width ``sharpness``: a
    vertex on one part follows that part; near a joint it blends the two parts.

    Parameters
    ----------
    vertices : (n, 3) float64
    sharpness : float, default 0.06
        Width of the softmax in figure units. Measured on the 6,000-vertex figure, the 1st/99th
        percentiles of the posed/rest edge-length ratio are 0.66/1.48 at 0.03, 0.73/1.35 at
        0.06 and 0.76/1.31 at 0.08 (where the limbs start to look rubbery); 0.06 was chosen.

    Returns
    -------
    (n, c) float64
        Rows sum to 1.
    """
    a, b, ra, rb = _capsules()
    dist, t = _segment_distances(vertices, a, b)
    d = dist - (ra[:, None] + t * (rb - ra)[:, None])
    z = -(d - d.min(axis=0)) / sharpness
    w = np.exp(z).T
    return w / w.sum(axis=1, keepdims=True)


def pose_vertices(vertices: NDArray[np.float64]) -> NDArray[np.float64]:
    """Move rest-pose vertices of the figure into the demo pose (linear blend skinning).

    Parameters
    ----------
    vertices : (n, 3) float64

    Returns
    -------
    (n, 3) float64
    """
    rot, tr = _bone_transforms()
    w = skinning_weights(vertices)
    # per-vertex blended transform: (n, 3, 3) and (n, 3)
    r = np.einsum("nc,cij->nij", w, rot)
    t = w @ tr
    return np.einsum("nij,nj->ni", r, vertices) + t


@dataclass(frozen=True, eq=False)
class DemoPair:
    """A posed figure and its null pose with exact ground truth.

    Attributes
    ----------
    source : Mesh
        The posed twin (the transformed shape, y in Eq. 14), vertex ids shuffled.
    target : Mesh
        The null pose (x in Eq. 14).
    ground_truth : (n_source,) int64
        Target vertex of each source vertex.
    symmetry : (n_target,) int64
        Left/right twin of each target vertex (nearest vertex to its mirror image).
    """

    source: Mesh
    target: Mesh
    ground_truth: NDArray[np.int64]
    symmetry: NDArray[np.int64]

    def __post_init__(self) -> None:
        gt = np.asarray(self.ground_truth)
        sym = np.asarray(self.symmetry)
        if gt.shape != (self.source.n_vertices,):
            raise InvalidMeshError(f"ground_truth must have shape ({self.source.n_vertices},), got {gt.shape}")
        if sym.shape != (self.target.n_vertices,):
            raise InvalidMeshError(f"symmetry must have shape ({self.target.n_vertices},), got {sym.shape}")
        set_frozen(self, "ground_truth", readonly(gt, np.int64))
        set_frozen(self, "symmetry", readonly(sym, np.int64))


def demo_pair(*, resolution: int = 6000, seed: int = 0) -> DemoPair:
    """Build the procedural demo pair.

    Parameters
    ----------
    resolution : int, default 6000
        Approximate number of vertices of each mesh, in [500, 20000].
    seed : int, default 0
        Seed of the shuffle of the source's vertex ids (the geometry does not depend on it).

    Returns
    -------
    DemoPair

    Raises
    ------
    ConfigError
        If ``resolution`` or ``seed`` is out of range.
    """
    n = check_int("demo_pair", "resolution", resolution, low=500, high=20000)
    seed = check_int("demo_pair", "seed", seed, low=0)
    target = _figure_mesh(n)
    posed = pose_vertices(target.vertices)
    perm = np.random.default_rng(seed).permutation(target.n_vertices).astype(np.int64)
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(perm.size)
    # source vertex i is the posed twin of target vertex perm[i]
    source = Mesh(posed[perm], inverse[target.faces])
    mirrored = target.vertices * np.array([-1.0, 1.0, 1.0])
    _, sym = cKDTree(target.vertices).query(mirrored, k=1)
    log.info("demo pair: %d vertices, %d faces", target.n_vertices, target.n_faces)
    return DemoPair(source=source, target=target, ground_truth=perm, symmetry=np.asarray(sym))


def demo_pair_files(folder: str | os.PathLike[str], *, resolution: int = 6000, seed: int = 0,
                    force: bool = False) -> dict[str, Path]:
    """Write the demo pair into ``folder`` as OFF meshes and map files.

    Parameters
    ----------
    folder : str or path-like
        Created if missing.
    resolution, seed : int
        As for :func:`demo_pair`.
    force : bool, default False
        Overwrite existing files.

    Returns
    -------
    dict of str to Path
        Keys ``source``, ``target``, ``ground_truth``, ``symmetry``: ``source.off``,
        ``target.off``, ``ground_truth.txt``, ``symmetry.txt``.

    Raises
    ------
    OutputExistsError
        If one of the files exists and ``force`` is False (nothing is written then).
    """
    root = Path(folder)
    paths = {
        "source": root / "source.off",
        "target": root / "target.off",
        "ground_truth": root / "ground_truth.txt",
        "symmetry": root / "symmetry.txt",
    }
    for p in paths.values():
        check_writable(p, force)
    pair = demo_pair(resolution=resolution, seed=seed)
    write_mesh(pair.source, paths["source"], force=force)
    write_mesh(pair.target, paths["target"], force=force)
    write_vertex_map(pair.ground_truth, paths["ground_truth"], force=force,
                     header=f"hiercorr demo pair (resolution={resolution}, seed={seed}): "
                            "target vertex of each source vertex, 0-based")
    write_vertex_map(pair.symmetry, paths["symmetry"], force=force,
                     header="hiercorr demo pair: left/right twin of each target vertex, 0-based")
    return paths
