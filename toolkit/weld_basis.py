"""The refiners' view of a glued pair: a shape on its mesh with the handles the other lacks cut.

The partial mode cuts the welds of a glued body (:mod:`hiercorr.welds`) for the matcher's
keypoint distances only; its refiner then worked on the glued mesh, whose Laplace-Beltrami
basis the weld changes: a glued arm and hip share eigenfunctions that the other shape's arm and
hip do not. A glued pair that is still a *whole* shape (it keeps at least
:data:`GLUED_WHOLE_RATIO` of the other's area) is refined by the default refiner on the cut
mesh instead, with its own eigenpairs (:func:`cut_shape`); a vertex on a cut band is mapped as
its nearest kept vertex (the shape's ``from_original`` does this, the cut mesh's vertices being
a subset of the working mesh's). Measured on TOPKIDS: docs/calibration.md, "Twelfth session".
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidMeshError
from .prepared import PreparedShape
from .refine_basis import RefineBasis
from .results import Keypoints
from .welds import WeldCut

__all__ = ["GLUED_WHOLE_RATIO", "cut_shape", "kept_vertices"]

log = logging.getLogger(__name__)

GLUED_WHOLE_RATIO = 0.94
"""The least share of the target's area (``[partial] area_ratio``, clipped to 1) a glued source
must keep to be refined as a whole shape on its cut mesh (``[partial] glued_refiner``); below it
the glue ate so much surface (arms merged with the body over a long contact) that the partial
refiner's part-to-whole map does better. Chosen on TOPKIDS kids 01-06 (the cut basis better
where the source keeps 0.973-1.0, worse at 0.856 and 0.908: level anywhere between; the
middle taken), checked on kids 12-15 and on the generated topology pairs:
docs/calibration.md, "Twelfth session"."""


def kept_vertices(points: NDArray[np.float64], cut: WeldCut, vertices: NDArray[np.int64]) -> NDArray[np.int64]:
    """Each of ``vertices`` (of the mesh that was cut) as a vertex of the cut mesh, distinct.

    A vertex the cut kept is itself; one on a cut band becomes the nearest kept vertex (3-D)
    that no other of ``vertices`` is already.

    Parameters
    ----------
    points : (n, 3) float64
        Vertex positions of the mesh that was cut.
    cut : WeldCut
    vertices : (k,) int64
        Distinct vertices of the mesh that was cut.

    Returns
    -------
    (k,) int64
        Distinct vertices of ``cut.mesh``.

    Raises
    ------
    InvalidMeshError
        If the cut mesh has fewer vertices than ``vertices``.
    """
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, dtype=np.int64)
    m = cut.mesh.n_vertices
    if v.size > m:
        raise InvalidMeshError(f"the weld-cut mesh has {m} vertices, fewer than the {v.size} keypoints it must hold")
    where = np.full(len(points), -1, dtype=np.int64)
    where[cut.to_input] = np.arange(cut.to_input.size)
    out = where[v]
    used = set(out[out >= 0].tolist())
    lost = np.flatnonzero(out < 0)
    if lost.size:  # a few keypoints at most: the bands are one ring wide
        tree = cKDTree(cut.mesh.vertices)
        for i in lost:
            k = min(16, m)
            while True:
                near = np.atleast_1d(tree.query(points[v[i]], k=k)[1])
                free = [int(j) for j in near if int(j) not in used]
                if free or k == m:
                    break
                k = min(4 * k, m)
            out[i] = free[0]
            used.add(free[0])
    return out


def cut_shape(shape: PreparedShape, cut: WeldCut) -> PreparedShape:
    """``shape`` on its weld-cut mesh, for a refiner: the cut mesh, its own spectrum (as many
    eigenpairs as ``shape.spectrum``; the refiners' basis extends it on first use), the
    keypoints on it (:func:`kept_vertices`); everything else as in ``shape``.

    Parameters
    ----------
    shape : PreparedShape
    cut : WeldCut
        ``cut_handles(shape.mesh, ...)``'s result.

    Returns
    -------
    PreparedShape
        Its ``to_original`` maps the cut mesh's vertices, so ``from_original`` sends a vertex of
        the user's mesh on a cut band to the nearest kept one.

    Raises
    ------
    InvalidMeshError
        If ``cut`` is not a cut of ``shape.mesh``.
    SpectralError
        If the cut mesh's eigenpairs cannot be computed.
    """
    from .spectral import cotangent_laplacian, eigenpairs

    n = shape.mesh.n_vertices
    idx = np.asarray(cut.to_input, dtype=np.int64)
    if (idx.size != cut.mesh.n_vertices or (idx.size and (idx.min() < 0 or idx.max() >= n))
            or not np.array_equal(cut.mesh.vertices, shape.mesh.vertices[idx])):
        raise InvalidMeshError(f"the weld cut does not belong to this shape: expected a cut of its {n}-vertex mesh "
                               f"(the kept vertices in place), got {idx.size} vertices that are not")
    mesh = cut.mesh  # its vertices are the kept ones of shape.mesh, checked above; its cached edges come along
    laplacian = cotangent_laplacian(mesh.vertices, mesh.faces)
    spectrum = eigenpairs(mesh.vertices, mesh.faces, shape.spectrum.k, laplacian=laplacian)
    keypoints = Keypoints(kept_vertices(shape.mesh.vertices, cut, shape.keypoints.indices), shape.keypoints.responses)
    log.info("weld basis: %d of %d vertices kept, %d eigenpairs of the cut mesh", mesh.n_vertices, n, spectrum.k)
    return dataclasses.replace(shape, mesh=mesh, to_original=shape.to_original[idx], spectrum=spectrum,
                               keypoints=keypoints, basis=RefineBasis(laplacian=laplacian))
