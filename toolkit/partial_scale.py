"""A partial shape in the units of the whole it is a part of.

The pipeline scales every working mesh to unit area, so that two poses of one shape meet at
one scale. A *part* of a shape (a scan with a hole, one view, a cut) scaled to unit area is
inflated: with ``f`` the share of the whole's area it keeps, its distances grow by
``1 / sqrt(f)``, its tree's areas (fractions of its own area) by ``1 / f``, and its spectrum,
and with it every HKS time and WKS energy chosen from it, slides by ``f``. The IQPs (Eq. 10,
13), the partial filter and the descriptors then compare the two shapes at scales that do not
correspond (measured: docs/paper-reading.md, "Issue 15, partial shapes (fourth session)").

:func:`area_ratio` says how much of the target's area the source keeps; :func:`in_target_units`
returns a copy of the prepared source expressed in the target's unit-area units: geodesics and
tree distances times ``sqrt(f)``, tree areas times ``f``, and the HKS / WKS recomputed at the
target's own times / energies, carried to the source's spectrum (``t_a = t_b / f``,
``e_a = e_b + log f``), so that each descriptor column means the same physical scale on both
shapes. The mesh, spectrum, keypoints and tree structure are unchanged.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
from numpy.typing import NDArray

from .errors import PartialMatchingError
from .mesh import Mesh
from .prepared import PreparedShape
from .results import Descriptors
from .signatures import heat_kernel_signature, wave_kernel_signature
from .tree import DecompositionTree

__all__ = ["AREA_RATIO_SOURCES", "LOCAL_BAND", "LOCAL_BAND_RATIO", "has_boundary", "area_ratio",
           "rescaled_descriptors", "in_target_units", "local_band"]

log = logging.getLogger(__name__)

AREA_RATIO_SOURCES: tuple[str, ...] = ("units", "units_always", "none")
"""How the share of the target's area kept by the source is found: ``units``, from the two
shapes' areas in the user's units (``PreparedShape.comparable_scale``: smoothed first, so that a
scan's noise does not make a part look larger; ``[preprocess] area_smoothing``), which assumes both meshes are in
one unit, as partial functional maps do (Rodola et al. 2017), applied only when the source's
working mesh has a boundary (a cut, a view, a hole: a closed source is taken as whole, so that
closed shapes in other units, or glued contacts, are not rescaled); ``units_always``, the same
for any source; ``none``, 1 (the third session's partial mode: both shapes at unit area, the
filter estimating a relative scale)."""


LOCAL_BAND = 0.35
"""Share of a part's point-descriptor scales kept, the most local ones, for the second way a
part is matched (``[partial] local_band``; the experiment: docs/calibration.md, "Thirteenth
session")."""

LOCAL_BAND_RATIO = 0.65
"""The second way is tried only on a part keeping at most this share of the target's area
(``[partial] local_band_ratio``): on parts with 10-25% removed the local band's larger
consistent sets were the worse answers on average (16 parts keeping 0.65-0.80 of the area:
dense 0.0125 -> 0.0591 had they been let through; docs/calibration.md, "Thirteenth session")."""


def has_boundary(mesh: Mesh) -> bool:
    """True when some edge of ``mesh`` belongs to a single face (:attr:`Mesh.edge_face_counts`)."""
    return bool((mesh.edge_face_counts == 1).any())


def area_ratio(source: PreparedShape, target: PreparedShape, how: str) -> float:
    """Share of the target's area the source keeps, ``area_a / area_b``, clipped to (0, 1].

    Parameters
    ----------
    source, target : PreparedShape
    how : str
        One of :data:`AREA_RATIO_SOURCES`.

    Returns
    -------
    float

    Raises
    ------
    PartialMatchingError
        On an unknown ``how`` or a non-positive scale.
    """
    if how == "none":
        return 1.0
    if how not in ("units", "units_always"):
        raise PartialMatchingError(f"area_ratio must be one of {AREA_RATIO_SOURCES}, got {how!r}")
    if not (source.scale > 0 and target.scale > 0):
        raise PartialMatchingError(f"shape scales must be positive, got {source.scale!r} and {target.scale!r}")
    if how == "units" and not has_boundary(source.mesh):
        log.info("partial: the source is closed; taken as a whole shape (area ratio 1)")
        return 1.0
    f = source.area_share(target)
    if f > 1.0:
        log.info("partial: the source is larger than the target (area ratio %.3f); no rescaling", f)
    return float(min(f, 1.0))


def rescaled_descriptors(desc: Descriptors, reference: Descriptors, eigenvalues: NDArray[np.float64],
                         eigenvectors: NDArray[np.float64], points: NDArray[np.int64], ratio: float,
                         variance: float | None = None) -> Descriptors:
    """``desc`` recomputed at ``reference``'s scales carried to a shape of area ``ratio`` times.

    Parameters
    ----------
    desc : Descriptors
        The source's own descriptors (``name`` ``"hks"`` or ``"wks"``; others are returned
        unchanged, with a log message).
    reference : Descriptors
        The target's descriptors of the same name: their ``scales`` are the times / log-energies.
    eigenvalues : (k,) float64
        The source spectrum, zero eigenpair included (left out here as the plugins do).
    eigenvectors : (n, k) float64
    points : (p,) int64
        Source working-mesh vertices.
    ratio : float
        Area of the source divided by that of the target, in one unit.
    variance : float, optional
        WKS filter width in energy steps (the plugin's ``variance``); required for ``"wks"``.

    Returns
    -------
    Descriptors
        ``(p, d)`` values at the reference's scales (``scales`` stay the reference's).
    """
    if desc.name != reference.name or desc.name not in ("hks", "wks"):
        log.info("partial: descriptor %r is not rescaled (only hks and wks are)", desc.name)
        return desc
    lam = np.asarray(eigenvalues, dtype=np.float64)
    keep = lam > 1e-9 * max(float(lam.max()), 1e-300)
    lam, phi = lam[keep], np.asarray(eigenvectors)[:, keep][np.asarray(points, dtype=np.int64)]
    scales = np.asarray(reference.scales, dtype=np.float64)
    if desc.name == "hks":
        values = heat_kernel_signature(lam, phi, scales / ratio, normalize=True)
    else:
        if variance is None or scales.size < 2:
            raise PartialMatchingError("rescaling a WKS needs the plugin's variance and >= 2 energies")
        sigma = float(variance) * float(scales[1] - scales[0])
        values = wave_kernel_signature(lam, phi, scales + math.log(ratio), sigma)
    return Descriptors(values=values, name=desc.name, scales=scales)


def _rescaled_tree(tree: DecompositionTree, length: float, region: NDArray[np.float64]) -> DecompositionTree:
    nodes = []
    for n in tree:
        nodes.append(dataclasses.replace(
            n, area=n.area * length * length, radius=n.radius * length, center=np.asarray(n.center) * length,
            child_distances=np.asarray(n.child_distances) * length,
            descriptor=region[np.asarray(n.keypoints)].mean(axis=0)))
    return DecompositionTree(nodes=tuple(nodes))


def in_target_units(source: PreparedShape, target: PreparedShape, ratio: float, *,
                    region_variance: float | None = None, point_variance: float | None = None,
                    descriptors: bool = True) -> PreparedShape:
    """A copy of ``source`` at the target's unit-area scale (see the module docstring).

    Parameters
    ----------
    source, target : PreparedShape
    ratio : float
        Share of the target's area kept by the source, in (0, 1]; 1 returns ``source``.
    region_variance, point_variance : float, optional
        WKS widths (plugin ``variance``) when the region / point descriptor is a WKS.
    descriptors : bool
        Recompute the HKS / WKS at the target's scales (False: distances and areas only).

    Returns
    -------
    PreparedShape
        Geodesics, tree and (optionally) descriptors in the target's units.
    """
    if not 0.0 < ratio <= 1.0:
        raise PartialMatchingError(f"the area ratio must be in (0, 1], got {ratio!r}")
    if ratio == 1.0:
        return source
    length = math.sqrt(ratio)
    region, point = source.region_descriptors, source.point_descriptors
    if descriptors:
        spec = source.descriptor_spectrum
        lam, phi, idx = spec.eigenvalues, spec.eigenvectors, source.keypoints.indices
        region = rescaled_descriptors(region, target.region_descriptors, lam, phi, idx, ratio, region_variance)
        point = rescaled_descriptors(point, target.point_descriptors, lam, phi, idx, ratio, point_variance)
    tree = _rescaled_tree(source.tree, length, region.values)
    log.info("partial: source in the target's units (area ratio %.3f, lengths x %.3f)", ratio, length)
    return dataclasses.replace(source, geodesics=source.geodesics * length, tree=tree,
                               region_descriptors=region, point_descriptors=point)


def local_band(desc: Descriptors, share: float) -> Descriptors | None:
    """The columns of ``desc`` at its most local scales: the highest WKS energies or the shortest
    HKS times, ``ceil(share * d)`` of the ``d``.

    A large cut changes a shape's low eigenfunctions everywhere (they span the whole shape), so
    the global columns of a part's HKS / WKS no longer match the whole's; the local ones change
    only near the cut. Measured on parts with half the area and more removed: the true target
    keypoint among the five nearest by descriptor for 0.66-0.70 of a plane cut's keypoints with
    the upper half of the WKS, 0.20-0.31 with all of it (docs/calibration.md, "Thirteenth
    session"); single views, whose long rims add boundary modes to the spectrum, are the
    opposite (hence two hypotheses, :meth:`hiercorr.Pipeline.match`).

    Parameters
    ----------
    desc : Descriptors
        ``name`` ``"hks"`` or ``"wks"``; scales ascending as the plugins make them.
    share : float
        In (0, 1].

    Returns
    -------
    Descriptors or None
        The ``(k, ceil(share d))`` band; None for other descriptors (no locality known).
    """
    if desc.name not in ("hks", "wks"):
        return None
    if not 0.0 < share <= 1.0:
        raise PartialMatchingError(f"the local band must be a share in (0, 1], got {share!r}")
    d = desc.values.shape[1]
    keep = max(1, math.ceil(share * d))
    order = np.argsort(desc.scales, kind="stable")
    cols = np.sort(order[:keep] if desc.name == "hks" else order[d - keep:])
    return Descriptors(values=desc.values[:, cols], name=desc.name, scales=desc.scales[cols])
