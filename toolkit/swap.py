"""A part given as the target: match it the other way, then turn the answer back.

The partial mode assumes the part is the source (its units, its rim, its refiner all read the
source as the part). When the user gives the whole as the source and the part as the target
(``[partial] enabled = "auto"`` sees it: :attr:`hiercorr.partial_detect.PartialEvidence.target_is_part`),
the pipeline matches the part to the whole and :func:`turn_back` expresses that answer in the
user's order: the keypoint pairs flipped, and a dense map of every vertex of the whole (the
source) to the part vertex whose image lies nearest it. Source vertices outside the part's image
have no counterpart; they go to the part vertex whose image is nearest (the part's rim) and are
listed in :attr:`hiercorr.MatchResult.dense_outside`.

A glued target (``[partial] swap_glued``: the target has handles the source lacks) is turned the
same way: the glued pipeline (weld cuts, the glued refiner) is made and measured for the glued
shape as the source, the SHREC'16 direction, and matching the other way round was twice as far
off on TOPKIDS (docs/benchmarks.md, "Nineteenth session").
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from .mesh import Mesh
from .results import Correspondences, MatchResult

__all__ = ["OUTSIDE_RADIUS", "inverse_dense", "turn_back"]

OUTSIDE_RADIUS = 0.05
"""A source vertex farther than this (a fraction of the source's sqrt(area)) from the nearest
image of a part vertex is outside the part's image (:func:`inverse_dense`). Not fitted: a few
times the spacing of a 10k-vertex working mesh (about 0.01), well below a limb's width."""


def inverse_dense(whole: Mesh, images: NDArray[np.int64], *,
                  radius: float = OUTSIDE_RADIUS) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Invert a dense map from a part into a whole by nearest images.

    Parameters
    ----------
    whole : Mesh
        The whole shape (its original mesh).
    images : (n_part,) int64
        The vertex of ``whole`` each part vertex is sent to.
    radius : float
        See :data:`OUTSIDE_RADIUS`.

    Returns
    -------
    inverse : (whole.n_vertices,) int64
        For each vertex of ``whole``, the part vertex whose image is nearest (3-D).
    outside : (whole.n_vertices,) bool
        True where that image is farther than ``radius`` x sqrt(area of ``whole``).
    """
    from scipy.spatial import cKDTree

    x = np.asarray(whole.vertices, dtype=np.float64)
    dist, idx = cKDTree(x[np.asarray(images, dtype=np.int64)]).query(x)
    return np.asarray(idx, dtype=np.int64), np.asarray(dist > radius * np.sqrt(whole.area))


def turn_back(reverse: MatchResult, source: Mesh, note: str) -> MatchResult:
    """The result of matching the part, or the glued shape (the user's target), to the whole
    (the user's source), in the user's order.

    Parameters
    ----------
    reverse : MatchResult
        ``match(target, source)`` (in partial mode).
    source : Mesh
        The user's source (the whole), original mesh.
    note : str
        A warning that says what was done (added to the result's warnings).

    Returns
    -------
    MatchResult
        Pairs flipped (source = the whole); ``dense`` from :func:`inverse_dense` of the reverse
        dense map, with ``dense_outside``; ``unmatched`` empty (a keypoint of the whole is
        not a keypoint of the reverse matching's source); ``seed`` flipped.
    """
    def flipped(c: Correspondences) -> Correspondences:
        return Correspondences(c.target, c.source, c.level, c.cost)

    def relabel(w: str) -> str:  # the reverse matching's source is the user's target
        for a, b in (("source: ", "target: "), ("target: ", "source: ")):
            if w.startswith(a):
                return b + w[len(a):]
        return w

    corr = flipped(reverse.correspondences)
    dense = outside = None
    if reverse.dense is not None:
        dense, outside = inverse_dense(source, reverse.dense)
    return dataclasses.replace(
        reverse, correspondences=corr, keypoint_pairs=np.asarray(reverse.keypoint_pairs)[:, ::-1],
        warnings=(note, *(relabel(w) for w in reverse.warnings)), dense=dense, dense_outside=outside,
        seed=None if reverse.seed is None else flipped(reverse.seed),
        unmatched=np.zeros(0, dtype=np.int64), unmatched_reasons=(), swapped=True,
    )
