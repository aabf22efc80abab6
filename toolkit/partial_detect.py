"""Whether a pair needs the partial mode: a source that is a part of the target, or glued contacts.

The partial mode (:mod:`hiercorr.partial`, :mod:`hiercorr.partial_scale`, :mod:`hiercorr.welds`)
turns a failed match of a cut, a single view or a glued body into a good one, and costs a
whole shape with many small holes (it distrusts the keypoints near borders and drops matches).
It assumes the part and the whole in one unit; a part in another unit needs ``enabled = true``
with ``area_ratio = "none"``; a part given as the target is matched the other way and the
answer turned back (``[partial] swap``, :mod:`hiercorr.swap`; a warning says so). Two
*whole* shapes of different sizes in one unit (a child and an adult), the smaller one with a
hole of a rim's length, read as a part: ``enabled = false`` for such pairs. With
``[partial] enabled = "auto"`` (the default) the pipeline asks :func:`partial_evidence` per pair
and runs the mode when one of two signs is there:

- **a part**: the source has a boundary loop at least ``min_boundary`` long (unit-area units:
  a cut or a view's rim, not the eyes and mouth of a scan nor a closed shape in another unit)
  and keeps at most ``max_area_ratio`` of the target's area (the partial mode's own measure,
  :func:`hiercorr.partial_scale.area_ratio`: both shapes in one unit); or, a smaller loss, at
  most ``cut_ratio`` of it with that longest loop holding at least ``min_rim_share`` of the
  whole boundary (one rim: a cut, not the many small holes of a scan's dropouts);
- **glued contacts**: the two working meshes differ in genus (a handle the other lacks).

Holes of a whole shape keep most of its area (SHREC'10 holes and micro-holes: 0.87-0.995 of
it), and many small holes spread the boundary over many loops, so they leave the mode off. The
thresholds are calibrated constants (:data:`AUTO_AREA_RATIO`, :data:`AUTO_CUT_RATIO`,
:data:`AUTO_RIM_SHARE`, :data:`AUTO_BOUNDARY`; docs/calibration.md, "Eleventh session").
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .errors import PartialMatchingError
from .prepared import PreparedShape
from .welds import boundary_lengths, surface_genus

__all__ = ["AUTO_AREA_RATIO", "AUTO_CUT_RATIO", "AUTO_RIM_SHARE", "AUTO_BOUNDARY", "PartialEvidence",
           "PartialDecision", "part_reason", "partial_evidence", "decide_partial"]

log = logging.getLogger(__name__)

AUTO_AREA_RATIO = 0.85
"""The largest share of the target's area a source may keep and be taken as a part whatever its
boundary looks like: cuts, balls and views removing 25% or more keep <= 0.746 (the default fails
them: dense 0.26-0.28, the mode 0.01-0.10), the SHREC'10-style holes and micro-holes >= 0.871.
docs/calibration.md, "Eleventh session"."""

AUTO_CUT_RATIO = 0.92
"""The largest share of the target's area a source may keep and be taken as a part when one rim
holds most of its boundary (:data:`AUTO_RIM_SHARE`): the 10% parts keep 0.870-0.898 (the mode
0.013 dense against the default's 0.030), holes of strength 5 0.871-0.902 (the mode 0.023 against
0.028), strength 4 0.934-0.956. Chosen on wolf, dog and centaur (0.0336 -> 0.0298 dense over
their 72 parts, holes and glued pairs, against the single threshold), checked on horse, cat and
gorilla (0.0188 -> 0.0173); 0.90-0.95 are level."""

AUTO_RIM_SHARE = 0.2
"""The least share of the source's whole boundary length its longest loop must hold for the
second test (:data:`AUTO_CUT_RATIO`): a scan's dropouts (SHREC'10 micro-holes: 22-630 loops, the
longest <= 0.09 of the boundary; the mode costs them 0.006-0.012 -> 0.02-0.16) fail it, every
generated part (>= 0.35) and hole pattern (>= 0.32) passes. 0.1-0.3 are level."""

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
    rim_share : float
        Its share of the source's whole boundary length (0 for a closed source).
    genus : tuple of int
        Genus of the source's and the target's working meshes.
    target_is_part : bool
        The target shows the signs of a part of the source (the partial mode expects the
        part as the source).
    source_is_part : bool
        The source shows the signs of a part of the target (:func:`part_reason`), whatever
        the genera (``partial`` also holds for glued whole shapes).
    """

    partial: bool
    reason: str
    area_ratio: float
    longest_boundary: float
    rim_share: float
    genus: tuple[int, int]
    target_is_part: bool = False
    source_is_part: bool = False


def _rim(shape: PreparedShape) -> tuple[float, float]:
    """The longest boundary loop of the working mesh and its share of the whole boundary."""
    lengths = boundary_lengths(shape.mesh)
    return (float(lengths[0]), float(lengths[0] / lengths.sum())) if lengths.size else (0.0, 0.0)


def part_reason(area_ratio: float, rim: float, rim_share: float, *, max_area_ratio: float = AUTO_AREA_RATIO,
                cut_ratio: float = AUTO_CUT_RATIO, min_rim_share: float = AUTO_RIM_SHARE,
                min_boundary: float = AUTO_BOUNDARY) -> str:
    """Why a shape is a part of the other, from its measures ("" when it is not); the rule of
    :func:`partial_evidence`, which checks the thresholds.

    Parameters
    ----------
    area_ratio : float
        Its area over the other's, in one unit.
    rim : float
        Its longest boundary loop, unit-area units.
    rim_share : float
        That loop's share of its whole boundary length.
    max_area_ratio, cut_ratio, min_rim_share, min_boundary : float
        As for :func:`partial_evidence`.

    Returns
    -------
    str
    """
    if rim < min_boundary:
        return ""
    if area_ratio <= max_area_ratio:
        return f"keeps {area_ratio:.2f} of the target's area and has a boundary loop of {rim:.2f} x sqrt(area)"
    if area_ratio <= cut_ratio and rim_share >= min_rim_share:
        return (f"keeps {area_ratio:.2f} of the target's area and one boundary loop of {rim:.2f} x sqrt(area) holds "
                f"{rim_share:.0%} of its boundary (a cut)")
    return ""


def partial_evidence(source: PreparedShape, target: PreparedShape, *, max_area_ratio: float = AUTO_AREA_RATIO,
                     cut_ratio: float = AUTO_CUT_RATIO, min_rim_share: float = AUTO_RIM_SHARE,
                     min_boundary: float = AUTO_BOUNDARY) -> PartialEvidence:
    """Measure a pair for the signs of a part or of glued contacts (see the module docstring).

    Parameters
    ----------
    source, target : PreparedShape
        Working meshes at unit area, with their scales (``PreparedShape.comparable_scale``:
        the areas compared are noise-robust, :func:`hiercorr.preprocess.smoothed_area`).
    max_area_ratio, cut_ratio : float
        In (0, 1].
    min_rim_share : float
        In [0, 1].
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
    for name, value in (("max_area_ratio", max_area_ratio), ("cut_ratio", cut_ratio)):
        if not 0.0 < value <= 1.0:
            raise PartialMatchingError(f"{name} must be in (0, 1], got {value!r}")
    if not 0.0 <= min_rim_share <= 1.0:
        raise PartialMatchingError(f"min_rim_share must be in [0, 1], got {min_rim_share!r}")
    if not min_boundary >= 0.0 or not math.isfinite(min_boundary):
        raise PartialMatchingError(f"min_boundary must be a finite number >= 0, got {min_boundary!r}")
    if not (source.scale > 0 and target.scale > 0):
        raise PartialMatchingError(f"shape scales must be positive, got {source.scale!r} and {target.scale!r}")
    ratio = source.area_share(target)
    genus = (surface_genus(source.mesh), surface_genus(target.mesh))
    (rim_s, share_s), (rim_t, share_t) = _rim(source), _rim(target)

    limits = {"max_area_ratio": max_area_ratio, "cut_ratio": cut_ratio, "min_rim_share": min_rim_share,
              "min_boundary": min_boundary}
    reason = ""
    why = part_reason(ratio, rim_s, share_s, **limits)
    if genus[0] != genus[1]:
        reason = f"the shapes differ in genus ({genus[0]} and {genus[1]}: glued contacts)"
    elif why:
        reason = f"the source {why}: a part"
    target_part = not reason and bool(part_reason(1.0 / ratio, rim_t, share_t, **limits))  # roles swapped
    log.info("partial evidence: area ratio %.3f, longest boundary %.3f / %.3f (share %.2f / %.2f), genus %d / %d "
             "-> %s", ratio, rim_s, rim_t, share_s, share_t, genus[0], genus[1], reason or "whole shapes")
    return PartialEvidence(partial=bool(reason), reason=reason, area_ratio=float(ratio), longest_boundary=rim_s,
                           rim_share=share_s, genus=genus, target_is_part=target_part, source_is_part=bool(why))


@dataclass(frozen=True)
class PartialDecision:
    """What :meth:`hiercorr.Pipeline.match` does with a pair in the partial mode's respect.

    Attributes
    ----------
    partial : bool
        The partial mode runs (the source matched as it is given).
    notes : tuple of str
        The warnings that say why (empty when the mode was asked for or is off).
    swap : bool
        The target is a part of the source: the two are matched the other way in partial mode
        and the answer turned back (:mod:`hiercorr.swap`); ``notes[0]`` says so.
    swap_glued : bool
        The target has handles the source lacks (glued contacts on the target): the two are
        matched the other way, as :func:`decide_partial` decides for them, and the answer turned
        back (``[partial] swap_glued``); ``notes[0]`` says so.
    source_is_part : bool
        The source is a part of the target (:attr:`PartialEvidence.source_is_part`): matched by
        ``[partial] part_matcher`` in partial mode.
    """

    partial: bool
    notes: tuple[str, ...] = ()
    swap: bool = False
    source_is_part: bool = False
    swap_glued: bool = False


def decide_partial(source: PreparedShape, target: PreparedShape, settings: Mapping[str, Any]) -> PartialDecision:
    """Whether the partial mode runs on a pair, from a resolved ``[partial]`` section.

    ``enabled = false``: never; ``true``: always (and a part given as the target still swapped
    when ``swap``); ``"auto"``: where :func:`partial_evidence` finds a part or glued contacts.
    With ``swap_glued``, under ``true`` or ``"auto"``, a target with more handles than the
    source (glued contacts on the target) and a source that is no part is matched the other way.

    Parameters
    ----------
    source, target : PreparedShape
    settings : mapping
        ``enabled``, ``swap``, ``swap_glued``, ``part_matcher`` and the ``auto_*`` thresholds
        (:data:`hiercorr.partial.PARTIAL_DEFAULTS`).

    Returns
    -------
    PartialDecision
    """
    if settings["enabled"] is False:
        return PartialDecision(False)
    ev = partial_evidence(source, target, max_area_ratio=settings["auto_area_ratio"],
                          cut_ratio=settings["auto_cut_ratio"], min_rim_share=settings["auto_rim_share"],
                          min_boundary=settings["auto_boundary"])
    swap = bool(settings["swap"] and ev.target_is_part)
    if settings["swap_glued"] and ev.genus[1] > ev.genus[0] and not ev.source_is_part:
        return PartialDecision(True, (f"the target has {ev.genus[1] - ev.genus[0]} handles the source lacks (genus "
                                      f"{ev.genus[0]} and {ev.genus[1]}: glued contacts on the target): matched the "
                                      "other way (the glued shape as the source) and the answer turned back; "
                                      "dense_outside flags the source vertices no target vertex reached ([partial] "
                                      "swap_glued = false turns this off)",), swap_glued=True)
    if settings["enabled"] is True and not swap:  # the mode asked for: on, whatever the evidence
        return PartialDecision(True, source_is_part=ev.source_is_part)
    if ev.partial:
        matcher = (f"; the part matched by {settings['part_matcher']!r}"
                   if ev.source_is_part and settings["part_matcher"] else "")
        return PartialDecision(True, (f"partial mode on ([partial] enabled = \"auto\"): {ev.reason}{matcher}; "
                                      "matches without a consistent target are left unmatched (enabled = false "
                                      "turns this off)",), source_is_part=ev.source_is_part)
    if not ev.target_is_part:
        return PartialDecision(False)
    looks = (f"the target keeps {1 / ev.area_ratio:.2f} of the source's area and has a long rim: it looks like "
             "a part of the source; ")
    if swap:
        return PartialDecision(False, (looks + "matched the other way in partial mode (the part as the source) "
                                       "and the answer turned back; dense_outside flags the source vertices the "
                                       "part lacks ([partial] swap = false turns this off)",), swap=True)
    return PartialDecision(False, (looks + "the partial mode expects the part as the source (swap the two "
                                   "shapes, or [partial] swap = true)",))
