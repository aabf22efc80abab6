"""Whether a pair needs the partial mode: a source that is a part of the target, or glued contacts.

The partial mode (:mod:`hiercorr.partial`, :mod:`hiercorr.partial_scale`, :mod:`hiercorr.welds`)
turns a failed match of a cut, a single view or a glued body into a good one, and costs a
whole shape with many small holes (it distrusts the keypoints near borders and drops matches).
It assumes the part and the whole in one unit; a part in another unit needs ``enabled = true``
with ``area_ratio = "none"``, and a part given as the target a swap (a warning says so). With
``[partial] enabled = "auto"`` (the default) the pipeline asks :func:`partial_evidence` per pair
and runs the mode when one of two signs is there:

- **a part**: the source keeps at most ``max_area_ratio`` of the target's area (the partial
  mode's own measure, :func:`hiercorr.partial_scale.area_ratio`: both shapes in one unit) *and*
  has a boundary loop at least ``min_boundary`` long (unit-area units), i.e. a cut or a view's
  rim, not a closed shape in another unit or the eyes and mouth of a scan;
- **glued contacts**: the two working meshes differ in genus (a handle the other lacks).

Holes of a whole shape keep most of its area (SHREC'10 holes and micro-holes: 0.87-0.995 of
it), so they leave the mode off. The two thresholds are calibrated constants
(:data:`AUTO_AREA_RATIO`, :data:`AUTO_BOUNDARY`; docs/calibration.md, "Eleventh session").
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from .errors import PartialMatchingError
from .prepared import PreparedShape
from .welds import boundary_lengths, surface_genus

__all__ = ["AUTO_AREA_RATIO", "AUTO_BOUNDARY", "PartialEvidence", "partial_evidence"]

log = logging.getLogger(__name__)

AUTO_AREA_RATIO = 0.85
"""The largest share of the target's area a source may keep and be taken as a part. Chosen on
wolf, dog and centaur, checked on horse, cat and gorilla (docs/calibration.md, "Eleventh
session"): the SHREC'10-style holes and micro-holes keep 0.871-0.995 of the area (on them the
mode is no better: 0.0145 -> 0.0147 dense on the calibration classes, 0.0085 -> 0.0293 on the
held-out horse), cuts, balls and views removing 25% or more keep <= 0.746 (the default fails
them: dense 0.26-0.28, the mode 0.02-0.07). 0.90 would also take the 10% cuts (0.870-0.898),
and with them holes of strength 5 and micro-holes of 4-5: level on the held-out classes."""

AUTO_BOUNDARY = 0.2
"""The shortest boundary loop (unit-area units, i.e. a fraction of sqrt(area)) that counts as a
cut or a view's rim: between the natural boundaries of the shared meshes (TOSCA's eyes and
mouths, SHREC'16 kid00; at most 0.087) and the shortest rim of the 54 generated parts (0.496),
near their geometric mean. It keeps a closed shape in another unit (a SHREC'10 scale pair, whose
area ratio is 0.25-2.6) from being taken as a part when it has a small natural hole."""


@dataclass(frozen=True)
class PartialEvidence:
    """What :func:`partial_evidence` measured on a pair, and what it concluded.

    Attributes
    ----------
    partial : bool
        Run the partial mode.
    reason : str
        Why (empty when ``partial`` is False).
    area_ratio : float
        Source area / target area in the user's units.
    longest_boundary : float
        The source's longest boundary loop, unit-area units (0 for a closed source).
    genus : tuple of int
        Genus of the source's and the target's working meshes.
    target_is_part : bool
        The target shows the signs of a part of the source (the partial mode expects the
        part as the source).
    """

    partial: bool
    reason: str
    area_ratio: float
    longest_boundary: float
    genus: tuple[int, int]
    target_is_part: bool = False


def _longest(shape: PreparedShape) -> float:
    lengths = boundary_lengths(shape.mesh)
    return float(lengths[0]) if lengths.size else 0.0


def partial_evidence(source: PreparedShape, target: PreparedShape, *, max_area_ratio: float = AUTO_AREA_RATIO,
                     min_boundary: float = AUTO_BOUNDARY) -> PartialEvidence:
    """Measure a pair for the signs of a part or of glued contacts (see the module docstring).

    Parameters
    ----------
    source, target : PreparedShape
        Working meshes at unit area, with their scales (``PreparedShape.scale``).
    max_area_ratio : float
        In (0, 1].
    min_boundary : float
        >= 0.

    Returns
    -------
    PartialEvidence

    Raises
    ------
    PartialMatchingError
        On thresholds out of range or a non-positive shape scale.
    """
    if not 0.0 < max_area_ratio <= 1.0 or not math.isfinite(max_area_ratio):
        raise PartialMatchingError(f"max_area_ratio must be in (0, 1], got {max_area_ratio!r}")
    if not min_boundary >= 0.0 or not math.isfinite(min_boundary):
        raise PartialMatchingError(f"min_boundary must be a finite number >= 0, got {min_boundary!r}")
    if not (source.scale > 0 and target.scale > 0):
        raise PartialMatchingError(f"shape scales must be positive, got {source.scale!r} and {target.scale!r}")
    ratio = (source.scale / target.scale) ** 2
    genus = (surface_genus(source.mesh), surface_genus(target.mesh))
    rim_s, rim_t = _longest(source), _longest(target)
    reason = ""
    if genus[0] != genus[1]:
        reason = f"the shapes differ in genus ({genus[0]} and {genus[1]}: glued contacts)"
    elif ratio <= max_area_ratio and rim_s >= min_boundary:
        reason = (f"the source keeps {ratio:.2f} of the target's area and has a boundary loop of "
                  f"{rim_s:.2f} x sqrt(area): a part")
    target_part = not reason and 1.0 / ratio <= max_area_ratio and rim_t >= min_boundary
    log.info("partial evidence: area ratio %.3f, longest boundary %.3f / %.3f, genus %d / %d -> %s",
             ratio, rim_s, rim_t, genus[0], genus[1], reason or "whole shapes")
    return PartialEvidence(partial=bool(reason), reason=reason, area_ratio=float(ratio), longest_boundary=rim_s,
                           genus=genus, target_is_part=bool(target_part))
