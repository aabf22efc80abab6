"""Intrinsic Shape Signature keypoints (Zhong 2009) through Open3D.

Open3D's ``compute_iss_keypoints`` works on the mesh's vertices as a point cloud and returns
points, not indices; each is mapped back to its nearest vertex with a KD-tree. Open3D does
not report the ISS saliency, so the response of a keypoint is recomputed here as ISS's own
saliency, the smallest eigenvalue of the weighted scatter matrix of the vertices within
``salient_radius`` (or, when that is 0, within Open3D's automatic radius of 6 x the mean
nearest-neighbour distance). When more than ``n_points`` are found, the most salient are
kept.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from hiercorr.errors import PluginError
from hiercorr.hookspecs import hookimpl
from hiercorr.mesh import Mesh
from hiercorr.params import check_float, check_int
from hiercorr.results import Keypoints

__all__ = ["ISS", "iss_keypoints", "iss_saliency"]

log = logging.getLogger(__name__)


def _resolution(vertices: NDArray[np.float64]) -> float:
    """Mean distance from each vertex to its nearest other vertex (Open3D's cloud resolution)."""
    d, _ = cKDTree(vertices).query(vertices, k=2)
    return float(d[:, 1].mean())


def iss_saliency(vertices: NDArray[np.float64], points: NDArray[np.int64], radius: float) -> NDArray[np.float64]:
    """Smallest eigenvalue of the scatter matrix of the vertices within ``radius`` of each point.

    Parameters
    ----------
    vertices : (n, 3) float64
    points : (k,) int64
        Vertex indices.
    radius : float
        Neighbourhood radius.

    Returns
    -------
    (k,) float64
    """
    tree = cKDTree(vertices)
    nbrs = tree.query_ball_point(vertices[points], radius)
    counts = np.array([len(x) for x in nbrs], dtype=np.int64)  # over keypoints, not vertices
    if points.size == 0:
        return np.zeros(0)
    flat = np.concatenate([np.asarray(x, dtype=np.int64) for x in nbrs])
    owner = np.repeat(np.arange(points.size), counts)
    d = vertices[flat] - vertices[points][owner]
    cov = np.zeros((points.size, 3, 3))
    np.add.at(cov, owner, d[:, :, None] * d[:, None, :])
    cov /= np.maximum(counts, 1)[:, None, None]
    return np.asarray(np.linalg.eigvalsh(cov)[:, 0], dtype=np.float64)


def iss_keypoints(mesh: Mesh, n_points: int = 100, salient_radius: float = 0.0,
                  non_max_radius: float = 0.0, gamma_21: float = 0.975, gamma_32: float = 0.975,
                  min_neighbors: int = 5) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """ISS keypoints of ``mesh`` as vertex indices, most salient first.

    Parameters are those of ``open3d.geometry.keypoint.compute_iss_keypoints`` plus
    ``n_points`` (the most that are returned).

    Returns
    -------
    indices : (k,) int64
        Distinct vertex indices, ``k <= n_points``.
    saliency : (k,) float64
        Smallest scatter eigenvalue of each.
    """
    try:
        import open3d as o3d
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise PluginError("the 'iss' keypoint detector needs open3d: pip install open3d") from exc
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(mesh.vertices, dtype=np.float64)))
    found = o3d.geometry.keypoint.compute_iss_keypoints(
        cloud, salient_radius=salient_radius, non_max_radius=non_max_radius,
        gamma_21=gamma_21, gamma_32=gamma_32, min_neighbors=min_neighbors)
    pts = np.asarray(found.points)
    if pts.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    _, idx = cKDTree(mesh.vertices).query(pts)
    idx = np.unique(np.asarray(idx, dtype=np.int64))
    radius = salient_radius if salient_radius > 0 else 6.0 * _resolution(mesh.vertices)
    sal = iss_saliency(mesh.vertices, idx, radius)
    v = mesh.vertices[idx]
    order = np.lexsort((v[:, 2], v[:, 1], v[:, 0], sal))[::-1][:n_points]
    return idx[order], sal[order]


@dataclass(frozen=True, kw_only=True)
class ISS:
    """Intrinsic Shape Signature keypoints (Zhong 2009; Open3D's implementation).

    Parameters
    ----------
    n_points : int
        Most keypoints to return (the most salient).
    salient_radius : float
        Radius of the neighbourhood for the scatter matrix, in mesh units; 0 lets Open3D
        choose it from the point spacing.
    non_max_radius : float
        Radius of the non-maximum suppression, in mesh units; 0 lets Open3D choose it.
    gamma_21 : float
        Upper bound on the ratio of the second to the first scatter eigenvalue.
    gamma_32 : float
        Upper bound on the ratio of the third to the second scatter eigenvalue.
    min_neighbors : int
        Fewest neighbours a keypoint must have.
    """

    name: ClassVar[str] = "iss"
    n_points: int = 100
    salient_radius: float = 0.0
    non_max_radius: float = 0.0
    gamma_21: float = 0.975
    gamma_32: float = 0.975
    min_neighbors: int = 5

    def __post_init__(self) -> None:
        check_int(self.name, "n_points", self.n_points, low=1)
        check_float(self.name, "salient_radius", self.salient_radius, low=0.0)
        check_float(self.name, "non_max_radius", self.non_max_radius, low=0.0)
        check_float(self.name, "gamma_21", self.gamma_21, low=0.0, high=1.0, closed="right")
        check_float(self.name, "gamma_32", self.gamma_32, low=0.0, high=1.0, closed="right")
        check_int(self.name, "min_neighbors", self.min_neighbors, low=1)

    def detect(self, mesh: Mesh) -> Keypoints:
        """Return at most ``n_points`` ISS keypoints of ``mesh``, most salient first."""
        idx, sal = iss_keypoints(mesh, self.n_points, self.salient_radius, self.non_max_radius,
                                 self.gamma_21, self.gamma_32, self.min_neighbors)
        if idx.size == 0:
            log.warning("iss found no keypoints on %r", mesh)
        return Keypoints(idx, sal)


@hookimpl
def hiercorr_register_keypoint_detectors(register: Callable[[type], None]) -> None:
    register(ISS)
